"""Plain NumPy reference semantics for rendering and Q (DESIGN.md), one candidate at a time.

This is the straightforward implementation a NumPy/OpenCV port would write: a Python loop over
candidates, each rendering its finger rectangles in float64 and counting pixels. The JAX code in
``hybgrax.render`` / ``hybgrax.quality`` must match it; ``experiments/bench_labeling.py`` times it.
"""

from __future__ import annotations

import math

import numpy as np

SNAP = 1024.0


def _snap(v):
    return np.round(v * SNAP) / SNAP


def pixel_coords(size):
    c = (size - 1) / 2.0
    cols, rows = np.meshgrid(np.arange(size) - c, np.arange(size) - c)
    return cols, -rows  # x right, y up


def render_pose_np(fingers, palm, close_distance, theta, width, size=64):
    """fingers: list of (angle_rad, offset, length, thickness); palm: None or (cx, cy, sx, sy)."""
    x, y = pixel_coords(size)
    open_mask = np.zeros((size, size), bool)
    sweep = np.zeros((size, size), bool)
    for angle, off, length, thick in fingers:
        a = angle + theta
        s = _snap(x * math.cos(a) + y * math.sin(a))
        l = _snap(y * math.cos(a) - x * math.sin(a))
        lat = np.abs(l - off) <= thick / 2
        open_mask |= lat & (s >= width / 2) & (s < width / 2 + length)
        sweep |= lat & (s >= close_distance) & (s < width / 2 + length)
    if palm is not None:
        cx, cy, sx, sy = palm
        px = _snap(x * math.cos(theta) + y * math.sin(theta))
        py = _snap(y * math.cos(theta) - x * math.sin(theta))
        open_mask |= (np.abs(px - cx) <= sx / 2) & (np.abs(py - cy) <= sy / 2)
    return open_mask, sweep


def spec_to_np(spec):
    fingers = list(zip(*(np.asarray(v, np.float64).tolist() for v in (
        spec.finger_angle, spec.finger_offset, spec.finger_length, spec.finger_thickness))))
    palm = None
    if np.all(np.asarray(spec.palm_size) > 0):
        palm = tuple(np.asarray(spec.palm_center, np.float64)) + tuple(
            np.asarray(spec.palm_size, np.float64))
    return fingers, palm, float(spec.close_distance)


def q_np(mask, open_mask, sweep, width, lam=(1.0, 0.002, 0.02, 0.1), r1=50.0):
    """Returns (q, feasible, n_open, n_sweep, r3)."""
    size = mask.shape[0]
    c = (size - 1) / 2.0
    n_open = int(np.count_nonzero(open_mask & mask))
    hit = sweep & mask
    n_sweep = int(np.count_nonzero(hit))
    if n_sweep:
        rows, cols = np.nonzero(hit)
        r3 = -((cols.mean() - c) ** 2 + (rows.mean() - c) ** 2)
    else:
        r3 = -2.0 * c * c
    r1v = -r1 if n_open else r1
    q = lam[0] * r1v + lam[1] * n_sweep + lam[2] * r3 - lam[3] * width
    return q, (n_open == 0 and n_sweep > 0), n_open, n_sweep, r3


def score_grid_np(mask, spec, thetas, widths, lam=(1.0, 0.002, 0.02, 0.1), r1=50.0):
    """The per-candidate loop. Returns q (A, W) float64 and feasible (A, W) bool."""
    fingers, palm, close = spec_to_np(spec)
    mask = np.asarray(mask, bool)
    q = np.zeros((len(thetas), len(widths)))
    feas = np.zeros((len(thetas), len(widths)), bool)
    for i, th in enumerate(np.asarray(thetas, np.float64)):
        for j, w in enumerate(np.asarray(widths, np.float64)):
            o, s = render_pose_np(fingers, palm, close, th, w, mask.shape[0])
            q[i, j], feas[i, j], *_ = q_np(mask, o, s, w, lam, r1)
    return q, feas


def weak_labels_np(q, feas, n=10):
    """Flat indices of the n best candidates: feasible first, then Q, then lower index."""
    flat_q, flat_f = q.ravel(), feas.ravel()
    order = sorted(range(flat_q.size), key=lambda k: (not flat_f[k], -flat_q[k], k))
    return np.array(order[:n]), flat_f[order[:n]]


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
