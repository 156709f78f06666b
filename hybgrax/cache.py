"""Where hybgrax keeps what it can rebuild: one root for every cache.

``cache_dir(name)``: ``$HYBGRAX_CACHE/name`` if ``HYBGRAX_CACHE`` is set, else
``$XDG_CACHE_HOME/hybgrax/name``, else ``~/.cache/hybgrax/name``. Used by the convex
decompositions (``vhacd``), the household objects' URDFs (``household``) and the CLI's XLA
compilation cache (``jax``). Nothing in it is needed: deleting it costs time, not results.
``tree_digest(root)``: what a cached result depends on in a folder (the package's files for
the physics runs' cache, a GR-ConvNet workdir for ``hybgrax.eval.rgbd``).
"""

from __future__ import annotations

import hashlib
import os

__all__ = ["cache_dir", "tree_digest"]


def cache_dir(name: str) -> str:
    """The path of cache ``name`` (not created here)."""
    root = os.environ.get("HYBGRAX_CACHE")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                                 ".cache")
        root = os.path.join(base, "hybgrax")
    return os.path.join(root, name)


def tree_digest(root: str) -> str:
    """SHA-256 hex of every file under ``root`` (relative path, NUL, content; in sorted
    order), ``__pycache__`` folders and ``.pyc`` files left out."""
    h = hashlib.sha256()
    for d, dirs, files in os.walk(root):
        dirs[:] = sorted(x for x in dirs if x != "__pycache__")
        for f in sorted(files):
            if not f.endswith(".pyc"):
                path = os.path.join(d, f)
                with open(path, "rb") as fh:
                    h.update(os.path.relpath(path, root).encode() + b"\0" + fh.read())
    return h.hexdigest()
