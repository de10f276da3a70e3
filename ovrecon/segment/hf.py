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
    if path.is_dir():
        check_model_folder(path, model_cls, what)
    try:
        loaded_model = model_cls.from_pretrained(str(path) if path.is_dir() else source, local_files_only=True)
        processor = processor_cls.from_pretrained(str(path) if path.is_dir() else source, local_files_only=True)
    except (OSError, ValueError) as exc:
        where = "directory" if path.is_dir() else "model id (not a directory, looked up in the Hugging Face cache only)"
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{what} {source}: cannot load this {where}: {first_line}") from exc
    loaded_model.eval()
    return loaded_model, processor


MAX_CONFIG_BYTES = 1 << 20  # a transformers config.json is a few kB


def check_model_folder(path: Path, model_cls, what: str) -> None:
    """Refuse a model folder whose ``config.json`` is missing, unreadable or of another model type.

    A CLIP folder given as ``--sam-model`` would otherwise load with transformers' warning and a
    model of random weights (or a traceback); this reads only the folder's config.json (at most
    1 MiB) and compares its ``model_type`` with the one `model_cls` is for.
    """
    import json

    config = path / "config.json"
    try:
        size = config.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(f"{what} {path}: cannot load this directory: config.json of {size:,} bytes is not a transformers config")
        data = json.loads(config.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{what} {path}: cannot load this directory: no config.json (not a transformers model folder)") from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ConfigError(f"{what} {path}: cannot load this directory: unreadable config.json ({type(exc).__name__})") from None
    found = data.get("model_type") if isinstance(data, dict) else None
    expected = getattr(getattr(model_cls, "config_class", None), "model_type", None)
    if not isinstance(found, str):
        raise ConfigError(f"{what} {path}: cannot load this directory: config.json names no model_type")
    if expected and found != expected:
        raise ConfigError(f"{what} {path}: cannot load this directory: a '{found[:40]}' model folder, not a '{expected}' one")


def resolve_device(device: str | None) -> str:
    """Return `device`, or "cuda" when available and None was given, else "cpu"."""
    if device:
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"
