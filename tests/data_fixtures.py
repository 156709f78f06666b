"""Tiny deterministic Jacquard-style scenes for the data tests (no pybullet).

A scene is a flat table at ``TABLE_DEPTH`` metres seen from above, with a few boxes and
ellipses ``3–6 cm`` tall. Grasps are across each object's short side at its centre, at
several jaw sizes, like Jacquard's files. Pure NumPy + cv2; same seed, same scene.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from hybgrax.data.jacquard import Intrinsics, Grasps, JacquardSample
from hybgrax.rectangles import grasp_to_corners

TABLE_DEPTH = 1.0


def make_camera(size: int) -> Intrinsics:
    """A camera whose image spans 0.6 m of table at TABLE_DEPTH (fx = size / 0.6 px)."""
    f = size / 0.6 * TABLE_DEPTH
    return Intrinsics(fx=f, fy=f, cx=(size - 1) / 2, cy=(size - 1) / 2, width=size, height=size,
                  extra={"table_depth": TABLE_DEPTH})


def make_scene(seed: int, size: int = 256, n_objects: int = 3, jaws=(10.0, 20.0)):
    """One fixture scene.

    Returns:
      rgb (H, W, 3) uint8, perfect depth (H, W) float32, stereo depth (H, W) float32 with a
      few NaN holes and noise, mask (H, W) bool, Grasps (DESIGN conventions), Intrinsics.
    """
    rng = np.random.default_rng(seed)
    depth = np.full((size, size), TABLE_DEPTH, np.float32)
    rgb = np.zeros((size, size, 3), np.uint8)
    rgb[...] = (150, 140, 120)
    rgb += rng.integers(0, 12, (size, size, 1), dtype=np.uint8)
    mask = np.zeros((size, size), bool)
    rows = []
    cells = [(0.25, 0.25), (0.72, 0.3), (0.3, 0.72), (0.72, 0.72)]
    for k in range(n_objects):
        cx, cy = (np.array(cells[k % 4]) + rng.uniform(-0.05, 0.05, 2)) * size
        long_, short = rng.uniform(0.12, 0.2) * size, rng.uniform(0.05, 0.09) * size
        phi = rng.uniform(-math.pi, math.pi)  # long axis, DESIGN convention
        height = rng.uniform(0.03, 0.06)
        layer = np.zeros((size, size), np.uint8)
        if k % 2 == 0:
            corners = grasp_to_corners(cx, cy, phi, long_, short)
            cv2.fillPoly(layer, [np.round(corners * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        else:
            cv2.ellipse(layer, (int(round(cx * 16)), int(round(cy * 16))),
                        (int(long_ * 8), int(short * 8)), -math.degrees(phi), 0, 360, 1, -1,
                        cv2.LINE_8, 4)
        obj = layer.astype(bool)
        depth[obj] = TABLE_DEPTH - height
        rgb[obj] = rng.integers(30, 230, 3)
        mask |= obj
        theta = phi + math.pi / 2  # close across the short side
        for jaw in jaws:
            rows.append((cx, cy, theta, short * 1.4, jaw))
    stereo = depth + rng.normal(0, 0.002, depth.shape).astype(np.float32)
    holes = rng.random(depth.shape) < 0.002
    stereo[holes] = np.nan
    return rgb, depth, stereo.astype(np.float32), mask, Grasps.from_array(rows), make_camera(size)


def make_sample(object_id: str, index: int, seed: int, size: int = 256, **kw) -> JacquardSample:
    rgb, depth, stereo, mask, grasps, cam = make_scene(seed, size, **kw)
    return JacquardSample(object_id=object_id, index=index, rgb=rgb, perfect_depth=depth,
                          stereo_depth=stereo, mask=mask, grasps=grasps, camera=cam)


def write_dataset(root, n_objects: int = 2, n_images: int = 2, size: int = 256,
                  camera: bool = True):
    """Write a fixture dataset; returns the list of samples written."""
    from hybgrax.data.jacquard_writer import write_sample

    out = []
    for o in range(n_objects):
        for i in range(n_images):
            s = make_sample(f"obj{o:03d}", i, seed=100 * o + i, size=size)
            if not camera:
                s = JacquardSample(**{**s.__dict__, "camera": None})
            write_sample(root, s)
            out.append(s)
    return out
