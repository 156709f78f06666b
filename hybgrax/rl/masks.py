"""Object masks for DRLR: a deterministic shape generator and a loader for mask files.

Generated shapes (development data until the Data issue's labelled patch sets exist): every mask
is the union of 1–3 primitives — ellipse, box, L or T — each rotated and placed near the patch
centre (σ = S/10), with half-extents in [S/20, S/4]. ``shape_mask(key)`` is a pure function of
its key, so a bank drawn from a seed is the same on every machine.

Mask files (``load_mask_set``): a directory of ``.npy`` / ``.npz`` files, or one such file.

* ``.npy``: a (S, S) or (N, S, S) array, bool or 0/1.
* ``.npz``: the *patch-set schema* below; a file with no ``masks`` key contributes every
  array of shape (S, S) or (N, S, S) it holds.

Patch-set schema (what a Data shard writes so that DRLR reads it without code changes)::

    masks          (N, S, S) bool     object masks (ground truth or depth-derived)
    label_thetas   (N, K) float32     optional: weak labels / GAdaNext outputs, radians
    label_widths   (N, K) float32     optional: px
    label_valid    (N, K) bool        optional: which of the K slots hold a label
    gripper        () str             optional: the gripper the labels are for

Labels are used only when every file carries them and ``gripper`` matches (when present);
otherwise the caller computes weak labels with ``hybgrax.quality``. A patch set written by
``hybgrax label`` (a folder with ``manifest.json``) is read with ``hybgrax.data.shards``, the one
patch-set reader; another layout plugs in by building a ``MaskSet``.
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hybgrax.render import pixel_grid

__all__ = ["shape_mask", "shape_bank", "MaskSet", "load_mask_set", "split_indices", "SHAPE_KINDS"]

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


def _as_stack(arr, name: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1] != arr.shape[2]:
        raise ValueError(f"{name}: masks must be (S, S) or (N, S, S), got {arr.shape}")
    if arr.dtype != bool and not np.isin(np.unique(arr), (0, 1)).all():
        raise ValueError(f"{name}: masks must be bool or 0/1, got values of dtype {arr.dtype}")
    return arr.astype(bool)


def _load_file(path: str):
    name = os.path.basename(path)
    if path.endswith(".npy"):
        return _as_stack(np.load(path), name), None
    with np.load(path, allow_pickle=False) as z:
        if "masks" in z.files:
            masks = _as_stack(z["masks"], name)
            labels = None
            if all(k in z.files for k in ("label_thetas", "label_widths", "label_valid")):
                labels = tuple(np.asarray(z[k]) for k in ("label_thetas", "label_widths",
                                                          "label_valid"))
                labels += (str(z["gripper"]) if "gripper" in z.files else None,)
            return masks, labels
        stacks = [_as_stack(z[k], f"{name}:{k}") for k in z.files if np.ndim(z[k]) in (2, 3)]
        if not stacks:
            raise ValueError(f"{name}: no (S, S) or (N, S, S) arrays in it")
        return np.concatenate(stacks), None


def _load_patch_set(path: str, gripper: str | None) -> MaskSet:
    """A labelled patch set written by ``hybgrax label`` (``hybgrax.data.shards``): the
    depth-derived object masks, and its weak labels when they are for ``gripper``."""
    from hybgrax.data.shards import load_patch_set

    ps = load_patch_set(path)
    d = ps.get(np.arange(len(ps)), ["mask", "label_theta", "label_width", "label_valid"])
    if gripper is not None and ps.manifest["config"]["gripper"]["name"] != gripper:
        return MaskSet(d["mask"], source=f"{path} (labels for another gripper dropped)")
    return MaskSet(d["mask"], d["label_theta"], d["label_width"], d["label_valid"], source=path)


def load_mask_set(path: str, gripper: str | None = None) -> MaskSet:
    """Load masks (and labels, when present) from a directory or a file. See the module doc.

    Args:
      path: a directory of ``.npy``/``.npz`` files (read in sorted order) or one file.
      gripper: the gripper name the labels must be for; labels for another are dropped.

    Raises:
      FileNotFoundError: if the path does not exist. ValueError: no masks, or bad shapes.
    """
    if os.path.isfile(os.path.join(path, "manifest.json")):
        return _load_patch_set(path, gripper)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no such mask file or directory: {path}")
    if os.path.isdir(path):
        files = sorted(os.path.join(path, f) for f in os.listdir(path)
                       if f.endswith((".npy", ".npz")))
        if not files:
            raise ValueError(f"{path}: no .npy or .npz files in this directory")
    else:
        files = [path]
    masks, labels = zip(*(_load_file(f) for f in files))
    sizes = {m.shape[1] for m in masks}
    if len(sizes) != 1:
        raise ValueError(f"{path}: masks of different sizes {sorted(sizes)}")
    out = MaskSet(masks=np.concatenate(masks), source=os.path.abspath(path))
    usable = all(lb is not None and (gripper is None or lb[3] in (None, gripper))
                 for lb in labels)
    if usable:
        k = {lb[0].shape[1] for lb in labels}
        if len(k) == 1:
            th, wd, va = (np.concatenate([lb[i] for lb in labels]) for i in range(3))
            out = out._replace(label_thetas=th.astype(np.float32),
                               label_widths=wd.astype(np.float32),
                               label_valid=va.astype(bool))
    return out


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
