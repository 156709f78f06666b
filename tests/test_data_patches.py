"""Patch cropping, the scale rule, the depth mask, and labels against the NumPy reference."""

import math

import cv2

import numpy as np
import pytest

from data_fixtures import TABLE_DEPTH, make_camera, make_sample
from hybgrax.data.jacquard import Grasps
from hybgrax.data.patches import (ImageRecord, ScaleRule, box_indices, crop_patches,
                                  extract_patches, grasp_centres, make_labeller, patch_scales)
from hybgrax.grids import coarse_grid
from hybgrax.grippers import get_gripper
from hybgrax.quality import LABEL_Q
from reference import score_grid_np


def _record(size=256, seed=3):
    s = make_sample("o", 0, seed=seed, size=size)
    return ImageRecord("o/0", s.rgb, s.perfect_depth, s.mask, s.grasps, s.camera)


def test_grasp_centres_dedupe():
    g = Grasps.from_array([[1, 2, 0.1, 9, 1], [1, 2, 0.1, 9, 2], [5, 5, 0.3, 9, 1],
                           [1, 2, 1.0, 9, 1]])
    c, first, counts = grasp_centres(g)
    np.testing.assert_array_equal(c, [[1, 2], [5, 5]])
    np.testing.assert_array_equal(first, [0, 2])
    np.testing.assert_array_equal(counts, [3, 1])


def test_metric_scale_rule():
    rec = _record()
    centres, first, _ = grasp_centres(rec.grasps)
    s = patch_scales(rec, centres, ScaleRule("metric", px_per_m=500.0))
    # Grasp centres are on object tops: z = depth there; one patch px = 2 mm.
    z = rec.depth[np.round(centres[:, 1]).astype(int), np.round(centres[:, 0]).astype(int)]
    assert np.all(z < TABLE_DEPTH)
    np.testing.assert_allclose(s, rec.camera.fx / (500.0 * z), rtol=1e-6)
    with pytest.raises(ValueError, match="camera intrinsics"):
        patch_scales(ImageRecord("k", rec.rgb, rec.depth, None, rec.grasps, None), centres,
                     ScaleRule("metric", px_per_m=500.0))
    np.testing.assert_allclose(patch_scales(rec, centres, ScaleRule("span", span=128.0)), 2.0)


def test_crop_geometry():
    """An image whose pixels encode their own coordinates: a patch samples the right ones."""
    h, w = 90, 120
    rows, cols = np.mgrid[0:h, 0:w]
    depth = (cols + 1000.0 * rows).astype(np.float32)
    rgb = np.stack([cols, rows, np.zeros_like(cols)], -1).astype(np.uint8)
    mask = (cols > 60)
    rec = ImageRecord("k", rgb, depth, mask, Grasps.empty())
    p = crop_patches(rec, np.array([[60.0, 40.0], [2.0, 3.0]]), np.array([2.0, 1.0]), size=8)
    d = p["depth"][0]
    # Box of 16 px centred on 60 (half-pixel ties go up): columns 53..68; patch pixel j
    # samples box pixel 2j + 1.
    np.testing.assert_array_equal(d[0] % 1000, 53 + 2 * np.arange(8) + 1)
    np.testing.assert_array_equal(d[:, 0] // 1000, 33 + 2 * np.arange(8) + 1)
    # RGB is area-averaged over the same box: 2×2 means of column indices.
    np.testing.assert_allclose(p["rgb"][0, 0, :, 0], 53 + 2 * np.arange(8) + 0.5, atol=0.51)
    np.testing.assert_array_equal(p["mask_gt"][0], d % 1000 > 60)
    # Near the border the edge pixels repeat.
    assert p["depth"][1][0, 0] == 0.0 and p["depth"][1][7, 7] == 1000.0 * 7 + 6


def test_patches_and_depth_mask():
    rec = _record(size=384)
    p = extract_patches(rec, ScaleRule("metric", px_per_m=500.0))
    n = len(p["centre"])
    assert n == 3 and p["rgb"].shape == (n, 64, 64, 3) and p["mask_gt"].dtype == bool
    # The grasp centre is on the object, at the patch centre.
    assert np.all(p["mask_gt"][:, 31:33, 31:33])
    # Opening in patch px = image opening / scale; θ unchanged.
    _, first, _ = grasp_centres(rec.grasps)
    np.testing.assert_allclose(p["pm_width"], rec.grasps.opening[first] / p["scale"], rtol=1e-5)
    lab = make_labeller(get_gripper("2f"), coarse_grid(), size=64)
    out = lab(p["depth"], p["mask_gt"])
    iou = (out["mask"] & p["mask_gt"]).sum((1, 2)) / (out["mask"] | p["mask_gt"]).sum((1, 2))
    assert np.all(iou > 0.95)


def test_labels_match_numpy_reference():
    rec = _record(size=256, seed=5)
    p = extract_patches(rec, ScaleRule("metric", px_per_m=500.0))
    spec, grid = get_gripper("3f-v1"), coarse_grid()
    for label_mask in ("gt", "depth"):
        out = make_labeller(spec, grid, label_mask=label_mask)(p["depth"], p["mask_gt"])
        for k in range(len(p["depth"])):
            m = p["mask_gt"][k] if label_mask == "gt" else out["mask"][k]
            q, feas = score_grid_np(m, spec, grid.thetas, grid.widths,
                                    margin=float(LABEL_Q.margin))  # the labels' default Q
            np.testing.assert_array_equal(out["feasible"][k], feas)
            best = np.sort(np.where(feas, q, -np.inf).ravel())[::-1][:10]
            valid = out["label_valid"][k]
            assert valid.sum() == min(10, feas.sum())
            np.testing.assert_allclose(out["label_q"][k][valid], best[valid], atol=1e-3)
            idx = out["label_index"][k][valid]
            np.testing.assert_allclose(q.ravel()[idx], best[valid], atol=1e-3)
            th = np.asarray(grid.flat()[0])[idx]
            np.testing.assert_allclose(out["label_theta"][k][valid], th)


def test_make_labeller_rejects_bad_shapes():
    lab = make_labeller(get_gripper("2f"), coarse_grid())
    with pytest.raises(ValueError, match="depth patches must be"):
        lab(np.zeros((2, 32, 32), np.float32), np.zeros((2, 32, 32), bool))
    with pytest.raises(ValueError, match="label_mask"):
        make_labeller(get_gripper("2f"), coarse_grid(), label_mask="rgb")


def test_camera_helper_consistent():
    cam = make_camera(300)
    assert cam.fx == pytest.approx(500.0) and math.isclose(cam.cx, 149.5)


def test_jacquard_span_is_the_1024_to_224_resize():
    """Jacquard's images are 1024 px and GR-ConvNet's training scale is the 224 px resize
    (``observe.TRAIN_SIDE``), so a 64 px patch spans 64 · 1024 / 224 image pixels."""
    from hybgrax.data.patches import default_span
    from hybgrax.observe import TRAIN_SIDE

    assert TRAIN_SIDE == 224
    assert default_span("jacquard") == pytest.approx(64 * 1024 / TRAIN_SIDE, rel=1e-12)
    assert default_span("cornell") == 64.0  # Cornell's 640 × 480 images are used as they are


def test_metric_scale_is_the_median_depth_of_a_5x5_window():
    """The metric rule's depth at a centre (module docstring): the median of the valid
    readings (finite, > 0) in the 5×5 window around its nearest pixel, clipped at the border;
    the image's median valid depth where the window has none; an error where nothing is valid."""
    rng = np.random.default_rng(4)
    depth = rng.uniform(0.5, 0.9, (40, 50)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.3] = np.nan
    depth[rng.random(depth.shape) < 0.1] = 0.0
    depth[10:17, 20:27] = np.nan  # a window with no valid reading around (23, 13)
    cam = make_camera(50)
    rec = ImageRecord("k", np.zeros((40, 50, 3), np.uint8), depth, None, Grasps.empty(), cam)
    centres = np.array([[0.0, 0.0], [49.0, 39.0], [10.4, 20.6], [23.0, 13.0], [2.5, 37.5],
                        [30.0, 5.0]])
    got = patch_scales(rec, centres, ScaleRule("metric", px_per_m=400.0))
    ok = np.isfinite(depth) & (depth > 0)
    for (x, y), s in zip(centres, got):
        c, r = int(round(x)), int(round(y))
        win = depth[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3]
        win = win[np.isfinite(win) & (win > 0)]
        z = np.median(win) if win.size else np.median(depth[ok])
        assert s == pytest.approx(cam.fx / (400.0 * z), rel=1e-6), (x, y)
    none = ImageRecord("k", rec.rgb, np.full((40, 50), np.nan, np.float32), None,
                       Grasps.empty(), cam)
    with pytest.raises(ValueError, match="^k: no valid depth to set the patch scale$"):
        patch_scales(none, centres[:1], ScaleRule("metric", px_per_m=400.0))
    np.testing.assert_array_equal(patch_scales(rec, centres, ScaleRule("span", span=96.0),
                                               size=32), np.full(6, 3.0))


@pytest.mark.parametrize("kw,needle", [
    (dict(kind="metric"), "metric scale rule needs px_per_m > 0, got None"),
    (dict(kind="metric", px_per_m=-2.0), "metric scale rule needs px_per_m > 0, got -2.0"),
    (dict(kind="span"), "span scale rule needs span > 0 image px, got None"),
    (dict(kind="span", span=0.0), "span scale rule needs span > 0 image px, got 0.0"),
    (dict(kind="pixels", span=3.0), "scale rule must be 'metric' or 'span', got 'pixels'"),
])
def test_scale_rule_checks(kw, needle):
    with pytest.raises(ValueError, match=f"^{needle}$"):
        ScaleRule(**kw)
    ScaleRule("metric", px_per_m=1.0)  # the smallest valid ones construct
    ScaleRule("span", span=1e-3)


def _coded_record(h=40, w=50, mask=True):
    """An image whose pixels encode their own coordinates (depth = col + 1000·row)."""
    rows, cols = np.mgrid[0:h, 0:w]
    depth = (cols + 1000.0 * rows).astype(np.float32)
    rgb = np.stack([cols * 5 % 256, rows * 5 % 256, (cols + rows) % 256], -1).astype(np.uint8)
    return ImageRecord("k", rgb, depth, (cols % 3 == 0) if mask else None, Grasps.empty())


def test_crop_at_the_border_and_when_enlarging():
    """Boxes that cross one border only (rows or columns) repeat the edge pixels; a box smaller
    than the patch is enlarged bilinearly (area-averaged only when shrinking), its depth and
    mask by nearest pixel: patch pixel j samples box pixel ⌊(j + ½)·n/S⌋."""
    rec = _coded_record()
    size = 8
    # (25, 1): rows 1−4 … 1+3 cross the top border only; (48, 20): columns the right only.
    # scale 0.5: a 4 px box enlarged to 8.
    # scale 1.5: a 12 px box shrunk to 8 (area-averaged; bilinear would differ at 1.5×).
    centres = np.array([[25.0, 1.0], [48.0, 20.0], [20.0, 20.0], [30.0, 25.0]])
    out = crop_patches(rec, centres, np.array([1.0, 1.0, 0.5, 1.5]), size=size)
    h, w = rec.depth.shape
    for k, ((x, y), n) in enumerate(zip(centres, (8, 8, 4, 12))):
        r0, c0 = int(np.floor(y - (n - 1) / 2 + 0.5)), int(np.floor(x - (n - 1) / 2 + 0.5))
        rows = np.clip(np.arange(r0, r0 + n), 0, h - 1)
        cols = np.clip(np.arange(c0, c0 + n), 0, w - 1)
        pick = ((np.arange(size) + 0.5) * n / size).astype(int)
        np.testing.assert_array_equal(out["depth"][k], rec.depth[np.ix_(rows[pick], cols[pick])])
        np.testing.assert_array_equal(out["mask_gt"][k], rec.mask[np.ix_(rows[pick], cols[pick])])
        box = rec.rgb[np.ix_(rows, cols)]
        how = cv2.INTER_AREA if n >= size else cv2.INTER_LINEAR
        np.testing.assert_array_equal(out["rgb"][k], cv2.resize(box, (size, size),
                                                                interpolation=how))
    assert out["rgb"].dtype == np.uint8 and out["depth"].dtype == np.float32
    assert out["mask_gt"].dtype == bool
    assert "mask_gt" not in crop_patches(_coded_record(mask=False), centres[:1], np.ones(1), 8)
    # a 1-pixel box: every patch pixel is that pixel
    one = crop_patches(rec, np.array([[7.0, 9.0]]), np.array([0.01]), size=4)
    assert (one["depth"][0] == 7 + 9000).all()
    assert crop_patches(rec, centres[:1], np.ones(1))["depth"].shape == (1, 64, 64)  # default S
    area = cv2.resize(rec.rgb[19:31, 24:36], (8, 8), interpolation=cv2.INTER_AREA)
    assert not np.array_equal(area, cv2.resize(rec.rgb[19:31, 24:36], (8, 8)))  # they differ


def test_box_indices_unclipped_run_off_the_image():
    """``clip=False`` (the pipeline's jitted cropper masks what falls off the image itself)."""
    np.testing.assert_array_equal(box_indices(1.0, 6, 10, clip=False), np.arange(-1, 5))
    np.testing.assert_array_equal(box_indices(1.0, 6, 10), [0, 0, 1, 2, 3, 4])
    np.testing.assert_array_equal(box_indices(9.0, 4, 10, clip=False), [8, 9, 10, 11])


def test_extract_patches_fields_at_another_patch_size():
    rec = _coded_record()
    g = Grasps.from_array([[10, 12, 0.3, 20, 5], [10, 12, -0.4, 30, 5], [30.4, 20.6, 1.0, 8, 4]])
    rec = ImageRecord("k", rec.rgb, rec.depth, rec.mask, g, None)
    out = extract_patches(rec, ScaleRule("span", span=64.0), size=32)
    assert out["rgb"].shape == (2, 32, 32, 3) and out["depth"].shape == (2, 32, 32)
    np.testing.assert_array_equal(out["centre"], np.float32([[10, 12], [30.4, 20.6]]))
    np.testing.assert_array_equal(out["scale"], np.float32([2.0, 2.0]))
    np.testing.assert_array_equal(out["pm_theta"], np.float32([0.3, 1.0]))  # the first line's
    np.testing.assert_array_equal(out["pm_width"], np.float32([10.0, 4.0]))  # opening / scale
    np.testing.assert_array_equal(out["n_parallel"], [2, 1])
    for k, v in (("centre", np.float32), ("scale", np.float32), ("pm_theta", np.float32),
                 ("pm_width", np.float32), ("n_parallel", np.int32)):
        assert out[k].dtype == v, k


def test_grasp_centres_of_none_and_of_one():
    c, first, counts = grasp_centres(Grasps.empty())
    assert c.shape == (0, 2) and first.shape == counts.shape == (0,)
    assert first.dtype == counts.dtype == np.int64
    c, first, counts = grasp_centres(Grasps.from_array([[3.0004, 4, 0.1, 9, 1]]))
    np.testing.assert_array_equal(c, [[3.0004, 4]])
    assert first.tolist() == [0] and counts.tolist() == [1]
    assert first.dtype == counts.dtype == np.int64
    # centres equal to 3 decimals are one; the default rounding is 3 decimals
    c, _, counts = grasp_centres(Grasps.from_array([[3.0004, 4, 0.1, 9, 1], [3.0001, 4, 1, 9, 1],
                                                    [3.002, 4, 1, 9, 1]]))
    assert counts.tolist() == [2, 1]


def test_depth_patches_are_cut_from_the_levelled_image():
    """A camera tilted as Jacquard's (the table receding 14 cm over the image) gives the same
    depth patches as a level one, as the pipeline's crop does (``HybGrasp.crop``); cut from
    the depth as measured (``level=False``) they carry a ramp of centimetres."""
    rec = _record(size=256)
    rows = np.arange(256, dtype=np.float32)[:, None]
    ramp = 0.14 * (0.5 - rows / 255) * np.ones((1, 256), np.float32)  # top rows farther
    tilted = ImageRecord(rec.key, rec.rgb, rec.depth + ramp, rec.mask, rec.grasps, rec.camera)
    rule = ScaleRule("span", span=64.0)  # the same boxes: the metric rule reads the depth
    flat, got = extract_patches(rec, rule), extract_patches(tilted, rule)
    np.testing.assert_allclose(got["depth"], flat["depth"], atol=5e-4)
    raw = extract_patches(tilted, rule, level=False)["depth"]
    assert np.abs(raw - flat["depth"]).max() > 0.01
    np.testing.assert_array_equal(raw, crop_patches(tilted, got["centre"], got["scale"])["depth"])
