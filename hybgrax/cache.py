"""Where hybgrax keeps what it can rebuild: one root for every cache.

``cache_dir(name)``: ``$HYBGRAX_CACHE/name`` if ``HYBGRAX_CACHE`` is set, else
``$XDG_CACHE_HOME/hybgrax/name``, else ``~/.cache/hybgrax/name``. Used by the convex
decompositions (``vhacd``), the household objects' URDFs (``household``) and the CLI's XLA
compilation cache (``jax``). Nothing in it is needed: deleting it costs time, not results.
"""

from __future__ import annotations

import os

__all__ = ["cache_dir"]


def cache_dir(name: str) -> str:
    """The path of cache ``name`` (not created here)."""
    root = os.environ.get("HYBGRAX_CACHE")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                                 ".cache")
        root = os.path.join(base, "hybgrax")
    return os.path.join(root, name)
