"""Language: text encoders for class embeddings (CLIP or all-MiniLM-L6-v2)."""
