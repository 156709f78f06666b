"""Worker processes that do not outlive their parent.

``multiprocessing`` workers are separate processes: when the parent is killed with SIGKILL
(no chance to clean up), they keep running and writing until their queue runs dry. Each
worker pool of the package calls ``die_with_parent()`` in its initializer: on Linux the kernel
then sends the worker SIGKILL as soon as its parent exits (``prctl(PR_SET_PDEATHSIG)``);
elsewhere it does nothing.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Have this process killed when its parent exits (Linux; a no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    import multiprocessing as mp

    origin = mp.parent_process()  # a multiprocessing worker knows its parent's pid
    parent = origin.pid if origin is not None else os.getppid()
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))
    if os.getppid() != parent:  # the parent died before the call: nobody will signal us
        os._exit(1)
