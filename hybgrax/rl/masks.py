"""Object masks for DRLR: a deterministic shape generator and the ``MaskSet`` container.

Generated shapes (development data until the Data issue's labelled patch sets exist): every mask
is the union of 1–3 primitives — ellipse, box, L or T — each rotated and placed near the patch
centre (σ = S/10), with half-extents in [S/20, S/4]. ``shape_mask(key)`` is a pure function of
its key, so a bank drawn from a seed is the same on every machine.

Mask files are read by ``hybgrax.rl.io.load_mask_set`` (its docstring gives the schema).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hybgrax.render import pixel_grid

__all__ = ["shape_mask", "shape_bank", "MaskSet", "split_indices", "SHAPE_KINDS"]

SHAPE_KINDS = ("ellipse", "box", "L", "T")
_MAX_PARTS = 3


def _primitive(u, v, kind, a, b, t):
    """Membership of pixel coordinates (u, v) in the local frame of one primitive."""
    ellipse = (u / a) ** 2 + (v / b) ** 2 <= 1.0
    box = (jnp.abs(u) <= a) & (jnp.abs(v) <= b)
    el = ((jnp.abs(u) <= a) & (v >= -b) & (v <= -b + t)) | (
        (u >= -a) & (u <= -a + t) & (jnp.abs(v) <= b))
    tee = ((jnp.abs(u) <= a) & (v <= b) & (v >= b - t)) | (
        (jnp.abs(u) <= t / 2) & (jnp.abs(v) <= b))
    return jnp.stack([ellipse, box, el, tee])[kind]


def shape_mask(key, size: int = 64):
    """One object mask: the union of 1–3 random primitives.

    Args:
      key: a ``jax.random.key``.
      size: static patch size S.

    Returns:
      (S, S) bool. Never empty (the first primitive always covers the centre region it is
      drawn around, whose half-extent is ≥ S/20).
    """
    x, y = pixel_grid(size)
    k_n, k_parts = jax.random.split(key)
    n = jax.random.randint(k_n, (), 1, _MAX_PARTS + 1)

    def part(k, i):
        kc, ks, kr, kk, kt = jax.random.split(k, 5)
        centre = jax.random.normal(kc, (2,)) * (size / 10.0)
        a, b = jax.random.uniform(ks, (2,), minval=size / 20.0, maxval=size / 4.0)
        rot = jax.random.uniform(kr, (), maxval=math.pi)
        kind = jax.random.randint(kk, (), 0, len(SHAPE_KINDS))
        t = jnp.minimum(a, b) * jax.random.uniform(kt, (), minval=0.5, maxval=1.0)
        dx, dy = x - centre[0], y - centre[1]
        u = dx * jnp.cos(rot) + dy * jnp.sin(rot)
        v = -dx * jnp.sin(rot) + dy * jnp.cos(rot)
        return _primitive(u, v, kind, a, b, t) & (i < n)

    keys = jax.random.split(k_parts, _MAX_PARTS)
    parts = jax.vmap(part)(keys, jnp.arange(_MAX_PARTS))
    return jnp.any(parts, axis=0)


def shape_bank(key, n: int, size: int = 64) -> np.ndarray:
    """``n`` generated masks, (n, S, S) bool (NumPy): mask i is
    ``shape_mask(jax.random.fold_in(key, i))``, so a bank is a prefix of any larger one.

    Generated in blocks of 64 through one jitted function (any n compiles once per size).
    """
    if n < 1:
        raise ValueError(f"need at least one mask, got n={n}")
    blocks = [np.asarray(_bank(key, jnp.arange(i, i + _BLOCK), size))
              for i in range(0, n, _BLOCK)]
    return np.concatenate(blocks)[:n]


_BLOCK = 64
_bank = jax.jit(jax.vmap(lambda key, i, size: shape_mask(jax.random.fold_in(key, i), size),
                         in_axes=(None, 0, None)), static_argnums=2)


class MaskSet(NamedTuple):
    """Masks, and optionally per-mask initial poses (labels). Arrays are NumPy.

    masks: (N, S, S) bool. label_thetas, label_widths: (N, K) float32 or None. label_valid:
    (N, K) bool or None. source: where they came from (for model cards).
    """

    masks: np.ndarray
    label_thetas: np.ndarray | None = None
    label_widths: np.ndarray | None = None
    label_valid: np.ndarray | None = None
    source: str = ""

    def take(self, idx, source: str | None = None) -> "MaskSet":
        """The masks (and labels) at ``idx``."""
        pick = lambda a: None if a is None else a[idx]
        return MaskSet(self.masks[idx], pick(self.label_thetas), pick(self.label_widths),
                       pick(self.label_valid), self.source if source is None else source)

    def subsample(self, n: int | None) -> "MaskSet":
        """At most ``n`` masks, evenly spaced (``hybgrax.data.shards.evenly_spaced``);
        ``None`` or ``n ≥ N``: unchanged."""
        from hybgrax.data.shards import evenly_spaced

        total = len(self.masks)
        if n is None or n >= total:
            return self
        if n < 2:
            raise ValueError(f"need at least 2 masks, got max {n}")
        return self.take(evenly_spaced(total, n),
                         f"{self.source} (every {total / n:.2f}th: {n} of {total})")


def split_indices(n: int, test_fraction: float = 0.1, seed: int = 0):
    """A deterministic train/test split of ``n`` items (the paper's 9:1).

    Returns:
      (train_idx, test_idx): int arrays, disjoint, together ``range(n)``; test has at least one
      item when n ≥ 2.
    """
    if not 0.0 <= test_fraction < 1.0:
        raise ValueError(f"test_fraction must be in [0, 1), got {test_fraction}")
    perm = np.random.default_rng(seed).permutation(n)
    n_test = int(round(n * test_fraction))
    if n >= 2 and test_fraction > 0:
        n_test = max(n_test, 1)
    return np.sort(perm[n_test:]), np.sort(perm[:n_test])
