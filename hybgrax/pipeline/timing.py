"""Per-stage timing of a ``HybGrasp`` (``HybGrasp.timed``): each stage jitted on its own."""

from __future__ import annotations

import functools
import time

import jax
import numpy as np

from hybgrax.observe import prepare_image
from hybgrax.pipeline.grasps import check_images

__all__ = ["timed"]


def timed(model, rgb, depth, repeats: int = 1) -> tuple:
    """One image through the stages one at a time, each jitted and timed (after a warm-up
    call): (RankedGrasps, {stage: median ms}) with stages prepare, localize, crop, pose
    (adapt / refine / rule for the variant, at each evaluated point) and choose, their
    total, and ``points_evaluated``. The stage split costs a few host round trips;
    ``__call__`` runs them fused."""
    rgb, depth, single = check_images(rgb, depth)
    if not single:
        raise ValueError("timed takes one image")
    rgb, depth = rgb[0], depth[0]
    shape = model.working_shape(rgb.shape)
    scale = model.prepared_scale(rgb.shape)
    stages = _stage_fns(shape)
    times: dict[str, list] = {k: [] for k in ("prepare", "localize", "crop", "pose",
                                               "choose")}
    for rep in range(repeats + 1):
        t = {}
        t0 = time.perf_counter()
        rgb_t, depth_t = jax.block_until_ready(stages["prepare"](rgb, depth))
        t["prepare"] = time.perf_counter()
        points, plane = jax.block_until_ready(stages["localize"](model, rgb_t, depth_t))
        t["localize"] = time.perf_counter()
        prgb, pdep, ptab = jax.block_until_ready(stages["crop"](model, rgb_t, depth_t, points,
                                                                plane))
        t["crop"] = time.perf_counter()
        pose = jax.block_until_ready(stages["pose"](model, prgb, pdep, ptab, points))
        t["pose"] = time.perf_counter()
        out = jax.block_until_ready(stages["choose"](model, depth_t, plane, points, *pose,
                                                     scale))
        evaluated = int(np.sum(np.asarray(pose[4])))  # before choose keeps k
        t["choose"] = time.perf_counter()
        if rep:  # the first pass compiles
            prev = t0
            for k in times:
                times[k].append(1e3 * (t[k] - prev))
                prev = t[k]
    ms = {k: float(np.median(v)) for k, v in times.items()}
    ms["total"] = float(sum(ms.values()))
    ms["points_evaluated"] = evaluated
    return out, ms


def _localize(m, rgb, depth):
    plane = m.image_plane(depth)
    return m.localize(rgb, depth, plane), plane


@functools.lru_cache(maxsize=8)
def _stage_fns(shape):
    return dict(
        prepare=jax.jit(lambda rgb, depth: prepare_image(rgb, depth, shape)),
        localize=jax.jit(_localize),  # the table's plane fitted once, as in run_one
        crop=jax.jit(lambda m, rgb, depth, pts, plane: m.crop(rgb, depth, pts, plane)),
        pose=jax.jit(lambda m, prgb, pdep, ptab, pts: m.evaluate_points(prgb, pdep, ptab, pts)),
        choose=jax.jit(lambda m, depth, plane, pts, th, w, s, f, e, scale: m.choose_top(
            depth, plane, pts, (th, w, s, f, e), scale), static_argnums=9),
    )
