"""Jacquard reader/writer: round trip, the angle convention, malformed and missing files."""

import math

import cv2
import numpy as np
import pytest

from data_fixtures import make_sample, write_dataset
from hybgrax.data import jacquard as jq
from hybgrax.data import jacquard_writer as jw
from hybgrax.rectangles import grasp_to_corners


def test_round_trip(tmp_path):
    written = write_dataset(tmp_path, n_objects=2, n_images=2, size=96)
    refs = jq.scan(tmp_path)
    assert [r.key for r in refs] == ["obj000/0", "obj000/1", "obj001/0", "obj001/1"]
    assert all(r.missing == () for r in refs)
    for ref, s in zip(refs, written):
        r = jq.read_sample(tmp_path, ref)
        np.testing.assert_array_equal(r.rgb, s.rgb)
        np.testing.assert_array_equal(r.perfect_depth, s.perfect_depth)
        np.testing.assert_array_equal(r.stereo_depth, s.stereo_depth)  # NaN holes survive
        assert np.isnan(r.stereo_depth).any()
        np.testing.assert_array_equal(r.mask, s.mask)
        assert r.perfect_depth.dtype == np.float32 and r.mask.dtype == bool
        np.testing.assert_allclose(r.grasps.as_array(), s.grasps.as_array(), atol=1e-4)
        assert r.camera == s.camera
        assert jw.sample_complete(tmp_path, s.object_id, s.index)


def test_read_parts_only(tmp_path):
    write_dataset(tmp_path, 1, 1, size=64)
    r = jq.read_sample(tmp_path, ("obj000", 0), parts=("mask",))
    assert r.rgb is None and r.perfect_depth is None and r.mask is not None


def test_jacquard_angle_is_clockwise_in_image(tmp_path):
    """θJ is measured in the y-down pixel frame: axis (cos θJ, sin θJ) in (x, y) pixels.

    A rectangle with opening ≫ jaw is drawn from the reader's output; the drawn blob's major
    axis (image moments, in the y-down frame) must be θJ, and DESIGN's θ must be −θJ.
    """
    path = tmp_path / "grasps.txt"
    for theta_j in (30.0, -60.0, 80.0):
        path.write_text(f"100;90;{theta_j};80;10\n")
        g = jq.read_grasps_file(path)
        assert g.theta[0] == pytest.approx(-math.radians(theta_j))
        img = np.zeros((200, 200), np.uint8)
        c = grasp_to_corners(g.x[0], g.y[0], g.theta[0], g.opening[0], g.jaw[0])
        cv2.fillPoly(img, [np.round(c * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        m = cv2.moments(img, binaryImage=True)
        axis_ydown = 0.5 * math.degrees(math.atan2(2 * m["mu11"], m["mu20"] - m["mu02"]))
        assert axis_ydown == pytest.approx(theta_j, abs=1.0)
        # The jaw end lies at centre + 0.45·opening·(cos θJ, sin θJ) in pixel coordinates ...
        t = math.radians(theta_j)
        ex, ey = 100 + 36 * math.cos(t), 90 + 36 * math.sin(t)
        assert img[int(round(ey)), int(round(ex))] == 1
        # ... and not at its mirror image (which a sign error would give).
        mx, my = 100 + 36 * math.cos(t), 90 - 36 * math.sin(t)
        assert img[int(round(my)), int(round(mx))] == 0
        assert g.x[0] == 100 and g.y[0] == 90 and g.opening[0] == 80 and g.jaw[0] == 10


def test_writer_writes_jacquard_degrees(tmp_path):
    g = jq.Grasps.from_array([[10.0, 20.0, math.radians(30.0), 40.0, 5.0]])
    jw.write_grasps_file(tmp_path / "g.txt", g)
    x, y, t, o, j = (float(v) for v in (tmp_path / "g.txt").read_text().split(";"))
    assert (x, y, o, j) == (10.0, 20.0, 40.0, 5.0) and t == pytest.approx(-30.0)


@pytest.mark.parametrize("line", ["1;2;3;4", "1;2;3;4;5;6", "1;2;x;4;5", "1;2;3;nan;5",
                                  "1;2;3;0;5", "1,2,3,4,5"])
def test_malformed_line_names_file_and_line(tmp_path, line):
    path = tmp_path / "0_a_grasps.txt"
    path.write_text("1;2;3;4;5\n\n" + line + "\n")
    with pytest.raises(jq.DatasetFormatError, match=r"0_a_grasps\.txt:3:"):
        jq.read_grasps_file(path)


def test_missing_files_are_reported(tmp_path):
    write_dataset(tmp_path, 1, 2, size=64)
    jq.sample_path(tmp_path, "obj000", 1, "stereo_depth.tiff").unlink()
    jq.sample_path(tmp_path, "obj000", 1, "mask.png").unlink()
    refs = jq.scan(tmp_path)
    assert [r.missing for r in refs] == [(), ("stereo_depth.tiff", "mask.png")]
    assert not jw.sample_complete(tmp_path, "obj000", 1)
    with pytest.raises(FileNotFoundError, match="1_obj000_stereo_depth.tiff"):
        jq.read_sample(tmp_path, refs[1])
    r = jq.read_sample(tmp_path, refs[1], parts=("rgb", "perfect_depth"))
    assert r.rgb is not None
    with pytest.raises(FileNotFoundError):
        jq.scan(tmp_path / "nope")


def test_group_jaw_sizes():
    g = jq.Grasps.from_array([[1, 2, 0.5, 10, 1], [3, 4, 0.1, 8, 1], [1, 2, 0.5, 10, 2],
                              [1, 2, 0.7, 10, 1]])
    first, groups = jq.group_jaw_sizes(g)
    assert [list(x) for x in groups] == [[0, 2], [1], [3]]
    np.testing.assert_array_equal(first.theta, [0.5, 0.1, 0.7])


def test_writer_validates(tmp_path):
    s = make_sample("o", 0, seed=1, size=32)
    bad = jq.JacquardSample(**{**s.__dict__, "perfect_depth": s.perfect_depth.astype(np.float64)})
    with pytest.raises(ValueError, match="perfect_depth must be"):
        jw.write_sample(tmp_path, bad)
    with pytest.raises(ValueError, match="object id"):
        jw.write_sample(tmp_path, jq.JacquardSample(**{**s.__dict__, "object_id": "a/b"}))
    assert not list(tmp_path.rglob("*.png"))


def test_camera_file_fallback(tmp_path):
    write_dataset(tmp_path, 1, 1, size=32, camera=False)
    assert jq.read_camera(tmp_path, "obj000", 0) is None
    cam = jq.Intrinsics(fx=100.0, fy=100.0, cx=15.5, cy=15.5, width=32, height=32)
    jw.write_camera(tmp_path, cam)
    assert jq.read_sample(tmp_path, ("obj000", 0)).camera == cam
    (tmp_path / "camera.json").write_text("{}")
    with pytest.raises(jq.DatasetFormatError, match="camera.json"):
        jq.read_camera(tmp_path)
