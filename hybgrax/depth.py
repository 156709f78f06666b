"""The object mask a real camera gives: points sufficiently above the table plane.

``object_mask_from_depth`` works on a top-down depth patch (metres, larger = farther):

1. **Holes.** Pixels that are NaN, ±inf or ≤ 0 (what stereo and ToF sensors return where they
   have no measurement) are filled by ``fill_iters`` rounds of neighbour averaging: each round, a
   hole with at least one valid 8-neighbour takes the mean of those neighbours. Holes still
   unfilled after that (large blind regions) are marked as *object* when ``holes_are_object``
   (default): an unseen region may hold something, and treating it as an obstacle keeps grasps
   from being planned into it.
2. **Table plane.** Unless ``table_depth`` is given, the table is the far side of the patch: the
   pixels within ``2·min_height`` of the 95th depth percentile seed a least-squares plane
   ``d = a·x + b·y + c``, refitted ``plane_iters`` times on the pixels within ``min_height/2`` of
   the current plane (so a tilted camera or table is handled). The table must be visible in at
   least ~5% of the patch; with fewer than 16 table pixels the plane is flat at that percentile.
3. **Object.** ``plane − depth > min_height``.

Pure JAX, jit- and vmap-friendly.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

__all__ = ["object_mask_from_depth", "fill_depth_holes", "table_plane", "level_table", "heights_above_table",
           "reach_mask", "table_noise", "REACH_TOLERANCE"]

REACH_TOLERANCE = 0.002  # reach_mask's default: metres below the fingers' tips still clear


def _neighbour_sum(a):
    p = jnp.pad(a, 1)
    h, w = a.shape
    return sum(p[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
               for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0))


def fill_depth_holes(depth, fill_iters: int = 8):
    """Fill invalid pixels by neighbour averaging.

    Args:
      depth: (H, W) float depth; NaN, inf and values ≤ 0 are holes.
      fill_iters: static number of averaging rounds.

    Returns:
      filled: (H, W) float32 (holes left unfilled are 0). valid: (H, W) bool, filled or measured.
    """
    d = jnp.asarray(depth, jnp.float32)
    valid = jnp.isfinite(d) & (d > 0)
    d = jnp.where(valid, d, 0.0)

    def body(_, carry):
        d, valid = carry
        vf = valid.astype(jnp.float32)
        n = _neighbour_sum(vf)
        total = _neighbour_sum(d * vf)
        new = ~valid & (n > 0)
        d = jnp.where(new, total / jnp.maximum(n, 1.0), d)
        return d, valid | new

    return jax.lax.fori_loop(0, fill_iters, body, (d, valid))


def _upper_quantile(d, valid, frac: float, iters: int = 24):
    """The value with a ``frac`` share of the valid pixels at or above it, by bisection.

    Equivalent to the (1 − frac) percentile up to (max − min)·2⁻²⁴, and ~15× faster than a sort
    on CPU (this is the hot spot of labelling). Returns 0 when nothing is valid.
    """
    n = jnp.sum(valid)
    k = jnp.maximum(jnp.ceil(frac * n), 1.0)
    lo = jnp.min(jnp.where(valid, d, jnp.inf))
    hi = jnp.max(jnp.where(valid, d, -jnp.inf))

    def body(_, lh):
        lo, hi = lh
        mid = 0.5 * (lo + hi)
        enough = jnp.sum(valid & (d >= mid)) >= k
        return jnp.where(enough, mid, lo), jnp.where(enough, hi, mid)

    lo, _ = jax.lax.fori_loop(0, iters, body, (lo, hi))
    return jnp.where(n > 0, lo, 0.0)


def _det3(c0, c1, c2):
    """Determinant of the 3×3 matrix with columns c0, c1, c2 (elementwise: cheap under vmap)."""
    return (c0[0] * (c1[1] * c2[2] - c1[2] * c2[1]) - c1[0] * (c0[1] * c2[2] - c0[2] * c2[1])
            + c2[0] * (c0[1] * c1[2] - c0[2] * c1[1]))


def _fit_plane(d, weight, xs, ys, fallback):
    """Weighted least-squares plane d ≈ a·x + b·y + c from its 3×3 normal equations (Cramer)."""
    w = weight.astype(jnp.float32)
    sw, sx, sy = jnp.sum(w), jnp.sum(w * xs), jnp.sum(w * ys)
    sxx, sxy, syy = jnp.sum(w * xs * xs), jnp.sum(w * xs * ys), jnp.sum(w * ys * ys)
    sd, sxd, syd = jnp.sum(w * d), jnp.sum(w * xs * d), jnp.sum(w * ys * d)
    cols = [(sxx + 1e-6, sxy, sx), (sxy, syy + 1e-6, sy), (sx, sy, sw + 1e-6)]
    rhs = (sxd, syd, sd)
    det = _det3(*cols)
    coef = [_det3(*[rhs if j == i else cols[j] for j in range(3)]) / det for i in range(3)]
    plane = coef[0] * xs + coef[1] * ys + coef[2]
    return jnp.where(sw >= 16, plane, fallback)


def _table_plane(d, valid, min_height, plane_iters):
    h, w = d.shape
    ys, xs = jnp.meshgrid(jnp.arange(h, dtype=jnp.float32) - (h - 1) / 2,
                          jnp.arange(w, dtype=jnp.float32) - (w - 1) / 2, indexing="ij")
    far = _upper_quantile(d, valid, 0.05)  # the 95th depth percentile
    flat = jnp.full_like(d, far)
    plane = _fit_plane(d, valid & (d >= far - 2 * min_height), xs, ys, flat)
    for _ in range(plane_iters):
        plane = _fit_plane(d, valid & (jnp.abs(d - plane) <= min_height / 2), xs, ys, plane)
    return plane


def table_plane(depth, *, min_height: float = 0.01, fill_iters: int = 8, plane_iters: int = 3):
    """The table's depth under every pixel (step 2 of the module docstring) of a depth image.

    Args:
      depth: (H, W) float metres; holes as in ``fill_depth_holes``. min_height, fill_iters,
        plane_iters: as in ``object_mask_from_depth``.

    Returns:
      (H, W) float32 plane depth. Fitted on a whole image it can be cropped and passed as
      ``table_depth`` to patches that the table does not reach (a bowl filling a patch).
    """
    d, valid = fill_depth_holes(jnp.asarray(depth), fill_iters)
    return _table_plane(d, valid, min_height, plane_iters)


def level_table(depth, plane=None, *, min_height: float = 0.01):
    """``depth`` (H, W) with the table's plane (``plane``, or ``table_plane`` of ``depth``)
    levelled out: ``depth − plane + mean(plane)``, a flat table at the plane's mean depth, as
    a camera looking straight down would see it. Objects keep their heights above the table.
    Holes (NaN, ±inf, ≤ 0: a stereo sensor's −1) are returned as they are, so a reader that
    levels before it crops still sees them as holes."""
    depth = jnp.asarray(depth)
    plane = table_plane(depth, min_height=min_height) if plane is None else plane
    valid = jnp.isfinite(depth) & (depth > 0)
    return jnp.where(valid, depth - plane + jnp.mean(plane), depth)


def object_mask_from_depth(depth_patch, *, min_height: float = 0.01, table_depth=None,
                           holes_are_object: bool = True, fill_iters: int = 8,
                           plane_iters: int = 3):
    """Object mask of a top-down depth patch (see module docstring).

    Args:
      depth_patch: (H, W) float depth in metres (camera distance; larger is farther).
      min_height: metres above the table for a point to count as object.
      table_depth: optional () float or (H, W) table depth; estimated when None.
      holes_are_object: static; how to classify holes that could not be filled.
      fill_iters, plane_iters: static iteration counts.

    Returns:
      (H, W) bool object mask.

    Raises:
      ValueError: if the patch is not 2-D.
    """
    h, valid = heights_above_table(depth_patch, min_height=min_height, table_depth=table_depth,
                                   fill_iters=fill_iters, plane_iters=plane_iters)
    obj = valid & (h > min_height)
    return obj | (~valid if holes_are_object else False)


def heights_above_table(depth_patch, *, min_height: float = 0.01, table_depth=None,
                        fill_iters: int = 8, plane_iters: int = 3):
    """Steps 1–2 of the module docstring: (H, W) float32 metres above the table plane (holes
    filled where they can be) and (H, W) bool ``valid`` (False: a hole that stayed unfilled).
    Arguments as in ``object_mask_from_depth``.

    Raises:
      ValueError: if the patch is not 2-D.
    """
    depth_patch = jnp.asarray(depth_patch)
    if depth_patch.ndim != 2:
        raise ValueError(f"depth patch must be (H, W), got shape {depth_patch.shape} "
                         f"{depth_patch.dtype}")
    d, valid = fill_depth_holes(depth_patch, fill_iters)
    if table_depth is None:
        plane = _table_plane(d, valid, min_height, plane_iters)
    else:
        plane = jnp.broadcast_to(jnp.asarray(table_depth, jnp.float32), d.shape)
    return plane - d, valid


def table_noise(heights, valid, *, min_height: float = 0.01):
    """The table's depth noise σ (metres, a () float): 1.4826 × the median absolute height of
    the ``valid`` pixels within ``min_height / 2`` of the table plane, 0 when there are none.
    The median, so that a cup's floor in that band (a minority of it) does not count as noise.

    Args:
      heights: (H, W) metres above the table plane (``heights_above_table``). valid: (H, W)
        bool.
    """
    table = valid & (jnp.abs(heights) <= min_height / 2)  # the labeller's table band
    mad = jnp.nanmedian(jnp.where(table, jnp.abs(heights), jnp.nan))
    return jnp.where(jnp.isfinite(mad), 1.4826 * mad, 0.0)


def reach_mask(depth_patch, *, grasp_depth: float = 0.03, tip_clearance: float = 0.003,
               tolerance: float = REACH_TOLERANCE, min_height: float = 0.01, table_depth=None,
               fill_iters: int = 8, plane_iters: int = 3, noise=None):
    """What open fingers descending at the patch centre would hit: a (H, W) bool mask.

    A top-down grasp is executed by lowering the open fingers to ``z = max(h_c − grasp_depth,
    tip_clearance)`` above the table, ``h_c`` the highest surface in the 3 × 3 pixels at the
    grasp point: the rule of ``hybgrax.sim.trials.Scene.trial``, and a real robot reads its
    grasp depth off the same image. For an odd side that is the centre's 3 × 3; an even
    patch's centre lies between four pixels, so the executor may read any of the four 3 × 3
    windows of the central 4 × 4, and the lowest of their maxima is taken (the deepest
    descent, so the most obstacles: on a stepped bowl the 4 × 4's maximum reached the next
    step up, the mask freed the floor, and the executor, reading the lower step, drove the
    fingers onto it). Everything higher than
    ``z − tolerance`` is in the fingers' way, unless it is within the table's own noise:
    ``max(tolerance, 3σ)``, σ = 1.4826 × the median absolute height of the pixels within
    ``min_height / 2`` of the table plane (the median, so that a cup's floor in that band does
    not count as noise; the plane itself is fitted on a band of ± ``tolerance``): 0 for
    rendered depth, a few mm for stereo depth, whose table would otherwise be one obstacle.
    The plain object mask (``min_height`` above the table) misses the thin floor of a cup or
    bowl (5–6 mm), which the fingers of a grasp centred over it hit at ``z = tip_clearance``,
    and counts as obstacles the low parts under a grasp high on a tall object, which the
    fingers never reach. Unfilled holes are obstacles. ``noise``: σ in metres, measured
    elsewhere (``table_noise`` on a wider window, where the patch holds no table), instead of
    on the patch.
    """
    # the plane refitted on a band of ± tolerance: the labeller's ± min_height / 2 takes in a
    # cup's 5 mm floor, lifting the plane and the table's apparent noise with it
    h, valid = heights_above_table(depth_patch, min_height=2 * tolerance,
                                   table_depth=table_depth, fill_iters=fill_iters,
                                   plane_iters=plane_iters)
    (n, m) = h.shape  # the 3 × 3 windows the executor may read (docstring)
    r0, c0 = max((n - 1) // 2 - 1, 0), max((m - 1) // 2 - 1, 0)
    h_c = functools.reduce(jnp.minimum, [jnp.max(h[r:r + 3, c:c + 3])
                                         for r in range(r0, max(n // 2 - 1, r0) + 1)
                                         for c in range(c0, max(m // 2 - 1, c0) + 1)])
    z = jnp.maximum(h_c - grasp_depth, tip_clearance)
    if noise is None:
        noise = table_noise(h, valid, min_height=min_height)
    floor = jnp.maximum(tolerance, 3.0 * noise)  # what the sensor tells apart from the table
    return (valid & (h > jnp.maximum(z - tolerance, floor))) | ~valid
