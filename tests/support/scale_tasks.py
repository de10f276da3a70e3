"""Task functions for the engine tests: importable by spawned workers (tests/ is on their sys.path)."""

from __future__ import annotations

import os
import signal
from pathlib import Path


def square(payload: dict) -> dict:
    return {"value": payload["x"] ** 2, "pid": os.getpid()}


def fail_on_odd(payload: dict) -> dict:
    if payload["x"] % 2:
        raise ValueError(f"odd input {payload['x']}\nsecond line")
    return {"value": payload["x"]}


def die_once(payload: dict) -> dict:
    """SIGKILL the worker on the first attempt (a marker file remembers it), succeed on the next."""
    marker = Path(payload["marker"])
    if not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return {"value": payload["x"], "pid": os.getpid()}


def die_always(payload: dict) -> dict:
    os.kill(os.getpid(), signal.SIGKILL)


def visible_gpus(payload: dict) -> dict:
    return {"cuda_visible_devices": os.environ.get("CUDA_VISIBLE_DEVICES"), "pid": os.getpid()}
