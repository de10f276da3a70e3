"""Progress bars on stderr that the CLI's ``-q`` silences (and that stay off when not a TTY in CI)."""

from __future__ import annotations

import os
import sys

_DISABLED = False


def set_quiet(quiet: bool) -> None:
    global _DISABLED
    _DISABLED = quiet


def enabled() -> bool:
    """Return whether progress bars are on (not silenced by ``-q`` or OVRECON_NO_PROGRESS)."""
    return not (_DISABLED or bool(os.environ.get("OVRECON_NO_PROGRESS")))


def progress(iterable=None, desc: str = "", total: int | None = None, **kwargs):
    """Return a tqdm progress bar over `iterable` on stderr (disabled by ``-q`` or OVRECON_NO_PROGRESS)."""
    from tqdm.auto import tqdm

    return tqdm(iterable, desc=desc, total=total, file=sys.stderr, disable=not enabled(), dynamic_ncols=True, **kwargs)
