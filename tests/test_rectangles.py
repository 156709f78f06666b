"""Grasp rectangles: corner conventions, exact IoU, the rectangle metric."""

import math

import cv2
import numpy as np
import pytest

from hybgrax.grippers import get_gripper
from hybgrax.rectangles import (corners_to_grasp, grasp_to_corners, parallel_angle,
                                parallel_angle_diff, polygon_area, rectangle_iou,
                                rectangle_match)
from hybgrax.render import render_pose


def test_axis_aligned_corners():
    c = grasp_to_corners(10.0, 20.0, 0.0, 8.0, 4.0)
    np.testing.assert_allclose(c, [[6, 18], [14, 18], [14, 22], [6, 22]], atol=1e-12)
    # θ = 90° (CCW as seen): the closing axis points up the image (−y).
    c = grasp_to_corners(10.0, 20.0, math.pi / 2, 8.0, 4.0)
    np.testing.assert_allclose(c[1] - c[0], [0.0, -8.0], atol=1e-12)


def test_corners_round_trip():
    rng = np.random.default_rng(0)
    g = rng.uniform([0, 0, -math.pi + 0.01, 5, 2], [100, 100, math.pi - 0.01, 50, 20], (50, 5))
    back = np.stack(corners_to_grasp(grasp_to_corners(*g.T)), axis=1)
    np.testing.assert_allclose(back, g, atol=1e-9)


def test_parallel_gripper_fingers_sit_at_the_rectangle_ends():
    """The renderer's 2f fingers at (θ, w = opening) lie beyond the rectangle's short edges."""
    spec = get_gripper("2f")
    size, opening = 64, 30.0
    for deg in (0.0, 35.0, 90.0, 140.0):
        t = math.radians(deg)
        open_mask, _ = render_pose(spec, t, opening, size)
        ys, xs = np.nonzero(np.asarray(open_mask))
        c = (size - 1) / 2
        corners = grasp_to_corners(c, c, t, opening, 10.0)
        u = (corners[1] - corners[0]) / opening  # closing axis, image (x, y)
        proj = (xs - c) * u[0] + (ys - c) * u[1]
        across = -(xs - c) * u[1] + (ys - c) * u[0]
        assert proj.min() < -opening / 2 + 1 and proj.max() > opening / 2 - 1
        assert np.all(np.abs(proj) >= opening / 2 - 1)  # nothing between the jaws
        assert np.abs(across).max() < np.abs(proj).max()  # fingers spread along u, not across


def _raster_iou(a, b, scale=8, size=120):
    ia = np.zeros((size * scale, size * scale), np.uint8)
    ib = ia.copy()
    cv2.fillPoly(ia, [np.round(a * scale).astype(np.int32)], 1)
    cv2.fillPoly(ib, [np.round(b * scale).astype(np.int32)], 1)
    return (ia & ib).sum() / max((ia | ib).sum(), 1)


def test_iou_exact_cases():
    a = grasp_to_corners(50, 50, 0.0, 20, 10)
    assert rectangle_iou(a, a) == pytest.approx(1.0)
    assert rectangle_iou(a, grasp_to_corners(50, 50, math.pi, 20, 10)) == pytest.approx(1.0)
    assert rectangle_iou(a, grasp_to_corners(90, 50, 0.0, 20, 10)) == 0.0
    # Shifted by half its length: overlap 10×10 = 100, union 300.
    assert rectangle_iou(a, grasp_to_corners(60, 50, 0.0, 20, 10)) == pytest.approx(1 / 3)
    assert polygon_area(a) == pytest.approx(200.0)


def test_iou_matches_rasterised():
    rng = np.random.default_rng(1)
    for _ in range(30):
        g1 = rng.uniform([40, 40, -3, 10, 5], [80, 80, 3, 40, 20])
        g2 = g1 + rng.uniform([-10, -10, -0.8, -5, -3], [10, 10, 0.8, 5, 3])
        a, b = grasp_to_corners(*g1), grasp_to_corners(*g2)
        assert rectangle_iou(a, b) == pytest.approx(_raster_iou(a, b), abs=0.02)
        assert rectangle_iou(a, b) == pytest.approx(rectangle_iou(b, a), abs=1e-12)


def test_parallel_angles():
    assert parallel_angle_diff(math.radians(170), math.radians(-5)) == pytest.approx(
        math.radians(5))
    assert parallel_angle_diff(0.0, math.pi) == pytest.approx(0.0)
    assert parallel_angle_diff(0.0, math.pi / 2) == pytest.approx(math.pi / 2)
    t = parallel_angle(np.array([math.pi, -math.pi / 2, 3 * math.pi / 4]))
    np.testing.assert_allclose(t, [0.0, -math.pi / 2, -math.pi / 4], atol=1e-12)


def test_rectangle_match():
    gt = [(50, 50, 0.0, 30, 10), (10, 10, 1.0, 30, 10)]
    assert rectangle_match((52, 50, math.radians(25), 30, 10), gt)
    assert not rectangle_match((52, 50, math.radians(35), 30, 10), gt)  # angle too far
    assert rectangle_match((52, 50, math.pi + 0.1, 30, 10), gt)  # θ mod 180°
    assert not rectangle_match((80, 80, 0.0, 30, 10), gt)  # no overlap
    assert rectangle_match((10, 10, 1.0, 30, 10), np.asarray(gt))


def test_corners_to_grasp_of_one_quadrilateral_worked_by_hand():
    """A single (4, 2) quadrilateral that is not a rectangle: the closing axis is the mean of
    edges p0→p1 = (4, 0) and p3→p2 = (4, 2), i.e. (4, 1), so θ = atan2(−1, 4) (y points
    down); opening = (4 + √20) / 2, jaw = (4 + 2) / 2, centre = the corners' mean."""
    p = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 2.0]])
    x, y, theta, opening, jaw = corners_to_grasp(p)
    assert (float(x), float(y)) == (2.0, 1.5)
    assert float(theta) == pytest.approx(math.atan2(-1.0, 4.0), abs=1e-12)
    assert float(opening) == pytest.approx((4.0 + math.sqrt(20.0)) / 2, abs=1e-12)
    assert float(jaw) == pytest.approx(3.0, abs=1e-12)
    with pytest.raises(ValueError, match=r"corners must be \(\.\.\., 4, 2\), got \(3, 2\)"):
        corners_to_grasp(p[:3])


def test_iou_does_not_depend_on_the_corners_winding_or_the_scale():
    """[0, 2]² and [1, 3] × [0, 2] overlap in 2 of 6 units: IoU 1/3, whichever way each
    quadrilateral is written, and at any scale (0.25 px squares too)."""
    a = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    b = a + [1.0, 0.0]
    for s in (1.0, 0.25):
        for pa in (a, a[::-1]):
            for pb in (b, b[::-1], np.roll(b[::-1], 1, axis=0)):
                assert rectangle_iou(s * pa, s * pb) == pytest.approx(1 / 3, abs=1e-12)


def test_iou_of_disjoint_degenerate_and_malformed_rectangles():
    a = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    for shift in ([5.0, 0.0], [-5.0, 0.0], [0.0, 5.0], [0.0, -5.0]):  # disjoint: the clip
        assert rectangle_iou(a, a + shift) == 0.0  # empties at one of the four edges
    assert rectangle_iou(np.zeros((4, 2)), np.zeros((4, 2))) == 0.0  # no area: 0, not NaN
    assert polygon_area(a[:2]) == 0.0  # fewer than 3 vertices
    for bad in ((a[:3], a), (a, a[:3])):
        with pytest.raises(ValueError, match=r"rectangles must be \(4, 2\) corners, got"):
            rectangle_iou(*bad)


def test_rectangle_metric_thresholds_are_strict():
    """IoU must exceed 0.25 and the angle error be under 30°: a grasp at exactly IoU 0.25
    (a 2 px square in the corner of a 4 px one) or exactly 30° off does not match."""
    from hybgrax.rectangles import ANGLE_THRESHOLD, IOU_THRESHOLD

    assert (IOU_THRESHOLD, ANGLE_THRESHOLD) == (0.25, math.radians(30.0))
    gt = (2.0, 2.0, 0.0, 4.0, 4.0)
    assert rectangle_iou(grasp_to_corners(1.0, 1.0, 0.0, 2.0, 2.0), grasp_to_corners(*gt)) == 0.25
    assert not rectangle_match((1.0, 1.0, 0.0, 2.0, 2.0), [gt])
    assert rectangle_match((1.0, 1.0, 0.0, 2.01, 2.01), [gt])
    assert not rectangle_match((2.0, 2.0, ANGLE_THRESHOLD, 4.0, 4.0), [gt])
    assert rectangle_match((2.0, 2.0, ANGLE_THRESHOLD - 1e-9, 4.0, 4.0), [gt])
