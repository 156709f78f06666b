"""``render_pose`` against an independent geometry: OpenCV's point-in-polygon test.

The NumPy reference in ``tests/reference.py`` re-implements render.py's own frame arithmetic;
this one does not share it: each finger is a polygon built from its corners in the image
frame (rows down), and a pixel belongs to it when ``cv2.pointPolygonTest`` puts the pixel's
centre inside. Pixel centres within 0.01 px of an edge (the ties the snapping in render.py
resolves one way) are not compared.
"""

import math

import cv2
import numpy as np
import pytest

from hybgrax.grippers import PRESETS, get_gripper
from hybgrax.render import render_pose

S = 64


def _corners(angle, offset, thickness, s0, s1):
    """The finger's rectangle between distances s0 and s1 along its ray, image (col, row)."""
    u = np.array([math.cos(angle), math.sin(angle)])
    v = np.array([-u[1], u[0]])
    pts = [s * u + ll * v for s, ll in ((s0, offset - thickness / 2), (s1, offset - thickness / 2),
                                        (s1, offset + thickness / 2), (s0, offset + thickness / 2))]
    c = (S - 1) / 2
    return np.array([[c + x, c - y] for x, y in pts], np.float32)  # math y up -> row down


def _reference(spec, theta, width):
    """(inside, ambiguous) masks for the open fingers and for the closing sweep."""
    out = []
    for s0 in (width / 2, float(spec.close_distance)):
        inside = np.zeros((S, S), bool)
        near = np.zeros((S, S), bool)
        for f in spec.fingers():
            poly = _corners(math.radians(f.angle_deg) + theta, f.offset, f.thickness, s0,
                            width / 2 + f.length)
            for r in range(S):
                for c in range(S):
                    d = cv2.pointPolygonTest(poly, (float(c), float(r)), True)
                    inside[r, c] |= d > 0.01
                    near[r, c] |= abs(d) <= 0.01
        out.append((inside, near & ~inside))
    return out


@pytest.mark.parametrize("name", PRESETS)
def test_render_pose_matches_point_in_polygon(name):
    spec = get_gripper(name)
    assert not spec.has_palm  # the presets have none; the palm is checked in test_render
    rng = np.random.default_rng(sum(map(ord, name)))
    lo, hi = float(spec.width_min), min(float(spec.width_max), S - 12.0)  # fingers on the patch
    for theta, width in [(0.0, hi), (math.radians(37.0), lo)] + [
            (float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(lo, hi)))]:
        got = [np.asarray(m) for m in render_pose(spec, theta, width, S)]
        for mask, (inside, tie) in zip(got, _reference(spec, theta, width)):
            assert inside.sum() > 20  # something to compare
            np.testing.assert_array_equal(mask & ~tie, inside, err_msg=f"{name} θ={theta} w={width}")
