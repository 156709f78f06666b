"""pybullet with its C-level chatter kept off our standard output.

pybullet prints from C straight to file descriptor 1: ``b3Error`` / ``b3Warning`` lines and
URDF parser errors when it loads files. Where our own output is on stdout (``--json`` results,
``predict``'s grasps) those lines would be glued to it. ``quiet()`` points descriptor 1 at descriptor 2 for the duration of a block (flushing
Python's and C's buffers on both sides of the switch), so pybullet's messages still reach the
user, on stderr. ``p`` and ``pybullet_data`` are imported with descriptors 1 and 2 at
/dev/null (the import's only output is a build-time banner); every module of ``hybgrax.sim`` imports them
from here and loads files inside ``quiet()``. (``hybgrax.cli.keep_stdout_ours`` moves
descriptor 1 to stderr for a whole command, which also covers pybullet's destructors.)
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys

__all__ = ["p", "pybullet_data", "quiet"]

_LIBC = ctypes.CDLL(None)


def _flush():
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError, OSError):
            pass
    _LIBC.fflush(None)  # C's stdio buffer: pybullet's printf output when stdout is a pipe


@contextlib.contextmanager
def quiet():
    """Within the block, whatever is written to file descriptor 1 goes to descriptor 2."""
    _flush()
    try:
        saved = os.dup(1)
    except OSError:  # no descriptor 1 (a daemon): nothing to protect
        yield
        return
    os.dup2(2, 1)
    try:
        yield
    finally:
        _flush()
        os.dup2(saved, 1)
        os.close(saved)


@contextlib.contextmanager
def _banner_dropped():
    """Descriptors 1 and 2 at /dev/null while pybullet is imported: its C code prints a
    "pybullet build time: …" banner to stderr, which would otherwise lead every error message
    of a command that simulates. (An import error is an exception, not output: it still
    reaches the user.)"""
    _flush()
    try:
        saved, null = (os.dup(1), os.dup(2)), os.open(os.devnull, os.O_WRONLY)
    except OSError:
        yield
        return
    os.dup2(null, 1)
    os.dup2(null, 2)
    try:
        yield
    finally:
        _flush()
        for fd, old in zip((1, 2), saved):
            os.dup2(old, fd)
            os.close(old)
        os.close(null)


with _banner_dropped():
    import pybullet as p
    import pybullet_data
