"""The pipeline's answer (``RankedGrasps``) and the check of its input images."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hybgrax.images import DEPTH_RANGE_M, MIN_IMAGE_SIDE, guess_depth_unit, integer_depth_hint

__all__ = ["RankedGrasps", "check_images"]


@struct.dataclass
class RankedGrasps:
    """The ``k`` candidates of one image, best first (arrays (k,), or (B, k) for a batch).

    x, y: grasp centre, column / row in the *input* image's pixels; theta: radians (DESIGN.md:
    the gripper's closing axis, counter-clockwise in the image), in [0, 2π); width: opening in
    input-image pixels; width_px: opening in the gripper's patch pixels (metres =
    width_px / spec.px_per_m); quality: GR-ConvNet's smoothed quality at the point; score: the
    pose's own score (GAdaNext's sigmoid for ``hybgrasp`` / ``gadanext``, feasibility-gated
    sigmoid of Q/100 for ``rule`` / ``drlr``, GR-ConvNet's quality for ``pm``); feasible: the
    pose passes the footprint/sweep check on the observed (dilated) mask; valid: the point is a
    GR-ConvNet peak above the threshold *and* its patch holds object pixels (False: no
    grasp there; an image where no slot is valid is "no grasp found"); evaluated: the
    variant's pose was computed there (``HybGrasp.cascade`` stops at the first feasible one;
    an unevaluated slot holds GR-ConvNet's rectangle, score 0, feasible False); height: the
    fingertips' height above the table, metres, that the grasp is planned for (the open
    fingers are lowered to it, then close: ``HybGrasp.grasp_heights``); tip_depth: the
    same point as the input's depth reads it, metres from the camera.
    """

    x: jnp.ndarray
    y: jnp.ndarray
    theta: jnp.ndarray
    width: jnp.ndarray
    width_px: jnp.ndarray
    quality: jnp.ndarray
    score: jnp.ndarray
    feasible: jnp.ndarray
    valid: jnp.ndarray
    evaluated: jnp.ndarray
    height: jnp.ndarray
    tip_depth: jnp.ndarray

    def to_list(self) -> list[dict]:
        """The valid, evaluated candidates of one image as JSON-able dicts (θ in degrees),
        best first."""
        a = jax.tree.map(np.asarray, self)
        if a.x.ndim != 1:
            raise ValueError("to_list takes one image's grasps; index the batch first")
        return [dict(x=float(a.x[i]), y=float(a.y[i]),
                     theta_deg=round(math.degrees(float(a.theta[i])), 4),
                     width=float(a.width[i]), width_px=float(a.width_px[i]),
                     quality=float(a.quality[i]), score=float(a.score[i]),
                     feasible=bool(a.feasible[i]), height_m=float(a.height[i]),
                     tip_depth_m=float(a.tip_depth[i])) for i in range(a.x.size)
                if a.valid[i] and a.evaluated[i]]


def check_images(rgb, depth):
    """(rgb (B, H, W, 3) uint8 or float32 [0, 1], depth (B, H, W) float32, single) from one
    image or a batch; ValueError naming what is wrong with them.

    Refused rather than guessed, because each would otherwise give a silent "no grasp" or a
    grasp computed on a saturated image: RGB that is neither 8-bit nor float in [0, 1]
    (float 0–255, uint16, negative values, NaN, bool; integer 0–255, e.g. from a list, is
    taken as uint8), and float depth whose median valid reading is no tabletop camera's
    distance (``DEPTH_RANGE_M``, as ``images.read_depth``: millimetres passed as metres).
    Depth without a valid reading is left to the pipeline: "no grasp found".
    """
    rgb, depth = np.asarray(rgb), np.asarray(depth)
    single = rgb.ndim == 3
    if single:
        rgb, depth = rgb[None], depth[None]
    if rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ValueError(f"rgb must be (H, W, 3) or (B, H, W, 3), got {rgb.shape} {rgb.dtype}")
    if depth.shape != rgb.shape[:3]:
        raise ValueError(f"depth must be {rgb.shape[1:3]} like the rgb (per image), got "
                         f"{depth.shape[1:] if depth.ndim == 3 else depth.shape}")
    if min(rgb.shape[1:3]) < MIN_IMAGE_SIDE:
        raise ValueError(f"image too small: {rgb.shape[1]}×{rgb.shape[2]} px (need ≥ "
                         f"{MIN_IMAGE_SIDE})")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be float metres, got {depth.dtype} ("
                         + integer_depth_hint(depth, "multiply by {unit}") + ")")
    return _checked_rgb(rgb), _checked_depth(depth), single


def _checked_rgb(rgb: np.ndarray) -> np.ndarray:
    if rgb.dtype == np.uint8:
        return rgb
    kind = "8-bit (uint8, 0–255) or float in [0, 1]"
    if np.issubdtype(rgb.dtype, np.integer):
        lo, hi = int(rgb.min()), int(rgb.max())
        if lo < 0 or hi > 255:
            raise ValueError(f"rgb must be {kind}; got {rgb.dtype} with values {lo}…{hi}")
        return rgb.astype(np.uint8)
    if not np.issubdtype(rgb.dtype, np.floating):
        raise ValueError(f"rgb must be {kind}; got {rgb.dtype}")
    if not np.all(np.isfinite(rgb)):
        raise ValueError(f"rgb holds NaN or ±inf; it must be {kind}")
    lo, hi = float(rgb.min()), float(rgb.max())
    if lo < -RGB_SLACK or hi > 1 + RGB_SLACK:
        hint = "; divide by 255, or pass uint8" if hi <= 255 and lo >= 0 else ""
        raise ValueError(f"float rgb must lie in [0, 1], got values {lo:g}…{hi:g}{hint}")
    return np.clip(rgb, 0, 1).astype(np.float32)


RGB_SLACK = 1e-3  # float rgb this far outside [0, 1] is rounding, clipped; beyond, refused


def _checked_depth(depth: np.ndarray) -> np.ndarray:
    depth = depth.astype(np.float32)
    for i, d in enumerate(depth):
        sample = d[::4, ::4]  # 1/16 of the pixels: the median's check costs < 0.1 ms
        sample = sample[np.isfinite(sample) & (sample > 0)]
        if not sample.size:
            continue  # no valid reading: the pipeline's "no grasp found"
        med = float(np.median(sample))
        if not DEPTH_RANGE_M[0] <= med <= DEPTH_RANGE_M[1]:
            where = f"image {i}'s" if depth.shape[0] > 1 else "its"
            unit = guess_depth_unit(np.round(sample).astype(np.int64))
            hint = (f"in {unit[1]} that is {med * unit[0]:.3g} m; multiply by {unit[0]:g}"
                    if unit else "multiply by the metres per unit it is stored in")
            raise ValueError(f"depth must be metres from the camera, a tabletop distance "
                             f"({DEPTH_RANGE_M[0]:g}–{DEPTH_RANGE_M[1]:g} m), but {where} "
                             f"median valid reading is {med:g}: {hint}")
    return depth
