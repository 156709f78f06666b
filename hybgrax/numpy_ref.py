"""Plain NumPy reference semantics for rendering and Q (DESIGN.md), one candidate at a time.

This is the straightforward implementation a NumPy/OpenCV port would write: a Python loop over
candidates, each rendering its finger rectangles in float64 and counting pixels. The JAX code in
``hybgrax.render`` / ``hybgrax.quality`` must match it (``tests/``), the NumPy DRLR environment
of the SB3 baseline (``hybgrax.rl.np_env``) is built on it, and
``experiments/bench_labeling.py`` times it. No JAX here.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["pixel_coords", "render_pose_np", "spec_to_np", "q_np", "PAPER_Q", "through_np",
           "q_full_np", "score_grid_np", "weak_labels_np"]

SNAP = 1024.0


def _snap(v):
    return np.round(v * SNAP) / SNAP


def pixel_coords(size):
    """Pixel-centre coordinates about the patch centre: (x, y), each (size, size) float64 px,
    x right, y up; indexed [row, col]."""
    c = (size - 1) / 2.0
    cols, rows = np.meshgrid(np.arange(size) - c, np.arange(size) - c)
    return cols, -rows  # x right, y up


def render_pose_np(fingers, palm, close_distance, theta, width, size=64, margin=0.0):
    """Open footprint and closing sweep of one pose.

    Args:
      fingers: list of (angle radians, offset px, length px, thickness px).
      palm: None or (cx, cy, sx, sy) px, in the gripper frame.
      close_distance: px, inner-face distance from the centre when closed.
      theta: () radians. width: () px, the opening. size: S.
      margin: px of clearance around the open footprint (not the sweep).

    Returns:
      open_mask, sweep: (S, S) bool.
    """
    x, y = pixel_coords(size)
    open_mask = np.zeros((size, size), bool)
    sweep = np.zeros((size, size), bool)
    for angle, off, length, thick in fingers:
        a = angle + theta
        s = _snap(x * math.cos(a) + y * math.sin(a))
        l = _snap(y * math.cos(a) - x * math.sin(a))
        lat = np.abs(l - off) <= thick / 2
        grown = np.abs(l - off) <= thick / 2 + margin
        open_mask |= grown & (s >= width / 2 - margin) & (s < width / 2 + length + margin)
        sweep |= lat & (s >= close_distance) & (s < width / 2 + length)
    if palm is not None:
        cx, cy, sx, sy = palm
        px = _snap(x * math.cos(theta) + y * math.sin(theta))
        py = _snap(y * math.cos(theta) - x * math.sin(theta))
        open_mask |= (np.abs(px - cx) <= sx / 2 + margin) & (np.abs(py - cy) <= sy / 2 + margin)
    return open_mask, sweep


def spec_to_np(spec):
    """A GripperSpec as ``render_pose_np``'s (fingers, palm, close_distance), float64 px/rad."""
    fingers = list(zip(*(np.asarray(v, np.float64).tolist() for v in (
        spec.finger_angle, spec.finger_offset, spec.finger_length, spec.finger_thickness))))
    palm = None
    if np.all(np.asarray(spec.palm_size) > 0):
        palm = tuple(np.asarray(spec.palm_center, np.float64)) + tuple(
            np.asarray(spec.palm_size, np.float64))
    return fingers, palm, float(spec.close_distance)


def q_np(mask, open_mask, sweep, width, lam=(1.0, 0.002, 0.02, 0.1), r1=50.0):
    """The paper's Q of one rendered pose.

    Args:
      mask: (S, S) bool object. open_mask, sweep: (S, S) bool, from ``render_pose_np``.
      width: () px. lam: (λ1..λ4). r1: the collision reward.

    Returns:
      (q float, feasible bool, n_open int, n_sweep int, r3 float): n_open / n_sweep are the
      object pixels under the open footprint / the sweep; r3 is −(squared distance, px², of the
      swept object pixels' centroid from the patch centre).
    """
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


PAPER_Q = dict(lam=(1.0, 0.002, 0.02, 0.1), r1=50.0, margin=0.0, centre_power=2.0,
               overlap_bonus=0.0, through=0.0, through_offset=10 / 3.5, through_spread=1.5 / 28,
               through_pad=0.0, min_q=-math.inf)


def through_np(mask, theta, width, offset, spread, pad=0.0):
    """The through check, point by point: at -offset, 0, +offset px along the closing axis
    (the gripper's x axis), is any of the five points spaced spread * (width + pad) across it
    (rounded to the nearest pixel centre) on the object?

    mask: (S, S) bool. theta: radians. width, offset, pad: px. Returns a bool.
    """
    size = mask.shape[0]
    c = (size - 1) / 2.0
    ux, uy = math.cos(theta), math.sin(theta)  # closing axis, y up
    vx, vy = -uy, ux
    for k in (-1, 0, 1):
        hit = False
        for j in (-2, -1, 0, 1, 2):
            x = k * offset * ux + j * spread * (width + pad) * vx
            y = k * offset * uy + j * spread * (width + pad) * vy
            col, row = math.floor(c + x + 0.5), math.floor(c - y + 0.5)
            if 0 <= col < size and 0 <= row < size and mask[row, col]:
                hit = True
        if not hit:
            return False
    return True


def q_full_np(mask, spec_np, theta, width, prm):
    """Q with every term of QParams (``prm`` like PAPER_Q), written out for one candidate.

    mask: (S, S) bool. spec_np: from ``spec_to_np``. theta: radians. width: px.
    Returns (q float, feasible bool).
    """
    size = mask.shape[0]
    c = (size - 1) / 2.0
    o, s = render_pose_np(*spec_np, theta, width, size, prm["margin"])
    collide = bool(np.any(o & mask))
    hit = s & mask
    n = int(np.count_nonzero(hit))
    if n:
        rows, cols = np.nonzero(hit)
        dist = math.hypot(cols.mean() - c, rows.mean() - c)
    else:
        dist = math.sqrt(2.0) * c
    lam = prm["lam"]
    q = (lam[0] * (-prm["r1"] if collide else prm["r1"]) + lam[1] * n
         - lam[2] * dist ** prm["centre_power"] - lam[3] * width)
    q += prm["overlap_bonus"] if n else -prm["overlap_bonus"]
    through = True
    if prm["through"]:
        through = through_np(mask, theta, width, prm["through_offset"], prm["through_spread"],
                             prm["through_pad"])
        q += prm["through"] if through else -prm["through"]
    return q, (not collide) and n > 0 and through and q >= prm["min_q"]


def score_grid_np(mask, spec, thetas, widths, lam=(1.0, 0.002, 0.02, 0.1), r1=50.0, margin=0.0):
    """The per-candidate loop over a grid.

    Args:
      mask: (S, S) bool. spec: GripperSpec. thetas: (A,) radians. widths: (W,) px.
      lam, r1: Q's weights. margin: the collision clearance, px.

    Returns:
      q: (A, W) float64. feasible: (A, W) bool.
    """
    fingers, palm, close = spec_to_np(spec)
    mask = np.asarray(mask, bool)
    q = np.zeros((len(thetas), len(widths)))
    feas = np.zeros((len(thetas), len(widths)), bool)
    for i, th in enumerate(np.asarray(thetas, np.float64)):
        for j, w in enumerate(np.asarray(widths, np.float64)):
            o, s = render_pose_np(fingers, palm, close, th, w, mask.shape[0], margin)
            q[i, j], feas[i, j], *_ = q_np(mask, o, s, w, lam, r1)
    return q, feas


def weak_labels_np(q, feas, n=10):
    """The n best candidates: feasible first, then Q, then lower index.

    q: (A, W) float. feas: (A, W) bool. Returns (n,) int indices into ``q.ravel()`` and their
    (n,) bool feasibility (fewer than n where A · W < n).
    """
    flat_q, flat_f = q.ravel(), feas.ravel()
    order = sorted(range(flat_q.size), key=lambda k: (not flat_f[k], -flat_q[k], k))
    return np.array(order[:n]), flat_f[order[:n]]
