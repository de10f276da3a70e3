"""Loading Hugging Face transformers models from a local folder or the user's cache, never the network."""

from __future__ import annotations

import os
from pathlib import Path

from ovrecon.errors import ConfigError


def load_pretrained(model_cls, processor_cls, model: str | os.PathLike, what: str):
    """Return ``(model, processor)`` loaded from a directory or a model id already in the HF cache.

    Args:
        model_cls: e.g. ``transformers.SamModel``.
        processor_cls: e.g. ``transformers.SamProcessor``.
        model: a directory written by ``save_pretrained`` or a hub id such as
            ``"facebook/sam-vit-base"``; ids are looked up with ``local_files_only=True``.
        what: the option name for error messages (``"--sam-model"``).

    Raises:
        ConfigError: naming the option when the folder or the cached id cannot be loaded.
    """
    source = os.fspath(model)
    path = Path(source).expanduser()
    # A hub id is "name" or "org/name"; anything else that is not a folder is a missing folder.
    from ovrecon.progress import enabled

    if not enabled():  # transformers' own "Loading weights" bar follows -q / OVRECON_NO_PROGRESS too
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()
    looks_like_path = path.exists() or source.startswith((".", "/", "~")) or source.count("/") > 1
    if looks_like_path and not path.is_dir():
        raise ConfigError(f"{what} {source}: no such model directory")
    try:
        loaded_model = model_cls.from_pretrained(str(path) if path.is_dir() else source, local_files_only=True)
        processor = processor_cls.from_pretrained(str(path) if path.is_dir() else source, local_files_only=True)
    except (OSError, ValueError) as exc:
        where = "directory" if path.is_dir() else "model id (not a directory, looked up in the Hugging Face cache only)"
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{what} {source}: cannot load this {where}: {first_line}") from exc
    loaded_model.eval()
    return loaded_model, processor


def resolve_device(device: str | None) -> str:
    """Return `device`, or "cuda" when available and None was given, else "cpu"."""
    if device:
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"
