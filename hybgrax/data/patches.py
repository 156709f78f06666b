"""Patches at grasp centres and their weak labels (paper §III, Fig. 2).

For every distinct grasp centre of an image, crop S×S (64×64) RGB, depth and ground-truth mask
patches, derive the object mask from the depth patch (``hybgrax.depth.object_mask_from_depth``,
as a real camera would need), and label the patch for a gripper: Q of every candidate of a
grid (one ``make_candidate_bank``, then ``jax.vmap(score_bank)`` over batches) and the
``weak_labels`` (the N_l best feasible candidates).

Scale rule (how many image pixels a patch spans)
------------------------------------------------
The gripper's widths are patch pixels and ``GripperSpec.px_per_m`` says how many of them make
a metre; the labels are only physically right if a patch pixel *is* ``1 / px_per_m`` metres.

* ``metric`` (used when the dataset has camera intrinsics, e.g. our pybullet data): one patch
  pixel spans ``s = fx / (px_per_m · z)`` image pixels, with ``z`` the median valid depth of the
  5×5 image pixels at the grasp centre (the height at which the fingers close; falls back to
  the image's median depth). At ``px_per_m = 500`` a 64 px patch is 12.8 cm wide.
* ``span`` (Jacquard and Cornell ship no intrinsics): a fixed ``span`` image pixels per patch,
  ``s = span / S``. The defaults reproduce the input GR-ConvNet (stage A) sees, so that stage B
  crops the same scale at run time: Jacquard's 1024 px images resized to 224 px, i.e. a 64 px
  patch spans ``64 · 1024 / 224 ≈ 292.6`` image px (``s ≈ 4.57``); Cornell's 640×480 images
  centre-cropped to 224 px without resizing, i.e. ``span = 64`` (``s = 1``).

Sampling: RGB is area-averaged (``cv2.INTER_AREA``) over the patch's box of ``round(S·s)``
image pixels; depth and the ground-truth mask take the nearest image pixel (keeping holes and
measured values as the sensor gave them, and the two aligned). Outside the image the border
pixels are repeated. Parallel grasps move to patch pixels: θ unchanged, opening / s.
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import jax
import numpy as np

from hybgrax.data.jacquard import Intrinsics, Grasps
from hybgrax.depth import object_mask_from_depth
from hybgrax.grids import CandidateGrid
from hybgrax.grippers import GripperSpec
from hybgrax.quality import (LABEL_Q, N_LABELS, QParams, make_candidate_bank, score_bank,
                             weak_labels)

__all__ = ["ImageRecord", "ScaleRule", "box_indices", "default_span", "grasp_centres",
           "patch_scales", "crop_patches", "make_labeller", "extract_patches", "level_image",
           "level_record"]

JACQUARD_SPAN = 64 * 1024 / 224
CORNELL_SPAN = 64.0


@dataclasses.dataclass(frozen=True)
class ImageRecord:
    """What the patch cropper needs from one dataset image.

    Attributes:
      key: the image's name in its dataset. rgb: (H, W, 3) uint8. depth: (H, W) float32 m.
      mask: (H, W) bool ground-truth object mask, or None. grasps: Grasps (DESIGN conventions).
      camera: Intrinsics or None.
    """

    key: str
    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray | None
    grasps: Grasps
    camera: Intrinsics | None = None


@dataclasses.dataclass(frozen=True)
class ScaleRule:
    """``kind="metric"`` (needs ``px_per_m`` and a camera) or ``kind="span"`` (needs ``span``)."""

    kind: str
    span: float | None = None
    px_per_m: float | None = None

    def __post_init__(self):
        if self.kind == "metric" and not (self.px_per_m and self.px_per_m > 0):
            raise ValueError(f"metric scale rule needs px_per_m > 0, got {self.px_per_m}")
        if self.kind == "span" and not (self.span and self.span > 0):
            raise ValueError(f"span scale rule needs span > 0 image px, got {self.span}")
        if self.kind not in ("metric", "span"):
            raise ValueError(f"scale rule must be 'metric' or 'span', got {self.kind!r}")


def default_span(fmt: str) -> float:
    """Image px per 64 px patch for datasets without intrinsics (module docstring)."""
    return {"jacquard": JACQUARD_SPAN, "cornell": CORNELL_SPAN}[fmt]


def grasp_centres(grasps: Grasps, decimals: int = 3):
    """Distinct grasp centres, in order of first appearance.

    Returns:
      centres: (P, 2) float64 (x, y) image px. first: (P,) int64, the first grasp line at each
      centre. counts: (P,) int64, how many lines share it.
    """
    if len(grasps) == 0:
        return np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0, np.int64)
    xy = np.stack([grasps.x, grasps.y], axis=1)
    _, first, inverse, counts = np.unique(np.round(xy, decimals), axis=0, return_index=True,
                                          return_inverse=True, return_counts=True)
    order = np.argsort(first, kind="stable")
    return xy[first[order]], first[order].astype(np.int64), counts[order].astype(np.int64)


def patch_scales(record: ImageRecord, centres: np.ndarray, rule: ScaleRule,
                 size: int = 64) -> np.ndarray:
    """(P,) float64 image pixels per patch pixel for each centre (module docstring)."""
    if rule.kind == "span":
        return np.full(len(centres), rule.span / size)
    cam = record.camera
    if cam is None:
        raise ValueError(f"{record.key}: the metric scale rule needs camera intrinsics "
                         f"(camera.json); use a fixed --span instead")
    d = record.depth
    h, w = d.shape
    out = np.empty(len(centres))
    fallback = None
    for k, (x, y) in enumerate(centres):
        c, r = int(round(x)), int(round(y))
        win = d[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3].ravel()
        win = win[np.isfinite(win) & (win > 0)]
        if win.size:
            z = float(np.sort(win)[(win.size - 1) // 2]) if win.size % 2 else float(
                np.sort(win)[win.size // 2 - 1:win.size // 2 + 1].mean())
        else:
            if fallback is None:
                ok = np.isfinite(d) & (d > 0)
                fallback = float(np.median(d[ok])) if ok.any() else float("nan")
            z = fallback
        if not z > 0:
            raise ValueError(f"{record.key}: no valid depth to set the patch scale")
        out[k] = cam.fx / (rule.px_per_m * z)
    return out


def box_indices(v, n: int, limit: int, xp=np, clip: bool = True):
    """(n,) int indices of the box of ``n`` pixels centred within half a pixel of ``v`` (ties
    round up), clipped to [0, limit) so that border pixels repeat outside the image
    (``clip=False``: unclipped, for a caller that marks the outside itself). The one rule of
    every patch crop: the labeller's (NumPy) and the pipeline's (``xp=jax.numpy``, ``v`` may
    be traced)."""
    start = xp.floor(v - (n - 1) / 2 + 0.5).astype(xp.int32)  # box centre k0 + (n−1)/2 ≈ v
    idx = start + xp.arange(n)
    return xp.clip(idx, 0, limit - 1) if clip else idx


def crop_patches(record: ImageRecord, centres: np.ndarray, scales: np.ndarray,
                 size: int = 64) -> dict:
    """Crop patches centred at ``centres`` (P, 2), ``scales[k]`` image px per patch px.

    Returns:
      dict with rgb (P, S, S, 3) uint8, depth (P, S, S) float32 and, when the record has a
      mask, mask_gt (P, S, S) bool.
    """
    h, w = record.depth.shape
    p = len(centres)
    rgb = np.empty((p, size, size, 3), np.uint8)
    depth = np.empty((p, size, size), np.float32)
    mask = np.empty((p, size, size), bool) if record.mask is not None else None
    for k, ((x, y), s) in enumerate(zip(centres, scales)):
        n = max(1, int(round(size * s)))
        rows, cols = box_indices(y, n, h), box_indices(x, n, w)
        if rows[-1] - rows[0] == n - 1 and cols[-1] - cols[0] == n - 1:  # inside: a view
            crop = record.rgb[rows[0]:rows[0] + n, cols[0]:cols[0] + n]
        else:
            crop = record.rgb[rows[:, None], cols[None, :]]
        interp = cv2.INTER_AREA if n >= size else cv2.INTER_LINEAR
        rgb[k] = cv2.resize(crop, (size, size), interpolation=interp)
        # Nearest pixel: patch pixel j samples box pixel floor((j + 0.5) · n / S).
        pick = np.minimum(((np.arange(size) + 0.5) * n / size).astype(np.int64), n - 1)
        rr, cc = rows[pick][:, None], cols[pick][None, :]
        depth[k] = record.depth[rr, cc]
        if mask is not None:
            mask[k] = record.mask[rr, cc]
    out = {"rgb": rgb, "depth": depth}
    if mask is not None:
        out["mask_gt"] = mask
    return out


def make_labeller(spec: GripperSpec, grid: CandidateGrid, params: QParams = LABEL_Q, *,
                  size: int = 64, n_labels: int = N_LABELS, label_mask: str = "depth",
                  min_height: float = 0.01):
    """A jitted ``label(depth, mask_gt) -> dict`` for batches of patches.

    The candidate bank is rendered once here; each call scores a (B, S, S) batch with
    ``jax.vmap(score_bank)``. Keep B fixed (pad) to avoid recompiles.

    Args:
      spec, grid, params: the gripper, its candidate grid and Q's weights.
      label_mask: "depth" (the paper: mask from the depth patch) or "gt" (ground-truth mask).
      min_height: metres above the table for ``object_mask_from_depth``.

    Returns:
      label(depth (B, S, S) float32, mask_gt (B, S, S) bool) -> dict of numpy arrays:
      mask (B, S, S) bool (from depth), feasible (B, A, W) bool, label_theta / label_width /
      label_q (B, N) float32, label_index (B, N) int32, label_valid (B, N) bool.
    """
    if label_mask not in ("depth", "gt"):
        raise ValueError(f"label_mask must be 'depth' or 'gt', got {label_mask!r}")
    bank = jax.jit(make_candidate_bank, static_argnums=2)(spec, grid, size, params.margin)

    @jax.jit
    def run(bank, grid, params, depth, mask_gt):
        mask = jax.vmap(functools.partial(object_mask_from_depth, min_height=min_height))(depth)
        target = mask if label_mask == "depth" else mask_gt
        terms = jax.vmap(score_bank, in_axes=(0, None, None))(target, bank, params)
        wl = jax.vmap(functools.partial(weak_labels, n=n_labels),
                      in_axes=(0, 0, None))(terms.q, terms.feasible, grid)
        return dict(mask=mask, feasible=terms.feasible, label_theta=wl.thetas,
                    label_width=wl.widths, label_q=wl.q, label_index=wl.index,
                    label_valid=wl.valid)

    def label(depth, mask_gt):
        depth = np.asarray(depth, np.float32)
        if depth.ndim != 3 or depth.shape[1:] != (size, size):
            raise ValueError(f"depth patches must be (B, {size}, {size}), got {depth.shape}")
        out = run(bank, grid, params, depth, np.asarray(mask_gt, bool))
        return {k: np.asarray(v) for k, v in out.items()}

    return label


@functools.lru_cache(maxsize=None)
def _leveller(min_height: float):
    from hybgrax.depth import level_table

    return jax.jit(functools.partial(level_table, min_height=min_height))


def level_image(depth: np.ndarray, min_height: float = 0.01) -> np.ndarray:
    """(H, W) float32 ``depth`` with its table's plane levelled out (``hybgrax.depth.
    level_table``, holes kept; jitted once per shape): what ``HybGrasp.crop`` cuts GAdaNext's
    patches from."""
    return np.asarray(_leveller(float(min_height))(np.asarray(depth, np.float32)), np.float32)


def level_record(record: ImageRecord, min_height: float = 0.01) -> ImageRecord:
    """``record`` with its depth levelled (``level_image``)."""
    return dataclasses.replace(record, depth=level_image(record.depth, min_height))


def extract_patches(record: ImageRecord, rule: ScaleRule, size: int = 64, *,
                    level: bool = True, min_height: float = 0.01) -> dict:
    """Every distinct grasp centre of ``record`` as unlabelled patches plus their metadata.

    ``level`` (default): the depth patches are cut from the image with its table's plane
    levelled out (``level_record``), as the pipeline cuts GAdaNext's (``HybGrasp.crop``), so
    that a network trained on these patches sees at training what it sees at prediction. A
    tilted camera's table ramps across a patch: Jacquard's recedes 14.2 cm over the image, 4 cm
    across a 64 px patch. The scale rule reads the depth as measured. ``min_height``: the
    plane fit's (``hybgrax.depth.table_plane``).

    Returns:
      dict of (P, ...) arrays: rgb, depth, [mask_gt], centre (P, 2) float32 image px,
      scale (P,) float32 image px per patch px, pm_theta (P,) float32 rad and pm_width (P,)
      float32 patch px (the first parallel grasp at that centre), n_parallel (P,) int32.
    """
    centres, first, counts = grasp_centres(record.grasps)
    scales = patch_scales(record, centres, rule, size)
    out = crop_patches(level_record(record, min_height) if level else record, centres, scales,
                       size)
    out["centre"] = centres.astype(np.float32).reshape(-1, 2)
    out["scale"] = scales.astype(np.float32)
    out["pm_theta"] = np.asarray(record.grasps.theta)[first].astype(np.float32)
    out["pm_width"] = (np.asarray(record.grasps.opening)[first] / scales).astype(np.float32)
    out["n_parallel"] = counts.astype(np.int32)
    return out
