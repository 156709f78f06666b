"""Grasp rectangles: (x, y, θ, opening, jaw) ↔ 4 corners, and the rectangle metric.

Conventions (DESIGN.md): image coordinates are (x = column, right; y = row, down); θ is in
radians, counter-clockwise *as seen in the image* (towards −y), θ = 0 along +x. The closing
axis of a parallel gripper is the unit vector ``u = (cos θ, −sin θ)`` in (x, y) pixel
coordinates. A grasp rectangle has

* ``opening``: its extent along ``u`` (the distance between the jaws, px), and
* ``jaw``: its extent across ``u`` (the jaw size, px).

Corner order (the Cornell convention, as read by GG-CNN / GR-ConvNet): ``p0 → p1`` runs along
the closing axis, ``p1 → p2`` across it::

    p0 = c − u·o/2 − v·j/2     p1 = c + u·o/2 − v·j/2
    p3 = c − u·o/2 + v·j/2     p2 = c + u·o/2 + v·j/2      with v = (sin θ, cos θ)

(v is u turned 90° clockwise as seen in the image.) Jacquard's and Cornell's files are
converted to this at their readers (``hybgrax.data.jacquard``, ``hybgrax.data.cornell``).

The rectangle metric (Jiang et al. 2011; used by GR-ConvNet and paper §V-B for the parallel
model): a predicted rectangle is correct when, for at least one ground-truth rectangle, the
IoU of the two rectangles exceeds 0.25 and their angles differ by less than 30°, angles taken
modulo 180° (a parallel grasp at θ and θ + π is the same grasp). The IoU here is exact (convex
polygon clipping), not rasterised.

Plain NumPy: this module is for data I/O and evaluation, not for jitted code.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "grasp_to_corners",
    "corners_to_grasp",
    "parallel_angle",
    "parallel_angle_diff",
    "polygon_area",
    "rectangle_iou",
    "rectangle_match",
    "IOU_THRESHOLD",
    "ANGLE_THRESHOLD",
]

IOU_THRESHOLD = 0.25
ANGLE_THRESHOLD = math.radians(30.0)


def grasp_to_corners(x, y, theta, opening, jaw) -> np.ndarray:
    """Corners of grasp rectangles.

    Args:
      x, y: (...) centre in image px (column, row). theta: (...) radians (DESIGN convention).
      opening: (...) extent along the closing axis, px. jaw: (...) extent across it, px.

    Returns:
      (..., 4, 2) float64 corners (x, y) in the order p0, p1, p2, p3 (module docstring).
    """
    x, y, theta, opening, jaw = np.broadcast_arrays(*(np.asarray(v, np.float64)
                                                      for v in (x, y, theta, opening, jaw)))
    c, s = np.cos(theta), np.sin(theta)
    u = np.stack([c, -s], axis=-1)
    v = np.stack([s, c], axis=-1)
    ctr = np.stack([x, y], axis=-1)
    ho = (opening / 2)[..., None]
    hj = (jaw / 2)[..., None]
    return np.stack([ctr - u * ho - v * hj, ctr + u * ho - v * hj,
                     ctr + u * ho + v * hj, ctr - u * ho + v * hj], axis=-2)


def corners_to_grasp(corners) -> tuple[np.ndarray, ...]:
    """Inverse of ``grasp_to_corners`` for (near-)rectangles, e.g. Cornell's hand labels.

    The centre is the mean of the corners; the closing axis is the mean of edges p0→p1 and
    p3→p2; opening and jaw are the mean lengths of the two pairs of opposite edges.

    Args:
      corners: (..., 4, 2) corners (x, y) in image px, p0→p1 along the closing axis.

    Returns:
      x, y, theta (radians in (−π, π]), opening, jaw: each (...) float64.
    """
    p = np.asarray(corners, np.float64)
    if p.shape[-2:] != (4, 2):
        raise ValueError(f"corners must be (..., 4, 2), got {p.shape}")
    ctr = p.mean(axis=-2)
    along = ((p[..., 1, :] - p[..., 0, :]) + (p[..., 2, :] - p[..., 3, :])) / 2
    theta = np.arctan2(-along[..., 1], along[..., 0])
    opening = (np.linalg.norm(p[..., 1, :] - p[..., 0, :], axis=-1)
               + np.linalg.norm(p[..., 2, :] - p[..., 3, :], axis=-1)) / 2
    jaw = (np.linalg.norm(p[..., 2, :] - p[..., 1, :], axis=-1)
           + np.linalg.norm(p[..., 3, :] - p[..., 0, :], axis=-1)) / 2
    return ctr[..., 0], ctr[..., 1], theta, opening, jaw


def parallel_angle(theta) -> np.ndarray:
    """θ modulo π, in [−π/2, π/2): the angle of a parallel (symmetric) grasp.
    ``theta``: radians, any shape (...); returns (...) float64 radians."""
    t = np.asarray(theta, np.float64)
    return (t + np.pi / 2) % np.pi - np.pi / 2


def parallel_angle_diff(theta_a, theta_b) -> np.ndarray:
    """|θa − θb| modulo π, in [0, π/2]: the angle error between two parallel grasps.
    ``theta_a``, ``theta_b``: radians, broadcastable; returns their broadcast shape, float64
    radians."""
    d = np.abs(np.asarray(theta_a, np.float64) - np.asarray(theta_b, np.float64)) % np.pi
    return np.minimum(d, np.pi - d)


def polygon_area(poly) -> float:
    """Area of a simple polygon, (N, 2) vertices in order (shoelace, unsigned)."""
    p = np.asarray(poly, np.float64)
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2)


def _ccw(poly: np.ndarray) -> np.ndarray:
    """The polygon's vertices in counter-clockwise order (of the (x, y) plane as written)."""
    x, y = poly[:, 0], poly[:, 1]
    signed = np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))
    return poly if signed >= 0 else poly[::-1]


def _clip(subject: list, a: np.ndarray, b: np.ndarray) -> list:
    """Sutherland–Hodgman: keep the part of ``subject`` left of the directed edge a→b."""
    def side(p):
        return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])

    out = []
    n = len(subject)
    for i in range(n):
        cur, nxt = subject[i], subject[(i + 1) % n]
        sc, sn = side(cur), side(nxt)
        if sc >= 0:
            out.append(cur)
        if (sc >= 0) != (sn >= 0):
            t = sc / (sc - sn)
            out.append(cur + t * (nxt - cur))
    return out


def _convex_intersection_area(p: np.ndarray, q: np.ndarray) -> float:
    p, q = _ccw(p), _ccw(q)
    poly = list(p)
    for i in range(len(q)):
        if not poly:
            return 0.0
        poly = _clip(poly, q[i], q[(i + 1) % len(q)])
    return polygon_area(np.array(poly)) if len(poly) >= 3 else 0.0


def rectangle_iou(corners_a, corners_b) -> float:
    """Exact intersection over union of two convex quadrilaterals.

    Args:
      corners_a, corners_b: (4, 2) corners (x, y), in order around the rectangle (either way).
    """
    a = np.asarray(corners_a, np.float64)
    b = np.asarray(corners_b, np.float64)
    if a.shape != (4, 2) or b.shape != (4, 2):
        raise ValueError(f"rectangles must be (4, 2) corners, got {a.shape} and {b.shape}")
    inter = _convex_intersection_area(a, b)
    union = polygon_area(a) + polygon_area(b) - inter
    return inter / union if union > 0 else 0.0


def rectangle_match(pred, gts, *, iou_threshold: float = IOU_THRESHOLD,
                    angle_threshold: float = ANGLE_THRESHOLD) -> bool:
    """The rectangle metric: does ``pred`` match any ground-truth grasp?

    Args:
      pred: one grasp (x, y, theta, opening, jaw) (scalars; θ radians).
      gts: ground-truth grasps: a sequence of such tuples, or a (G, 5) array.
      iou_threshold: IoU must exceed this (0.25). angle_threshold: radians (30°), strict.

    Returns:
      True when some ground truth has IoU > iou_threshold and parallel angle difference
      < angle_threshold.
    """
    gts = np.asarray(gts, np.float64).reshape(-1, 5)
    pc = grasp_to_corners(*pred)
    for g in gts:
        if parallel_angle_diff(pred[2], g[2]) >= angle_threshold:
            continue
        if rectangle_iou(pc, grasp_to_corners(*g)) > iou_threshold:
            return True
    return False
