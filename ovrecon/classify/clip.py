"""The `clip` classifier: CLIP zero-shot scores of background-masked crops against prompt ensembles."""

from __future__ import annotations

import numpy as np

from ovrecon.classify.base import Classifier, CropItem, check_items, softmax
from ovrecon.errors import InvalidValueError
from ovrecon.lang.text import ClipTextEncoder, class_embeddings, projected_features
from ovrecon.segment.hf import load_pretrained, resolve_device
from ovrecon.vocab import Vocabulary

DEFAULT_CLIP_MODEL = "openai/clip-vit-base-patch32"


class ClipClassifier(Classifier):
    """Zero-shot CLIP: cosine similarity of crop and class embeddings times CLIP's logit scale, softmax.

    A class embedding is the ViLD-style ensemble: every prompt text of the class (each synonym
    in each template) is embedded and L2-normalised, the mean is taken and normalised again.
    Class embeddings are computed once per vocabulary (cached on its prompt texts). Items
    without a crop get the uniform row (no evidence).

    Args:
        model: a folder written by ``save_pretrained`` or a model id in the Hugging Face cache
            (``local_files_only``; nothing is downloaded).
        device: torch device; None picks "cuda" when available.
        batch_size: crops per image-encoder call.
        text_batch: prompt texts per text-encoder call.
    """

    name = "clip"

    def __init__(self, model: str = DEFAULT_CLIP_MODEL, device: str | None = None, batch_size: int = 32,
                 text_batch: int = 256):
        from transformers import CLIPModel, CLIPProcessor

        if int(batch_size) < 1 or int(text_batch) < 1:
            raise InvalidValueError(f"clip: batch_size and text_batch must be >= 1, got {batch_size}, {text_batch}")
        self.model_source = str(model)
        self.device = resolve_device(device)
        self.batch_size = int(batch_size)
        self.text_batch = int(text_batch)
        self.model, self.processor = load_pretrained(CLIPModel, CLIPProcessor, model, "--clip-model")
        self.model.to(self.device)
        self.text_encoder = ClipTextEncoder.from_loaded(self.model, self.processor.tokenizer, self.model_source,
                                                        self.text_batch, self.device)
        self._text_cache: dict[tuple, np.ndarray] = {}
        self._kept_embeddings: dict = {}  # item key -> image embedding [D], for `take_embeddings`

    def config(self) -> dict:
        return {"name": self.name, "model": self.model_source, "device": self.device, "batch_size": self.batch_size}

    @property
    def logit_scale(self) -> float:
        return float(self.model.logit_scale.exp().item())

    def text_embeddings(self, vocab: Vocabulary) -> np.ndarray:
        """Return the unit class embeddings [C, D] of `vocab` (template- and synonym-averaged, cached)."""
        key = vocab.cache_key()
        if key not in self._text_cache:
            self._text_cache[key] = class_embeddings(self.text_encoder, vocab)
        return self._text_cache[key]

    def image_embeddings(self, crops: list[np.ndarray]) -> np.ndarray:
        """Return unit image embeddings [N, D] of RGB uint8 crops, `batch_size` at a time."""
        import torch

        out = []
        with torch.no_grad():
            for start in range(0, len(crops), self.batch_size):
                pixels = self.processor.image_processor(images=list(crops[start:start + self.batch_size]),
                                                        return_tensors="pt")["pixel_values"].to(self.device)
                emb = projected_features(self.model.get_image_features(pixel_values=pixels)).float()
                out.append(torch.nn.functional.normalize(emb, dim=-1).cpu().numpy())
        dim = self.model.config.projection_dim
        return np.concatenate(out).astype(np.float32) if out else np.zeros((0, dim), np.float32)

    def take_embeddings(self) -> dict:
        """Return {item key: unit image embedding [D]} of the crops classified since the last call, and forget them.

        Labeling stores them per kept instance (Lang-BAGS learns its language features from them).
        """
        out, self._kept_embeddings = self._kept_embeddings, {}
        return out

    def classify(self, items: list[CropItem], vocab: Vocabulary) -> np.ndarray:
        """Return CLIP class probabilities [N, C] (uniform rows for items without a crop)."""
        items = check_items(items)
        text = self.text_embeddings(vocab)
        scores = np.full((len(items), len(vocab)), 1.0 / len(vocab))
        with_crop = [k for k, it in enumerate(items) if it.crop is not None]
        if with_crop:
            images = self.image_embeddings([items[k].crop for k in with_crop])
            for k, emb in zip(with_crop, images):
                if items[k].key is not None:
                    self._kept_embeddings[items[k].key] = emb
            logits = self.logit_scale * (images.astype(np.float64) @ text.T.astype(np.float64))
            scores[with_crop] = softmax(logits, axis=1)
        return scores
