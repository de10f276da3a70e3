"""Worker processes that do not outlive the command that started them.

A ``--jobs`` pool's workers would otherwise keep writing into the run directory for seconds
after the parent was killed (kill -9 gives the parent no chance to stop them), while a resumed
run already holds the directory's lock.
"""

from __future__ import annotations

import ctypes
import os
import signal
import threading
import time

_PR_SET_PDEATHSIG = 1


def exit_with_parent(parent_pid: int, poll_s: float = 0.2) -> None:
    """Make the calling worker process exit as soon as the process `parent_pid` is gone.

    On Linux the kernel sends SIGKILL when the parent dies (prctl PR_SET_PDEATHSIG); elsewhere
    a daemon thread polls the parent pid. Either way a parent that died before the call is
    caught by the first check.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        def watch():
            while os.getppid() == parent_pid:
                time.sleep(poll_s)
            os._exit(1)

        threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()
    if os.getppid() != parent_pid:
        os._exit(1)
