"""Rasterize a gripper pose on an S×S patch: the open footprint O(θ, w) and closing sweep C(θ, w).

Pure JAX, written for one pose; batch with ``jax.vmap``. Conventions (DESIGN.md): row = y (down),
col = x (right); the patch centre is ((S-1)/2, (S-1)/2); θ = 0 puts the gripper's x axis along
+x and θ grows counter-clockwise as seen in the image.

Pixel membership is decided at pixel centres, in each finger's own frame: ``s`` along the
finger's ray (outwards) and ``l`` across it (towards +90°). With ``o, L, t`` the finger's offset,
length and thickness and ``d = w / 2``:

* finger at width w:   ``d <= s < d + L``            and ``|l - o| <= t / 2``
* sweep while closing: ``close_distance <= s < d + L`` and ``|l - o| <= t / 2``

i.e. the sweep is every pixel a finger passes over on its way from w to closed (it contains the
open finger). The palm, if any, belongs to O only: ``|p - c| <= size / 2`` in the gripper frame.

A clearance ``margin`` m ≥ 0 (px) grows the open footprint O on every side, in each finger's
own frame: ``d - m <= s < d + L + m`` and ``|l - o| <= t / 2 + m`` (the palm's half-sizes grow
by m too). It is how Q's collision term keeps a stated distance from the object
(``QParams.margin``): at m = 0 a finger collides only with pixels whose centre it covers, so the
narrowest collision-free opening can sit up to a pixel inside an object's edge; m = 0.5 makes
any overlap of an axis-aligned finger with an object pixel a collision, m = √2/2 any overlap at
all. The sweep C is the region grasped and does not grow.

``s`` and ``l`` are snapped to 1/1024 px before the comparisons, so the boundary ties that
axis-aligned poses produce (pixel centres exactly on a finger edge) resolve the same way in this
code, in the NumPy reference and under any XLA fusion. What no float code can promise is the
same side for a pixel whose exact coordinate lies within float32 rounding (~1e-6 px) of a
decision point (an edge, or a snapping midpoint next to one): on the exhaustive grid (1080
poses) that flips one pixel in about one pose per patch relative to the float64 reference
(``experiments/bench_labeling.py`` counts them).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from hybgrax.grippers import GripperSpec

__all__ = ["pixel_grid", "finger_coords", "render_open", "render_sweep", "render_pose",
           "render_fingers", "render_palm"]

SNAP = 1024.0


def pixel_grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates relative to the patch centre, math frame (y up).

    Returns:
      x, y: (S, S) float32 each; ``x[r, c] = c - (S-1)/2``, ``y[r, c] = (S-1)/2 - r``.
    """
    if int(size) != size or size < 1:
        raise ValueError(f"patch size must be a positive int, got {size!r}")
    c = (size - 1) / 2.0
    idx = np.arange(size, dtype=np.float32) - np.float32(c)
    x = np.broadcast_to(idx[None, :], (size, size))
    y = np.broadcast_to(-idx[:, None], (size, size))
    return x.astype(np.float32), y.astype(np.float32)


def _snap(v):
    return jnp.round(v * SNAP) / SNAP


def finger_coords(spec: GripperSpec, theta, size: int):
    """Every pixel's coordinates in every finger's frame.

    Args:
      spec: the gripper.
      theta: () float32, radians.
      size: static patch size S.

    Returns:
      s, l: (F, S, S) float32: along each finger's ray and across it, snapped to 1/1024 px.
    """
    x, y = pixel_grid(size)
    alpha = jnp.asarray(spec.finger_angle, jnp.float32) + jnp.asarray(theta, jnp.float32)
    ca, sa = jnp.cos(alpha)[:, None, None], jnp.sin(alpha)[:, None, None]
    s = x * ca + y * sa
    l = y * ca - x * sa
    return _snap(s), _snap(l)


def _lateral(spec: GripperSpec, l, margin=0.0):
    off = jnp.asarray(spec.finger_offset, jnp.float32)[:, None, None]
    half = jnp.asarray(spec.finger_thickness, jnp.float32)[:, None, None] / 2
    return jnp.abs(l - off) <= half + margin


def _palm(spec: GripperSpec, theta, size: int, margin):
    x, y = pixel_grid(size)
    ct, st = jnp.cos(theta), jnp.sin(theta)
    px = _snap(x * ct + y * st)
    py = _snap(y * ct - x * st)
    cx, cy = jnp.asarray(spec.palm_center, jnp.float32)
    hx, hy = jnp.asarray(spec.palm_size, jnp.float32) / 2
    inside = (jnp.abs(px - cx) <= hx + margin) & (jnp.abs(py - cy) <= hy + margin)
    return inside & (hx > 0)  # no palm: both sizes 0 (a GripperSpec has both or neither)


def render_pose(spec: GripperSpec, theta, width, size: int = 64, margin=0.0):
    """Open footprint and closing sweep of one pose.

    Args:
      spec: the gripper.
      theta: () float, radians.
      width: () float, opening width in patch pixels.
      size: static patch size S.
      margin: () float ≥ 0, clearance in px added around the open footprint (module docstring).

    Returns:
      open_mask: (S, S) bool, O(θ, w): fingers at width w, plus the palm, grown by ``margin``.
      sweep_mask: (S, S) bool, C(θ, w): the region the fingers cover while closing.
    """
    s, l = finger_coords(spec, theta, size)
    lateral = _lateral(spec, l)
    m = jnp.asarray(margin, jnp.float32)
    inner = jnp.asarray(width, jnp.float32) / 2
    outer = inner + jnp.asarray(spec.finger_length, jnp.float32)[:, None, None]
    fingers = _lateral(spec, l, m) & (s >= inner - m) & (s < outer + m)
    sweep = lateral & (s >= jnp.asarray(spec.close_distance, jnp.float32)) & (s < outer)
    open_mask = jnp.any(fingers, axis=0) | _palm(spec, theta, size, m)
    return open_mask, jnp.any(sweep, axis=0)


def render_fingers(spec: GripperSpec, theta, width, size: int = 64, margin=0.0):
    """The open fingers alone, without the palm: (S, S) bool (``render_pose``'s footprint of
    the fingers; what descends below the palm to the fingertips' height)."""
    s, l = finger_coords(spec, theta, size)
    m = jnp.asarray(margin, jnp.float32)
    inner = jnp.asarray(width, jnp.float32) / 2
    outer = inner + jnp.asarray(spec.finger_length, jnp.float32)[:, None, None]
    return jnp.any(_lateral(spec, l, m) & (s >= inner - m) & (s < outer + m), axis=0)


def render_palm(spec: GripperSpec, theta, size: int = 64, margin=0.0):
    """The palm's footprint: (S, S) bool, all False for a gripper without a palm."""
    return _palm(spec, theta, size, jnp.asarray(margin, jnp.float32))


def render_open(spec: GripperSpec, theta, width, size: int = 64, margin=0.0):
    """O(θ, w): (S, S) bool. See ``render_pose``."""
    return render_pose(spec, theta, width, size, margin)[0]


def render_sweep(spec: GripperSpec, theta, width, size: int = 64):
    """C(θ, w): (S, S) bool. See ``render_pose``."""
    return render_pose(spec, theta, width, size)[1]
