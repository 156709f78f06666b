"""Worker processes that do not outlive their parent, and that fail rather than hang.

``multiprocessing`` workers are separate processes: when the parent is killed with SIGKILL
(no chance to clean up), they keep running and writing until their queue runs dry. Each
worker pool of the package calls ``die_with_parent()`` in its initializer: on Linux the kernel
then sends the worker SIGKILL as soon as its parent exits (``prctl(PR_SET_PDEATHSIG)``);
elsewhere it does nothing.

``spawn_map`` runs the package's pools (spawn processes: JAX must not be forked). It is a
``ProcessPoolExecutor``, not a ``multiprocessing.Pool``: a ``Pool`` replaces a worker that
dies and waits on for ever. That is what happens when a user's script calls
``hybgrax.eval.runner.evaluate(..., workers=2)`` at its top level, without ``if __name__ ==
"__main__":``. Each spawned worker re-imports the script, fails to start a pool of its own,
and dies; ``Pool`` started a new one. Measured: the call hung until killed, its stderr
filling with multiprocessing's message. The executor instead fails the call with
``WorkerError``, which says what to check.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

__all__ = ["die_with_parent", "spawn_map", "WorkerError"]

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


class WorkerError(RuntimeError):
    """A worker process stopped before its work was done."""


def spawn_map(fn, tasks, workers: int, initializer=None, initargs=()):
    """Yield ``fn(task)`` for every task, in order, computed by ``workers`` spawn processes
    that each run ``initializer(*initargs)`` first. A worker that dies raises
    ``WorkerError``; an exception raised by ``fn`` is re-raised as it is."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    tasks = list(tasks)
    try:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                                 initializer=initializer, initargs=initargs) as pool:
            yield from pool.map(fn, tasks, chunksize=max(1, len(tasks) // (8 * workers)))
    except BrokenProcessPool as e:
        raise WorkerError(
            f"a worker process stopped ({e}). If this was called from a script of yours, "
            f"its top level needs `if __name__ == \"__main__\":` (spawned workers re-import "
            f"the script; multiprocessing's message above says so); otherwise workers=1 runs "
            f"the same work in this process and shows where it fails") from None
