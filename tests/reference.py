"""The NumPy reference the tests use (``hybgrax.numpy_ref``, shared with the NumPy DRLR env)
plus the test masks."""

from __future__ import annotations

import math

import numpy as np

from hybgrax.numpy_ref import (PAPER_Q, pixel_coords, q_full_np, q_np,  # noqa: F401
                               render_pose_np, score_grid_np, spec_to_np, through_np,
                               weak_labels_np)


def random_blob_masks(n, size=64, seed=0):
    """Realistic-ish object masks: unions of rotated ellipses/boxes near the centre."""
    rng = np.random.default_rng(seed)
    x, y = pixel_coords(size)
    out = np.zeros((n, size, size), bool)
    for k in range(n):
        m = np.zeros((size, size), bool)
        for _ in range(rng.integers(1, 4)):
            cx, cy = rng.normal(0, size / 10, 2)
            a, b = rng.uniform(size / 20, size / 4, 2)
            t = rng.uniform(0, math.pi)
            u = (x - cx) * math.cos(t) + (y - cy) * math.sin(t)
            v = -(x - cx) * math.sin(t) + (y - cy) * math.cos(t)
            if rng.random() < 0.5:
                m |= (u / a) ** 2 + (v / b) ** 2 <= 1
            else:
                m |= (np.abs(u) <= a) & (np.abs(v) <= b / 2)
        out[k] = m
    return out
