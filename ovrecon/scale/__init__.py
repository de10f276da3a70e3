"""Whole datasets: one stage function per scene on an engine (a local process pool, or Ray), resumable.

`engine` runs task functions in long-lived workers and retries a task whose worker died;
`driver` skips what is finished on disk and records every scene's fate in ROOT/dataset.json
and ROOT/summary.md; `stages` wraps the single-scene label and reconstruct code unchanged;
`plan` estimates a run from measured costs. Stages stay unaware of the engine.
"""
