"""Where to grasp: the pipeline's points, from GR-ConvNet's maps and the image's object mask.

Pure functions on one prepared image at GR-ConvNet's training scale (pixels of its maps);
``hybgrax.pipeline.HybGrasp.localize`` calls ``grasp_points`` with its fields. In the order the
cascade tries them:

1. **The centroid point** (``centroid_first``; not for PM, which is GR-ConvNet's own grasp):
   the centroid of the object pixels around GR-ConvNet's first peak (``centroid_point``).
   GR-ConvNet's peaks sit 1–2 cm off the middle of small objects, where a two-finger grasp
   lifts with a torque and slips off wedge-like sides (on random-val with 2f, even the
   exhaustive rule at the pipeline's points slipped 11 times in 59); measured on the dev
   objects (``--set cf:centroid_first=true`` before it was the default): random-val 91.9 →
   92.9 % (2f 88.1 → 93.2 %), household-dev 83.0 → 86.3 %. Also measured, not adopted: the
   pixels weighted by their height above the table (``HybGrasp.centroid_weight="height"``,
   ``weighted_centroid``: the centroid of the volume under the visible surface, where a
   uniform solid's centre of mass lies; a screwdriver's handle outweighs its shaft). On the
   dev objects (twenty-first session, ``python experiments/tune_pipeline_dev.py --trials 100
   --set h:centroid_weight=height``) random-val 97.0 / 97.0 % (every cell equal),
   household-dev 89.4 → 89.2 % (3f-v1 96 → 95, the rest equal): the grasps that slip are not
   the ones a few millimetres of centroid would save.
2. **GR-ConvNet's peaks** (``postprocess``): the ``k`` best local maxima at least
   ``min_distance`` apart, none within ``min_distance`` of the border (the original's
   ``peak_local_max`` excludes them too; on real Jacquard images border peaks are off the
   object), those within ``centre_tolerance`` px of the middle of their object first
   (``point_order="centre"``, ``centre_distance``), then by quality (``"nearest"``: the far
   ones nearest first; ``"quality"``: quality alone).
3. **Fallback points** (``extra_points``, 16): object pixels on an ``extra_stride`` (6 px)
   grid, best GR-ConvNet quality first (``object_points``), tried only when no peak gives a
   feasible pose (a bowl wider than the opening, a cup whose floor the fingers would hit: the
   graspable rim is not where GR-ConvNet's peaks are).

4. **Snapped copies** (``snap_points``): the centroid point and the peaks that are off the
   object, moved to its nearest pixel (``snap_to_object``), tried last. A bowl's or a wide
   mug's centroid is in its hollow, where a gripper that cannot span it finds nothing, and
   no peak or grid point may sit on its rim; measured on the dev objects (``python
   experiments/tune_pipeline_dev.py --trials 60 --no-base --set snapl:snap_points=true``,
   against the run without): household-dev 4f-v2 75.0 → 80.0 % (bowls), mean 94.0 → 95.0 %,
   every other gripper and random-val unchanged. Tried *instead of* the points they come
   from, the copies cost 2f 8 points (96.7 → 88.3 %): a mug, a cup or a bowl is held best
   around its hollow, so the centroid in the hollow stays first.
   A copy goes to the nearest pixel of the object's ``interior`` (its 3 × 3 erosion) where
   that is at most ``HybGrasp.snap_inward`` (2) px farther than the nearest object pixel,
   which is on the object's edge: a real sensor's depth and the object disagree by about a
   pixel there (on the shared Jacquard samples at 224 px, 8–12 % of the depth's object
   pixels lie off the dataset's mask, perfect and stereo depth alike), and a grasp centred
   on a rail's edge is then beside it. A ladder's rail is about 4 px wide at 224 px (18 px
   of 1024 in the samples' masks), so one pixel in is on it. Rendered depth has no such disagreement, and physics on the dev objects
   ties (fourteenth session, 100 trials per cell; ``--set in2:snap_inward=2`` against 0):
   random-val 97.0 / 97.0 %, household-dev 90.6 / 91.2 % (4f-v1 92 / 94, 4f-v2 76 / 77,
   the rest equal), its frame family alone at 200 trials (``--objects
   household-dev:frame``) 75.0 / 74.9 %. It was written after the 8 shared real samples
   (stereo: centres on the object 62.5 % at 0, 100 % at 2; rectangles 37.5 % both), which
   therefore do not check it.

5. **Not on bare table** (``HybGrasp.skip_bare``, on): the centroid point and the peaks are
   not tried where the camera sees bare table, lower above it than the fingers' tips go
   (``tip_clearance``, 3 mm; a bowl's or a cup's 5–6 mm floor is not bare) or than 3σ of
   the sensor's noise (``hybgrax.pipeline.rules.bare_table``), since a grasp
   centred there is off the object: a ladder's or a frame's centroid in the gap between its
   rungs, a peak a pixel beside a thin rail. Their snapped copies (4.) are still tried, last.
   On the dev objects in physics it changes nothing (``python experiments/
   tune_pipeline_dev.py --trials 100 --set off:skip_bare=false``: every cell of both sets
   equal with and without; no point chosen there is on bare table); on the test objects
   (Table III) one trial of 3f-v2's on household-test moved. It was written for the
   gap-centred ladder grasps of the shared real samples (twelfth session): on them the 2f's
   share of centres on the object went 75 → 100 % (perfect depth; stereo 100 → 100 %),
   rectangles 25 → 25 %. Those 8 images informed it, so they no longer check it. Measured
   again on the frame family, added after it (sixteenth session, 200 trials per cell,
   ``--objects household-dev:frame --set nb:skip_bare=false``): trying the bare centroid
   itself first, where a gripper could span the hole and close on the bars either side of
   the centre of mass, loses 2f 74.5 → 70.0 % and 3f-v1 88.5 → 81.5 % (more slips; the run
   was stopped there), so it stays on.
6. **A bare centroid is snapped in place** (``HybGrasp.bare_centroid = "snap"``): where the
   centroid point is on bare table (5.), its snapped copy (4.) is tried first, in its place,
   rather than last. A frame-family object (a ladder, a trivet, a picture frame:
   ``hybgrax.sim.household``) has its centroid in a hole, and its peaks lie on the outer
   bars, 5–9 cm from its centre of mass, where the lift tips it out of the fingers; the
   object pixel nearest the centroid is on the bar that crosses the middle, or the inner
   edge nearest it. Measured on the dev objects (fourteenth session, ``python
   experiments/tune_pipeline_dev.py --trials 200 --objects household-dev:frame --set
   skip:bare_centroid=skip``, before ``snap_inward``): the frame family 72.1 → 74.9 % (2f
   65.0 → 74.5, 3f-v1 85.0 → 86.5, 3f-v2 87.0 → 89.0, 4f-v1 65.0 → 66.0, 4f-v2 58.5 →
   58.5; slips of the far bars remain the failures), household-dev at 100 trials 90.8 →
   91.2 %, random-val 97.0 → 97.0 % (every cell equal). ``"skip"`` is the old order. Also
   measured, not adopted: ``point_order="nearest"`` (the far peaks by their distance from
   the object's middle rather than by quality): household-dev 91.4 %, random-val 97.0 %,
   one trial from ``"centre"``.

A point is valid only if its patch holds object pixels (``patch_has_object``): GR-ConvNet also
fires on an empty table. Valid points come first.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from hybgrax.models.grconvnet import WIDTH_SCALE, GraspPeaks, postprocess

__all__ = ["grasp_points", "map_grasps", "patch_has_object", "object_points",
           "object_centroids", "weighted_centroid", "centre_distance", "centroid_point",
           "snap_to_object", "interior"]


def map_grasps(maps, flat, quality, valid) -> GraspPeaks:
    """GR-ConvNet's own grasps at the flat pixel indices ``flat`` (n,) of its (H, W) maps, as
    ``postprocess`` reads them at its peaks (raw maps, not smoothed), with the given quality
    (n,) and validity (n,)."""
    w = maps["quality"].shape[1]
    pick = lambda m: m.reshape(-1)[flat]  # noqa: E731
    width = pick(maps["width"]) * WIDTH_SCALE
    return GraspPeaks(x=(flat % w).astype(jnp.float32), y=(flat // w).astype(jnp.float32),
                      theta=0.5 * jnp.arctan2(pick(maps["sin"]), pick(maps["cos"])),
                      width=width, height=width / 2, quality=quality, valid=valid)


def _summed_area(a):
    """(H + 1, W + 1) int32 summed-area table of (H, W) integers: entry (i, j) is the sum of
    ``a[:i, :j]``."""
    s = jnp.cumsum(jnp.cumsum(a.astype(jnp.int32), axis=0), axis=1)
    return jnp.pad(s, ((1, 0), (1, 0)))


def _box_sum(table, r0, r1, c0, c1):
    """Sum of the integer rows r0…r1 and columns c0…c1 (inclusive; clipped to the image,
    empty when r1 < r0 or c1 < c0) from a ``_summed_area`` table: four look-ups instead of a
    pass over the image per point (3.7 ms for the pipeline's points on a 224 px image)."""
    h, w = table.shape[0] - 1, table.shape[1] - 1
    r0, c0 = jnp.clip(r0, 0, h), jnp.clip(c0, 0, w)
    r1, c1 = jnp.maximum(jnp.clip(r1 + 1, 0, h), r0), jnp.maximum(jnp.clip(c1 + 1, 0, w), c0)
    return table[r1, c1] - table[r0, c1] - table[r1, c0] + table[r0, c0]


def patch_has_object(obj, points: GraspPeaks, half: float):
    """(n,) bool: whether the square of half-side ``half`` px around each point holds object
    pixels of ``obj`` ((H, W) bool, the whole image's object mask): pixels with
    |column − x| < half and |row − y| < half."""
    table = _summed_area(obj)
    lo = lambda v: (jnp.floor(v - half) + 1).astype(jnp.int32)  # noqa: E731  first > v − half
    hi = lambda v: (jnp.ceil(v + half) - 1).astype(jnp.int32)  # noqa: E731  last < v + half
    return _box_sum(table, lo(points.y), hi(points.y), lo(points.x), hi(points.x)) > 0


def object_points(maps, obj, n: int, stride: int, border: int) -> GraspPeaks:
    """``n`` fallback points: pixels of ``obj`` ((H, W) bool) on a grid of ``stride`` px, by
    GR-ConvNet's raw quality there, best first, with its angle and width (the PM pose); pixels
    within ``border`` of the edge excluded; slots beyond the object's grid pixels invalid."""
    h, w = obj.shape
    rows, cols = jnp.indices((h, w))
    grid = ((rows - border) % stride == 0) & ((cols - border) % stride == 0)
    grid &= (rows >= border) & (rows < h - border) & (cols >= border) & (cols < w - border)
    q = maps["quality"]
    score, flat = jax.lax.top_k(jnp.where(grid & obj, q, -jnp.inf).reshape(-1), n)
    return map_grasps(maps, flat, q.reshape(-1)[flat], jnp.isfinite(score))


def object_centroids(obj, points: GraspPeaks, window: float):
    """(cx, cy, count), each (n,): the centroid (px) of the object pixels of ``obj`` within a
    ``window`` px square around each point (|column − x| ≤ window / 2, likewise rows), and
    their number. Integer sums (``_summed_area``), so exactly what a float sum over the
    pixels gives while it stays below 2²⁴."""
    h, w = obj.shape
    rows, cols = jnp.indices((h, w))
    tables = [_summed_area(obj)] + [_summed_area(jnp.where(obj, v, 0)) for v in (cols, rows)]
    half = window / 2
    lo = lambda v: jnp.ceil(v - half).astype(jnp.int32)  # noqa: E731
    hi = lambda v: jnp.floor(v + half).astype(jnp.int32)  # noqa: E731
    box = (lo(points.y), hi(points.y), lo(points.x), hi(points.x))
    n, sx, sy = (_box_sum(t, *box) for t in tables)
    den = jnp.maximum(n, 1).astype(jnp.float32)
    return sx.astype(jnp.float32) / den, sy.astype(jnp.float32) / den, n


def centre_distance(obj, points: GraspPeaks, window: float):
    """(n,) distance (px) from each point to its ``object_centroids``: how far the grasp is
    from the middle of the object it is on (∞ with none)."""
    cx, cy, n = object_centroids(obj, points, window)
    return jnp.where(n > 0, jnp.hypot(cx - points.x, cy - points.y), jnp.inf)


def weighted_centroid(obj, weight, points: GraspPeaks, window: float):
    """``object_centroids`` with each object pixel weighted by ``weight`` ((H, W) ≥ 0, e.g. its
    height above the table: then, for a solid resting on the table, the centroid of the
    volume under the visible surface, which is where a uniform object's centre of mass
    lies). A direct masked sum per point (float32), for the one or few points it serves.
    Returns (cx, cy, count), each (n,)."""
    h, w = obj.shape
    rows, cols = jnp.indices((h, w))
    half = window / 2

    def one(x, y):
        inside = obj & (jnp.abs(cols - x) <= half) & (jnp.abs(rows - y) <= half)
        wt = jnp.where(inside, weight, 0.0)
        total = jnp.sum(wt)
        den = jnp.where(total > 0, total, 1.0)
        return jnp.sum(wt * cols) / den, jnp.sum(wt * rows) / den, jnp.sum(inside & (weight > 0))

    return jax.vmap(one)(points.x, points.y)


def centroid_point(maps, obj, peaks: GraspPeaks, window: float, weight=None) -> GraspPeaks:
    """One point: the ``object_centroids`` pixel of the first peak (GR-ConvNet's angle and
    width there, the peak's quality), valid when the peak is and object pixels are near it.
    ``weight``: None (every object pixel alike), or (H, W) per-pixel weights
    (``weighted_centroid``)."""
    first = jax.tree.map(lambda v: v[:1], peaks)
    cx, cy, n = (object_centroids(obj, first, window) if weight is None
                 else weighted_centroid(obj, weight, first, window))
    h, w = obj.shape
    x, y = jnp.clip(jnp.round(cx), 0, w - 1), jnp.clip(jnp.round(cy), 0, h - 1)
    return map_grasps(maps, (y * w + x).astype(jnp.int32), peaks.quality[:1],
                      peaks.valid[:1] & (n > 0))


def interior(obj):
    """(H, W) bool: the pixels of ``obj`` whose eight neighbours are all object (its 3 × 3
    erosion; the image's border is not object)."""
    h, w = obj.shape
    p = jnp.pad(jnp.asarray(obj, bool), 1)
    return functools.reduce(jnp.logical_and, [p[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                                              for dy in (-1, 0, 1) for dx in (-1, 0, 1)])


def snap_to_object(maps, obj, points: GraspPeaks, inward: float = 0.0) -> GraspPeaks:
    """Each point moved to the nearest pixel of ``obj`` ((H, W) bool; Euclidean, the first in
    row-major order on a tie), with GR-ConvNet's raw angle and width read there; a point
    already on the object keeps its own values, and a point with no object pixel in the image
    becomes invalid. Quality stays the point's own. With ``inward`` > 0 the nearest pixel of
    the object's ``interior`` is taken instead where it is at most ``inward`` px farther than
    the nearest object pixel: not the edge, where a sensor's depth and the object disagree
    by a pixel (item 4 of the module docstring)."""
    rows, cols = jnp.indices(obj.shape, dtype=jnp.float32)
    inner = interior(obj) if inward > 0 else None  # static: no second search without it

    def nearest(x, y):
        d2 = jnp.square(cols - x) + jnp.square(rows - y)
        d_obj = jnp.where(obj, d2, jnp.inf).reshape(-1)
        flat = jnp.argmin(d_obj)
        if inner is None:
            return flat, d_obj[flat]
        d_in = jnp.where(inner, d2, jnp.inf).reshape(-1)
        f_in = jnp.argmin(d_in)
        take = (d_obj[flat] > 0) & (jnp.sqrt(d_in[f_in]) <= jnp.sqrt(d_obj[flat]) + inward)
        return jnp.where(take, f_in, flat), d_obj[flat]

    flat, d2 = jax.vmap(nearest)(points.x, points.y)
    moved = map_grasps(maps, flat, points.quality, points.valid & jnp.isfinite(d2))
    stay = d2 == 0
    return jax.tree.map(lambda a, b: jnp.where(stay, a, b), points.replace(
        valid=moved.valid), moved)


def grasp_points(maps, obj, *, k: int, min_distance: int, threshold: float, point_order: str,
                 centre_tolerance: float, centre_window: float, centroid_first: bool,
                 extra_points: int, extra_stride: int, patch_half: float,
                 snap: bool = False, bare=None, bare_centroid: str = "skip",
                 snap_inward: float = 0.0, centroid_weight=None) -> GraspPeaks:
    """Every point the pipeline may try (module docstring), valid ones first.

    Args:
      maps: GR-ConvNet's output maps of one image, each (H, W).
      obj: (H, W) bool, the image's object mask.
      patch_half: half-side (px) of the patch a point is cropped with (``patch_has_object``).
      snap: after every other point, copies of the centroid point and the peaks moved onto
        the object (``snap_to_object``), for those that are off it (the others' copies are
        invalid).
      bare: None, or (H, W) bool, the pixels where the camera sees bare table: the centroid
        point and the peaks are not tried where it is bare (item 5 of the module docstring;
        their snapped copies, with ``snap``, still are, last).
      bare_centroid: "skip" (the above) or "snap": a bare centroid point's snapped copy
        takes its place, first (item 6 of the module docstring; needs ``snap`` and
        ``centroid_first``).
      snap_inward: ``snap_to_object``'s ``inward``.
      centroid_weight: None, or (H, W) per-pixel weights of the centroid point
        (``centroid_point``).

    Returns:
      GraspPeaks of ((centroid_first + k) · (1 + snap) + extra_points,).
    """
    peaks = postprocess(maps, n=k, min_distance=min_distance, threshold=threshold)
    if point_order == "centre":
        far = centre_distance(obj, peaks, centre_window) > centre_tolerance
        order = jnp.argsort(2 * (~peaks.valid) + far, stable=True)  # then quality order
        peaks = jax.tree.map(lambda v: v[order], peaks)
    elif point_order == "nearest":  # near ones as "centre", then the far ones nearest first
        dist = centre_distance(obj, peaks, centre_window)
        key = jnp.where(dist > centre_tolerance, dist, 0.0)
        order = jnp.lexsort((key, ~peaks.valid))  # valid first, then by key, ties by quality
        peaks = jax.tree.map(lambda v: v[order], peaks)
    if centroid_first:
        first = centroid_point(maps, obj, peaks, centre_window, centroid_weight)
        peaks = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), first, peaks)
    cat = lambda *ps: jax.tree.map(lambda *v: jnp.concatenate(v), *ps)  # noqa: E731
    moved = None
    if snap:  # copies moved onto the object, tried last
        moved = snap_to_object(maps, obj, peaks, snap_inward)
        moved = moved.replace(valid=moved.valid & ((moved.x != peaks.x) | (moved.y != peaks.y)))
    if bare is not None:  # after the snapped copies were made: those stay
        on = jnp.asarray(bare)[peaks.y.astype(jnp.int32), peaks.x.astype(jnp.int32)]
        if bare_centroid == "snap" and centroid_first and moved is not None:
            swap = on[0] & moved.valid[0]  # the bare centroid's copy, in its place
            peaks = jax.tree.map(lambda p, m: p.at[0].set(jnp.where(swap, m[0], p[0])),
                                 peaks, moved)
            moved = moved.replace(valid=moved.valid.at[0].set(moved.valid[0] & ~swap))
            on = on.at[0].set(on[0] & ~swap)
        peaks = peaks.replace(valid=peaks.valid & ~on)
    if extra_points:
        peaks = cat(peaks, object_points(maps, obj, extra_points, extra_stride, min_distance))
    if moved is not None:
        peaks = cat(peaks, moved)
    peaks = peaks.replace(valid=peaks.valid & patch_has_object(obj, peaks, patch_half))
    order = jnp.argsort(~peaks.valid, stable=True)  # the cascade walks the valid prefix
    return jax.tree.map(lambda v: v[order], peaks)
