"""The pipeline's answer (``RankedGrasps``) and the check of its input images."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hybgrax.images import MIN_IMAGE_SIDE, integer_depth_hint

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
    """(rgb (B, H, W, 3), depth (B, H, W) float32, single) from one image or a batch;
    ValueError naming what is wrong with them."""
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
    return rgb, depth.astype(np.float32), single
