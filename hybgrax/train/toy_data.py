"""Toy training sets for tests, smoke runs and benchmarks (not for real training; the real
synthetic data, pybullet scenes in Jacquard's layout, is ``hybgrax.data.synth``).

* ``synthetic_patches``: 64×64 RGB-D patches of one random object (ellipse or box) on a table,
  labelled by the real weak labeller (Q on the ground-truth mask, top-10 feasible).
* ``synthetic_grasp_images``: images with a few random boxes on a table and parallel grasp
  rectangles across the short side of each box, spread along it.
"""

from __future__ import annotations

import functools

import jax
import numpy as np

from hybgrax.grids import training_grid
from hybgrax.quality import make_candidate_bank, score_bank, weak_labels

__all__ = ["synthetic_patches", "synthetic_grasp_images"]

TABLE_DEPTH = 0.6


def _shape_mask(rng, size, cx, cy, a, b, phi, kind):
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float32)
    dx, dy = xs - cx, ys - cy
    u = dx * np.cos(phi) - dy * np.sin(phi)
    v = dx * np.sin(phi) + dy * np.cos(phi)
    if kind == 0:
        return (u / a) ** 2 + (v / b) ** 2 <= 1.0
    return (np.abs(u) <= a) & (np.abs(v) <= b)


def _paint(rng, masks, heights, size):
    rgb = np.empty((size, size, 3), np.float32)
    rgb[:] = rng.uniform(90, 160, 3)
    rgb += rng.normal(0, 6, (size, size, 3))
    depth = np.full((size, size), TABLE_DEPTH, np.float32) + rng.normal(0, 5e-4, (size, size))
    for m, h in zip(masks, heights):
        rgb[m] = rng.uniform(0, 255, 3) + rng.normal(0, 6, (int(m.sum()), 3))
        depth[m] = TABLE_DEPTH - h
    return np.clip(rgb, 0, 255).astype(np.uint8), depth.astype(np.float32)


def synthetic_patches(n: int, specs, *, seed: int = 0, size: int = 64):
    """``n`` patches per gripper in ``specs`` (a GripperSpec or a list), labelled.

    Returns:
      hybgrax.train.gadanext.PatchData with the ground-truth masks.
    """
    from hybgrax.train.gadanext import PatchData

    specs = list(specs) if isinstance(specs, (list, tuple)) else [specs]
    rng = np.random.default_rng(seed)
    grid = training_grid(specs[0])
    out = {k: [] for k in ("rgb", "depth", "mask", "positives", "valid", "gripper")}
    for gi, spec in enumerate(specs):
        bank = make_candidate_bank(spec, grid, size)

        @jax.jit
        def label(masks, bank=bank):
            t = jax.vmap(score_bank, in_axes=(0, None))(masks, bank)
            return jax.vmap(functools.partial(weak_labels, n=10), in_axes=(0, 0, None))(
                t.q, t.feasible, grid)

        masks = []
        for _ in range(n):
            c = (size - 1) / 2
            m = _shape_mask(rng, size, c + rng.uniform(-3, 3), c + rng.uniform(-3, 3),
                            rng.uniform(4, 18), rng.uniform(3, 8), rng.uniform(0, np.pi),
                            int(rng.integers(2)))
            rgb, depth = _paint(rng, [m], [rng.uniform(0.02, 0.08)], size)
            out["rgb"].append(rgb)
            out["depth"].append(depth)
            masks.append(m)
        wl = label(np.stack(masks))
        out["mask"] += masks
        out["positives"].append(np.asarray(wl.index))
        out["valid"].append(np.asarray(wl.valid))
        out["gripper"].append(np.full(n, gi, np.int32))
    cat = lambda k: np.concatenate(out[k]) if k in ("positives", "valid", "gripper") else \
        np.stack(out[k])
    total = n * len(specs)
    return PatchData(rgb=cat("rgb"), depth=cat("depth"), positives=cat("positives"),
                     valid=cat("valid"), gripper=cat("gripper"),
                     group=np.arange(total, dtype=np.int64), specs=specs, grid=grid,
                     mask=cat("mask"))


def synthetic_grasp_images(n: int, *, size: int = 64, max_objects: int = 3,
                           grasps_per_object: int = 5, seed: int = 0):
    """``n`` images with 1..max_objects boxes, each with ``grasps_per_object`` rectangles.

    Like Jacquard, an object has many grasps: rectangles across the box's short side, spread
    along its long axis (opening = short side + margin, jaw = a third of the long half-axis).

    Returns:
      GraspData (rects (N, max_objects·grasps_per_object, 5) = x, y, θ, opening, jaw in
      DESIGN.md conventions).
    """
    from hybgrax.train.grconvnet import GraspData

    rng = np.random.default_rng(seed)
    g = grasps_per_object
    rgbs, depths, rects, valid = [], [], [], []
    for _ in range(n):
        k = int(rng.integers(1, max_objects + 1))
        masks, r = [], np.zeros((max_objects * g, 5), np.float32)
        occupied = np.zeros((size, size), bool)
        for j in range(k):
            a, b = rng.uniform(0.12, 0.22) * size, rng.uniform(0.05, 0.09) * size
            phi = rng.uniform(-np.pi / 2, np.pi / 2)  # long axis, CCW as seen
            cx, cy = rng.uniform(0.25, 0.75, 2) * size
            m = _shape_mask(rng, size, cx, cy, a, b, phi, 1)
            if (m & occupied).any():
                continue
            occupied |= m
            masks.append(m)
            theta = np.mod(phi, np.pi) - np.pi / 2  # across the long axis: φ + 90° (mod π)
            along = np.linspace(-0.6, 0.6, g) * a  # centres along the long axis (x, y down)
            i0 = (len(masks) - 1) * g
            r[i0:i0 + g, 0] = cx + along * np.cos(phi)
            r[i0:i0 + g, 1] = cy - along * np.sin(phi)
            r[i0:i0 + g, 2] = theta
            r[i0:i0 + g, 3] = 2 * b + 0.1 * size
            r[i0:i0 + g, 4] = a / 3
        rgb, depth = _paint(rng, masks, rng.uniform(0.03, 0.08, len(masks)), size)
        rgbs.append(rgb)
        depths.append(depth)
        rects.append(r)
        valid.append(np.arange(max_objects * g) < len(masks) * g)
    return GraspData(rgb=np.stack(rgbs), depth=np.stack(depths), rects=np.stack(rects),
                     valid=np.stack(valid))

