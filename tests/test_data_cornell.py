"""Cornell reader on fixture files written here in Cornell's format."""

import math

import cv2
import numpy as np
import pytest

from hybgrax.data import cornell
from hybgrax.data.jacquard import DatasetFormatError

from strict_json import last_json


H, W = 48, 64


def _write_image(folder, n, rects, points=None, tiff=None, nan_rect=True):
    folder.mkdir(parents=True, exist_ok=True)
    stem = folder / f"pcd{n:04d}"
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 0] = 200  # red in RGB order
    cv2.imwrite(str(stem) + "r.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    lines = [f"{x:.2f} {y:.2f}" for r in rects for x, y in r]
    if nan_rect:
        lines[4:4] = ["NaN NaN", "10 10", "12 10", "12 12"]
    (folder / f"pcd{n:04d}cpos.txt").write_text("\n".join(lines) + "\n")
    if points is not None:
        head = ["# .PCD v.7 - Point Cloud Data file format", "FIELDS x y z rgb index",
                "SIZE 4 4 4 4 4", "TYPE F F F F U", "COUNT 1 1 1 1 1", f"WIDTH {len(points)}",
                "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {len(points)}", "DATA ascii"]
        body = [f"{x} {y} {z} 4.2e+06 {i}" for x, y, z, i in points]
        (folder / f"pcd{n:04d}.txt").write_text("\n".join(head + body) + "\n")
    if tiff is not None:
        cv2.imwrite(str(stem) + "d.tiff", tiff)
    return stem


RECT_A = [(10, 10), (30, 10), (30, 16), (10, 16)]  # closing axis +x, opening 20, jaw 6
# Closing axis up-right as seen in the image (towards −y): θ = +45°.
RECT_B = [(20, 30), (30, 20), (32, 22), (22, 32)]


def test_rectangles_and_nan_count(tmp_path):
    _write_image(tmp_path / "01", 100, [RECT_A, RECT_B], points=[(1000, 0, 0, 0)])
    g, skipped = cornell.read_rectangles(tmp_path / "01" / "pcd0100cpos.txt")
    assert skipped == 1 and len(g) == 2
    np.testing.assert_allclose([g.x[0], g.y[0], g.theta[0], g.opening[0], g.jaw[0]],
                               [20, 13, 0, 20, 6], atol=1e-6)
    assert g.theta[1] == pytest.approx(math.radians(45))
    assert g.opening[1] == pytest.approx(math.hypot(10, 10), abs=1e-6)
    assert g.jaw[1] == pytest.approx(math.hypot(2, 2), abs=1e-6)


def test_pcd_depth_and_sample(tmp_path):
    pts = [(3000.0, 400.0, 0.0, 0), (1000.0, 0.0, 0.0, W + 2), (600.0, 0.0, 800.0, H * W - 1)]
    _write_image(tmp_path / "02", 101, [RECT_A], points=pts)
    refs = cornell.scan(tmp_path)
    assert [r.key for r in refs] == ["02/pcd0101"] and refs[0].missing == ()
    s = cornell.read_sample(refs[0])
    assert s.rgb.shape == (H, W, 3) and s.rgb[0, 0, 0] == 200 and s.rgb[0, 0, 2] == 0
    assert s.depth.dtype == np.float32 and s.depth.shape == (H, W)
    assert s.depth[0, 0] == pytest.approx(math.hypot(3000, 400) / 1000)
    assert s.depth[1, 2] == pytest.approx(1.0)
    assert s.depth[H - 1, W - 1] == pytest.approx(1.0)
    assert np.count_nonzero(s.depth) == 3
    assert s.n_skipped == 1


def test_tiff_depth_preferred(tmp_path):
    d = np.full((H, W), 0.7, np.float32)
    _write_image(tmp_path, 5, [RECT_A], points=[(1000, 0, 0, 0)], tiff=d)
    s = cornell.read_sample(cornell.scan(tmp_path)[0])
    np.testing.assert_array_equal(s.depth, d)


def test_missing_and_malformed(tmp_path):
    _write_image(tmp_path, 7, [RECT_A])  # no depth at all
    (tmp_path / "pcd0008r.png").write_bytes((tmp_path / "pcd0007r.png").read_bytes())
    refs = cornell.scan(tmp_path)
    assert [(r.key, r.missing) for r in refs] == [("pcd0007", ("depth",)),
                                                 ("pcd0008", ("cpos.txt", "depth"))]
    with pytest.raises(FileNotFoundError, match="missing depth"):
        cornell.read_sample(refs[0])
    with pytest.raises(FileNotFoundError, match="pcd0008cpos.txt"):
        cornell.read_sample(refs[1])
    bad = tmp_path / "pcd0009cpos.txt"
    bad.write_text("1 2\n3 4\n5 x\n7 8\n")
    with pytest.raises(DatasetFormatError, match=r"pcd0009cpos\.txt:3:"):
        cornell.read_rectangles(bad)
    bad.write_text("1 2\n3 4\n5 6\n")
    with pytest.raises(DatasetFormatError, match="multiple of 4"):
        cornell.read_rectangles(bad)


def test_label_format_cornell_end_to_end(tmp_path, capsys):
    """``hybgrax label --format cornell`` on a folder in Cornell's layout: a 6 cm box on a
    plane 1 m away (tiff depth), one rectangle across it; the patch set holds one patch at
    the rectangle's centre, its depth-derived mask has the box there, and it has labels."""

    from hybgrax.cli import main
    from hybgrax.data.shards import load_patch_set

    h, w = 120, 160
    depth = np.full((h, w), 1.0, np.float32)
    depth[50:70, 70:90] = 0.94
    rect = [(65, 57), (95, 57), (95, 63), (65, 63)]  # centre (80, 60), across the box
    _write_image(tmp_path / "ds" / "01", 3, [rect], tiff=depth, nan_rect=False)
    rgb = np.zeros((h, w, 3), np.uint8)  # the helper's image is H × W; match the depth
    cv2.imwrite(str(tmp_path / "ds" / "01" / "pcd0003r.png"), rgb)
    out = tmp_path / "patches"
    code = main(["label", "--dataset", str(tmp_path / "ds"), "--format", "cornell",
                 "--gripper", "2f", "--out", str(out), "--json", "--no-progress"])
    summary = last_json(capsys.readouterr().out)
    assert code == 0 and summary["images_labelled"] == 1 and summary["patches"] == 1
    ps = load_patch_set(out)
    p = ps.get([0])
    assert np.allclose(p["centre"][0], [80, 60], atol=0.5)
    assert p["mask"][0][28:36, 28:36].all() and not p["mask"][0][:4, :4].any()
    assert p["label_valid"][0].any()
