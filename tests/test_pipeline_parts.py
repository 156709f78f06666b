"""The HybGrasp pipeline's parts: GR-ConvNet's post-processing, the croppers, the local
table, the CLI, real Jacquard files, the points, tightening and widening (the chained
stages, variants and batching are in ``test_pipeline.py``)."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybgrax.data.jacquard import Grasps
from hybgrax.data.patches import ImageRecord, crop_patches
from hybgrax.grippers import get_gripper
from hybgrax.images import read_image, read_mask, sample_scene_paths
from hybgrax.models.grconvnet import GraspPeaks, postprocess
from hybgrax.pipeline import HybGrasp, crop_patch_jax
from hybgrax.points import centroid_point, object_points

from strict_json import last_json
from pipeline_fixtures import hybgrasp, near_object, scene  # noqa: F401 (fixtures)


def test_postprocess_excludes_border_peaks():
    q = np.zeros((32, 32), np.float32)
    q[1, 16], q[16, 16] = 5.0, 1.0  # a strong peak 1 px from the border, a weak one inside
    maps = {"quality": q, "cos": np.ones_like(q), "sin": np.zeros_like(q),
            "width": np.zeros_like(q)}
    inside = postprocess(maps, n=2, min_distance=3, threshold=0.01, sigmas=(0.5, 0.5, 0.5))
    kept = postprocess(maps, n=2, min_distance=3, threshold=0.01, sigmas=(0.5, 0.5, 0.5),
                       exclude_border=0)
    assert (float(inside.y[0]), float(inside.x[0])) == (16.0, 16.0)
    assert not bool(inside.valid[1])
    assert (float(kept.y[0]), float(kept.x[0])) == (1.0, 16.0)


@pytest.mark.parametrize("scale", [1.0, 1.5, 0.75])
def test_pipeline_cropper_matches_the_label_cropper(scale):
    rng = np.random.default_rng(3)
    h, w = 50, 70
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    depth = rng.random((h, w)).astype(np.float32)
    rec = ImageRecord("k", rgb, depth, None, Grasps.empty())
    centres = np.array([[10.0, 7.0], [35.5, 24.5], [68.0, 49.0], [0.0, 0.0]])
    ref = crop_patches(rec, centres, np.full(4, scale), size=16)
    for k, (x, y) in enumerate(centres):
        d = np.asarray(jax.jit(crop_patch_jax, static_argnums=(3, 4))(depth, x, y, scale, 16))
        np.testing.assert_array_equal(d, ref["depth"][k])
        if scale == 1.0:
            np.testing.assert_array_equal(np.asarray(crop_patch_jax(rgb, x, y, 1.0, 16)),
                                          ref["rgb"][k])


def test_window_crop_is_the_patch_crop_with_the_outside_left_out():
    from hybgrax.observe import crop_window_jax

    rng = np.random.default_rng(4)
    depth = rng.random((50, 70)).astype(np.float32)
    for x, y in [(10.0, 7.0), (35.5, 24.5), (68.0, 49.0)]:
        for f in (2, 3):
            win = np.asarray(crop_window_jax(depth, x, y, 1.0, 16 * f))
            lo = (f - 1) * 16 // 2
            np.testing.assert_array_equal(win[lo:lo + 16, lo:lo + 16][np.isfinite(
                win[lo:lo + 16, lo:lo + 16])], np.asarray(crop_patch_jax(depth, x, y, 1.0, 16))[
                np.isfinite(win[lo:lo + 16, lo:lo + 16])])
            # a pixel is NaN exactly when its box index falls outside the image (box_indices)
            n = 16 * f
            r = np.floor(y - (n - 1) / 2 + 0.5) + np.arange(n)
            c = np.floor(x - (n - 1) / 2 + 0.5) + np.arange(n)
            inside = ((r >= 0) & (r < 50))[:, None] & ((c >= 0) & (c < 70))[None, :]
            np.testing.assert_array_equal(np.isfinite(win), inside)


def _bowl_scene(side=224, r_out=50.0, r_floor=35.0, floor_m=0.005, rim_m=0.06, table=0.8):
    """A top-down depth image of a bowl (metres): a flat floor ``floor_m`` above the table
    inside ``r_floor`` px, a wall rising linearly to ``rim_m`` at ``r_out``."""
    yy, xx = np.mgrid[:side, :side].astype(np.float32)
    r = np.hypot(xx - side / 2, yy - side / 2)
    h = np.where(r <= r_floor, floor_m, 0.0)
    wall = (r > r_floor) & (r <= r_out)
    h = np.where(wall, floor_m + (rim_m - floor_m) * (r - r_floor) / (r_out - r_floor), h)
    return (table - h).astype(np.float32)


def test_local_table_keeps_a_bowl_floor_that_fills_the_patch_an_obstacle(hybgrasp):
    """A bowl wider than the patch: the patch's own plane is fitted on the floor, 5 mm above
    the table, and the floor reads as free (the collisions on bowls); the plane fitted on a
    window two patches wide sees the table around the bowl, and the floor, which fingers
    lowered to 3 mm above the table hit, stays an obstacle."""
    depth = _bowl_scene()
    x = y = 112.0
    patch = np.asarray(crop_patch_jax(depth, x, y, 1.0, 64))
    floor = np.hypot(*np.mgrid[-31.5:32.5, -31.5:32.5]) <= 30  # inside the floor's 35 px
    own = np.asarray(hybgrasp.configured(margin_px=0).observe(patch[None]))[0]
    assert not own[floor].any()  # the patch's plane: the floor is free
    m = hybgrasp.configured(table="local", margin_px=0)
    table, noise = m.local_table(depth, x, y)
    np.testing.assert_allclose(np.asarray(table), 0.8, atol=1e-4)  # the true table under it
    assert float(noise) < 1e-4  # rendered depth: no noise (the patch's own band says 7 mm)
    local = np.asarray(m.observe(patch[None], (table[None], noise[None])))[0]
    assert local[floor].all()
    with pytest.raises(ValueError, match="table_window"):
        hybgrasp.configured(table="local", table_window=0)


def test_cli_predict_runs_the_pipeline(capsys, tmp_path):
    from hybgrax.cli import main

    out = tmp_path / "ov.png"
    assert main(["predict", "--gripper", "2f", "--variant", "rule", "--k", "2", "--json",
                 "--out", str(out)]) == 0
    res = last_json(capsys.readouterr().out)
    assert res["variant"] == "rule" and res["gripper"] == "2f" and 1 <= len(res["grasps"]) <= 2
    assert res["grasps"][0]["x"] == res["x"] and out.is_file()
    cv2.imwrite(str(tmp_path / "flat.png"), np.full((224, 224, 3), 128, np.uint8))
    np.save(tmp_path / "flat.npy", np.full((224, 224), 0.8, np.float32))
    np.save(tmp_path / "mm.npy", np.full((224, 224), 800, np.uint16))
    rc = main(["predict", "--gripper", "2f", "--variant", "rule", "--k", "2", "--rgb",
               str(tmp_path / "flat.png"), "--depth", str(tmp_path / "flat.npy"), "--json"])
    res = last_json(capsys.readouterr().out)
    assert rc == 3 and res["grasps"] == []  # an empty table: "no grasp found", exit code 3
    assert main(["predict", "--gripper", "2f", "--rgb", str(tmp_path / "flat.png"), "--depth",
                 str(tmp_path / "mm.npy")]) == 2
    assert "float metres" in capsys.readouterr().err


def test_predicts_printed_pose_is_the_best_q_on_the_mask_at_its_point(capsys):
    """``predict --variant rule`` prints θ in degrees and the width in gripper pixels: that
    pose, scored independently on the observed mask cropped at the printed point, has the
    exhaustive grid's best feasible Q (a sign or unit slip in the printout would not: the
    mirrored angle scores 0.13 lower on the sample scene)."""
    import math

    from hybgrax.cli import main
    from hybgrax.observe import crop_patch_jax, prepare_image
    from hybgrax.pipeline import HybGrasp
    from hybgrax.quality import score_bank, score_pose

    assert main(["predict", "--gripper", "2f", "--variant", "rule", "--k", "2", "--json"]) == 0
    res = last_json(capsys.readouterr().out)
    r, d, _ = sample_scene_paths()
    rgb = cv2.cvtColor(read_image(r, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    depth = read_image(d).astype(np.float32)
    m = HybGrasp.shipped("2f", "rule", k=2)
    assert depth.shape == (224, 224)  # the training scale: input pixels are patch pixels
    _, dep = prepare_image(rgb, depth, m.working_shape(depth.shape))
    mask = m.observe(crop_patch_jax(dep, res["x"], res["y"], 1.0, 64)[None])[0]
    printed = score_pose(mask, m.spec, math.radians(res["theta_deg"]), res["width_px"],
                         m.q_params)
    terms = score_bank(mask, m.bank, m.q_params)
    best = float(np.max(np.where(np.asarray(terms.feasible), np.asarray(terms.q), -np.inf)))
    assert bool(printed.feasible) and float(printed.q) == pytest.approx(best, abs=1e-3)


JACQUARD = __import__("pathlib").Path(__file__).resolve().parents[2] / "shared" / "data" / \
    "jacquard-samples"


@pytest.mark.skipif(not JACQUARD.is_dir(), reason="../shared/data/jacquard-samples is absent "
                                                  "(the official samples are not ours to ship)")
def test_real_jacquard_images_with_stereo_holes_give_a_grasp_on_the_object(hybgrasp):
    """Official 1024 px Jacquard samples, stereo depth with its −1 holes, brought to 224 px:
    every grasp returned has its centre on the object (its mask), and most images get one;
    the rest are "no grasp found" (GR-ConvNet's points there have no object in view)."""
    found = 0
    paths = sorted(JACQUARD.glob("*/*_RGB.png"))
    for rgb_path in paths:
        stem = str(rgb_path)[:-len("_RGB.png")]
        rgb = cv2.cvtColor(read_image(rgb_path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        depth = read_image(stem + "_stereo_depth.tiff").astype(np.float32)
        assert (depth < 0).any()  # the holes this checks
        grasps = hybgrasp(rgb, depth).to_list()
        if grasps:
            found += 1
            assert near_object(read_mask(stem + "_mask.png"), grasps[0]["x"], grasps[0]["y"],
                                tol=5.0), (rgb_path.name, grasps[0])
            assert np.isfinite([grasps[0]["width"], grasps[0]["theta_deg"]]).all()
    assert len(paths) == 8 and found >= 6, found  # 7 of 8 when written


def test_depth_cleaning_removes_stereo_artefacts_and_keeps_objects():
    """prepare_image: a blob 0.8 m above the table and an isolated spike become table, a real
    5 cm box is kept exactly, holes are filled (NumPy expectations by hand)."""
    from hybgrax.observe import prepare_image

    depth = np.full((64, 64), 1.5, np.float32)
    depth[20:30, 20:30] = 1.45  # a 5 cm box
    depth[0:6, 0:8] = 0.7  # a stereo blob 80 cm "above" the table at the border
    depth[50, 50] = 1.40  # one spike
    depth[40:44, 5:9] = -1.0  # Jacquard's holes
    rgb = np.zeros((64, 64, 3), np.uint8)
    _, d = prepare_image(rgb, depth, (64, 64))
    d = np.asarray(d)
    np.testing.assert_array_equal(d[20:30, 20:30], np.float32(1.45))  # untouched
    assert np.allclose(d[0:6, 0:8], 1.5) and d[50, 50] == pytest.approx(1.5)
    assert np.allclose(d[40:44, 5:9], 1.5) and np.isfinite(d).all()


def test_object_points_are_object_pixels_on_the_grid_best_quality_first(hybgrasp):
    """The fallback points: every one on the object and on the stride grid, by quality, the
    rest invalid; a reference by brute force in NumPy."""
    m = hybgrasp.configured(extra_points=6, extra_stride=4)
    rng = np.random.default_rng(0)
    q = rng.random((40, 48)).astype(np.float32)
    maps = dict(quality=q, cos=np.ones_like(q), sin=np.zeros_like(q),
                width=np.full_like(q, 0.1))
    obj = np.zeros((40, 48), bool)
    obj[10:16, 20:31] = True
    obj[35:40, 43:48] = True  # at the border: its grid point (37, 45) is excluded
    q[35:40, 43:48] = 2.0  # though its quality is the best
    p = jax.tree.map(np.asarray, object_points(maps, obj, m.extra_points, m.extra_stride,
                                               m.min_distance))
    b = m.min_distance
    cand = [(q[y, x], x, y) for y in range(b, 40 - b, 4) for x in range(b, 48 - b, 4)
            if obj[y, x]]
    want = sorted(cand, reverse=True)
    assert len(want) == 3 and p.valid.tolist() == [True] * 3 + [False] * 3
    assert [(x, y) for _, x, y in want] == list(zip(p.x[:3].astype(int), p.y[:3].astype(int)))
    np.testing.assert_allclose(p.width[:3], 15.0, rtol=1e-6)  # 0.1 × WIDTH_SCALE
    none = jax.tree.map(np.asarray, object_points(maps, np.zeros_like(obj), 6, 4,
                                                  m.min_distance))
    assert not none.valid.any()


def test_extra_points_keep_k_ranked_grasps(scene, hybgrasp):
    rgb, depth, _ = scene
    out = hybgrasp(rgb, depth)
    assert out.x.shape == (hybgrasp.k,)
    _, ms = hybgrasp.timed(rgb, depth)
    assert 1 <= ms["points_evaluated"] <= hybgrasp.k + hybgrasp.extra_points
    with pytest.raises(ValueError, match="extra_points"):
        hybgrasp.configured(extra_points=-1)
    with pytest.raises(ValueError, match="obstacles"):
        hybgrasp.configured(obstacles="walls")


def test_centroid_point_is_the_middle_of_the_object_under_the_first_peak(hybgrasp):
    from hybgrax.models.grconvnet import GraspPeaks

    q = np.zeros((60, 80), np.float32)
    maps = dict(quality=q, cos=np.zeros_like(q), sin=np.ones_like(q), width=np.full_like(q, 0.2))
    obj = np.zeros((60, 80), bool)
    obj[20:31, 10:41] = True  # centroid (25, 25)
    obj[0:5, 75:80] = True  # another object, outside a 40 px window around the peak
    peaks = GraspPeaks(*(np.array(v, np.float32) for v in ([27.0, 60.0], [21.0, 40.0],
                                                           [0.0, 0.0], [30.0, 30.0],
                                                           [15.0, 15.0], [0.9, 0.5])),
                       valid=np.array([True, True]))
    p = jax.tree.map(np.asarray, centroid_point(maps, obj, peaks, window=40))
    assert (p.x[0], p.y[0]) == (25.0, 25.0) and bool(p.valid[0])  # the far object is outside
    assert p.quality[0] == np.float32(0.9) and p.width[0] == pytest.approx(30.0)
    assert p.theta[0] == pytest.approx(np.pi / 4)  # 0.5 · atan2(sin 2θ = 1, cos 2θ = 0)
    empty = centroid_point(maps, np.zeros_like(obj), peaks, hybgrasp.centre_window)
    assert not bool(np.asarray(empty.valid)[0])


def test_snap_moves_a_point_onto_the_nearest_object_pixel():
    """A ladder's centroid lies in the gap between its rungs, and GR-ConvNet's peaks sit a pixel
    beside its thin rails (the shared real samples): ``snap_to_object`` moves each point to
    the nearest object pixel (a brute-force NumPy search here) and reads GR-ConvNet's angle
    and width there; a point on the object keeps its own values; with no object, invalid."""
    from hybgrax.models.grconvnet import GraspPeaks
    from hybgrax.points import snap_to_object

    rs = np.random.RandomState(3)
    h, w = 40, 50
    maps = dict(quality=rs.rand(h, w).astype(np.float32),
                cos=rs.randn(h, w).astype(np.float32), sin=rs.randn(h, w).astype(np.float32),
                width=rs.rand(h, w).astype(np.float32))
    obj = np.zeros((h, w), bool)
    obj[5:35, 10:12] = obj[5:35, 30:32] = True  # two rails
    obj[12:14, 10:32] = True  # a rung
    xs, ys = np.array([21.0, 10.0, 40.3]), np.array([25.0, 20.0, 2.6])  # gap, rail, outside
    pts = GraspPeaks(x=xs.astype(np.float32), y=ys.astype(np.float32),
                     theta=np.full(3, 0.3, np.float32), width=np.full(3, 17.0, np.float32),
                     height=np.full(3, 8.5, np.float32),
                     quality=np.array([0.9, 0.8, 0.7], np.float32), valid=np.ones(3, bool))
    s = jax.tree.map(np.asarray, snap_to_object(maps, obj, pts))
    oy, ox = np.nonzero(obj)
    for i in range(3):
        d2 = (ox - xs[i]) ** 2 + (oy - ys[i]) ** 2
        j = np.argmin(d2)  # np.nonzero is row-major, as the tie rule
        assert (s.x[i], s.y[i]) == (ox[j], oy[j])
        assert s.quality[i] == pts.quality[i] and s.valid[i]
        if d2[j] == 0:  # already on the object: unchanged
            assert s.theta[i] == np.float32(0.3) and s.width[i] == np.float32(17.0)
        else:
            assert s.theta[i] == pytest.approx(0.5 * np.arctan2(maps["sin"][oy[j], ox[j]],
                                                                maps["cos"][oy[j], ox[j]]))
            assert s.width[i] == pytest.approx(maps["width"][oy[j], ox[j]] * 150.0, rel=1e-6)
    assert (s.x[0], s.y[0]) == (30.0, 25.0)  # the gap's point went to the nearer rail
    none = jax.tree.map(np.asarray, snap_to_object(maps, np.zeros_like(obj), pts))
    assert not none.valid.any()


def test_snap_inward_prefers_the_objects_interior_within_its_slack():
    """``snap_to_object(..., inward=r)``: the nearest pixel of the object's 3 × 3 erosion
    (``interior``, a NumPy erosion here) where it is at most r px farther than the nearest
    object pixel, else the nearest object pixel; r = 0 is the plain snap. A point on the
    object does not move."""
    from hybgrax.models.grconvnet import GraspPeaks
    from hybgrax.points import interior, snap_to_object

    h, w = 30, 40
    maps = dict(quality=np.ones((h, w), np.float32), cos=np.ones((h, w), np.float32),
                sin=np.zeros((h, w), np.float32), width=np.ones((h, w), np.float32))
    obj = np.zeros((h, w), bool)
    obj[4:26, 20:25] = True  # a 5 px bar
    obj[2:28, 5:7] = True  # a 2 px rail, no interior
    pad = np.pad(obj, 1)
    ref = np.logical_and.reduce([pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                                 for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    np.testing.assert_array_equal(np.asarray(interior(obj)), ref)
    xs, ys = np.array([15.0, 12.0, 22.0]), np.array([15.0, 15.0, 10.0])  # left of the bar,
    pts = GraspPeaks(x=xs.astype(np.float32), y=ys.astype(np.float32),  # near the rail, on
                     theta=np.zeros(3, np.float32), width=np.ones(3, np.float32),
                     height=np.ones(3, np.float32), quality=np.ones(3, np.float32),
                     valid=np.ones(3, bool))
    iy, ix = np.nonzero(ref)
    oy, ox = np.nonzero(obj)
    for r in (0.0, 0.5, 2.0):
        s = jax.tree.map(np.asarray, snap_to_object(maps, obj, pts, inward=r))
        for i in range(3):
            do, di = np.hypot(ox - xs[i], oy - ys[i]), np.hypot(ix - xs[i], iy - ys[i])
            if do.min() == 0:
                want = (xs[i], ys[i])
            elif di.min() <= do.min() + r:
                want = (ix[np.argmin(di)], iy[np.argmin(di)])
            else:
                want = (ox[np.argmin(do)], oy[np.argmin(do)])
            assert (s.x[i], s.y[i]) == want, (r, i)
    s0, s2 = (jax.tree.map(np.asarray, snap_to_object(maps, obj, pts, inward=r)) for r in (0, 2))
    assert (s0.x[0], s2.x[0]) == (20.0, 21.0)  # the bar's edge, then one pixel in
    assert (s0.x[1], s2.x[1]) == (6.0, 6.0)  # the rail has no interior: its edge both times


def test_points_on_bare_table_are_not_tried_their_snapped_copies_are(hybgrasp):
    """A ladder (two rails, three rungs) whose object-pixel centroid lies in a gap, and a
    GR-ConvNet peak a pixel beside a rail: with ``bare`` (where the camera sees the table)
    neither is a valid point, while their copies snapped onto the rails are, after every
    other point; without it the gap's centroid is the first point tried."""
    from hybgrax.points import grasp_points

    h, w = 60, 60
    obj = np.zeros((h, w), bool)
    obj[8:52, 20:22] = obj[8:52, 38:40] = True  # rails
    for r in (8, 22, 50):
        obj[r:r + 2, 20:40] = True  # rungs
    rows, cols = np.indices((h, w))
    blob = lambda x, y: np.exp(-((cols - x) ** 2 + (rows - y) ** 2) / 18.0)  # noqa: E731
    # a peak beside the left rail, in a gap, and a lower one on the right rail
    q = np.maximum(blob(23, 18), 0.8 * blob(38, 40)).astype(np.float32)
    maps = dict(quality=q, cos=np.ones_like(q), sin=np.zeros_like(q), width=np.full_like(q, 0.1))
    kw = dict(k=2, min_distance=3, threshold=0.2, point_order="quality", centre_tolerance=12.0,
              centre_window=96, centroid_first=True, extra_points=0, extra_stride=6,
              patch_half=32.0, snap=True)
    plain = jax.tree.map(np.asarray, grasp_points(maps, obj, **kw))
    skip = jax.tree.map(np.asarray, grasp_points(maps, obj, bare=~obj, **kw))
    ys, xs = np.nonzero(obj)
    gap = (round(xs.mean()), round(ys.mean()))
    assert not obj[gap[1], gap[0]]  # the test's premise: the centroid is in a gap
    first = (int(plain.x[0]), int(plain.y[0]))
    assert first == gap and plain.valid[0]
    tried = [(int(x), int(y)) for x, y, v in zip(skip.x, skip.y, skip.valid) if v]
    assert tried and all(obj[y, x] for x, y in tried)  # every point tried is on the ladder
    assert (38, 40) in tried  # the peak on the rail stays
    on = [(int(x), int(y)) for x, y, v in zip(plain.x, plain.y, plain.valid) if v]
    assert len(tried) == len(on) - 2  # exactly the two bare points were dropped
    assert tried[0] == (38, 40)  # the on-object peak is now tried first, copies after
    # bare_centroid="snap": the gap centroid's copy, on the nearest object pixel (NumPy
    # search), takes the centroid's place, first; the peak beside the rail is still dropped
    snap = jax.tree.map(np.asarray, grasp_points(maps, obj, bare=~obj, bare_centroid="snap",
                                                 **kw))
    d2 = (xs - gap[0]) ** 2 + (ys - gap[1]) ** 2
    near = (int(xs[np.argmin(d2)]), int(ys[np.argmin(d2)]))
    tried_snap = [(int(x), int(y)) for x, y, v in zip(snap.x, snap.y, snap.valid) if v]
    assert tried_snap[0] == near and tried_snap[1] == (38, 40)
    assert len(tried_snap) == len(tried) and tried_snap.count(near) == 1  # moved, not copied


def test_point_orders_follow_quality_then_distance_from_the_objects_middle():
    """Three GR-ConvNet peaks on one square object: ``"quality"`` tries them by quality;
    ``"centre"`` the one within ``centre_tolerance`` of the object's middle first, then the
    far ones by quality; ``"nearest"`` the far ones by their distance instead. Orders from
    a NumPy reference over the peaks returned (their quality, their distance to the mean of
    the object's pixels)."""
    from hybgrax.points import grasp_points

    h = w = 64
    obj = np.zeros((h, w), bool)
    obj[10:50, 10:50] = True  # centroid (29.5, 29.5)
    rows, cols = np.indices((h, w))
    blob = lambda x, y: np.exp(-((cols - x) ** 2 + (rows - y) ** 2) / 8.0)  # noqa: E731
    # near and weakest; far (18.5 px) and best; mid-far (14.8 px) and in between
    q = np.maximum.reduce([0.5 * blob(30, 31), blob(48, 30), 0.8 * blob(40, 40)])
    q = q.astype(np.float32)
    maps = dict(quality=q, cos=np.ones_like(q), sin=np.zeros_like(q), width=np.full_like(q, 0.1))
    kw = dict(k=3, min_distance=3, threshold=0.2, centre_tolerance=5.0, centre_window=200,
              centroid_first=False, extra_points=0, extra_stride=6, patch_half=32.0)
    ys, xs = np.nonzero(obj)
    for order in ("quality", "centre", "nearest"):
        p = jax.tree.map(np.asarray, grasp_points(maps, obj, point_order=order, **kw))
        assert p.valid.sum() == 3
        dist = np.hypot(p.x - xs.mean(), p.y - ys.mean())
        far = dist > kw["centre_tolerance"]
        assert far.sum() == 2
        key = {"quality": [(-qv,) for qv in p.quality],
               "centre": [(f, -qv) for f, qv in zip(far, p.quality)],
               "nearest": [(f, d if f else 0.0, -qv) for f, d, qv in zip(far, dist, p.quality)]}
        assert sorted(range(3), key=lambda i: key[order][i]) == [0, 1, 2], order
    firsts = {o: tuple(np.asarray(grasp_points(maps, obj, point_order=o, **kw).x))
              for o in ("quality", "centre", "nearest")}
    assert len(set(firsts.values())) == 3  # the three orders differ on this image


def test_gadanext_patches_are_cut_from_the_levelled_depth(scene, hybgrasp):
    """A tilted camera's table recedes across a patch (Jacquard: 14.2 cm over the image, ~4 cm
    over a 64 px patch); GAdaNext, trained on level tables, gets its patches from the depth with
    the table's plane levelled out, as GR-ConvNet does: the sample scene with a 12 cm ramp
    added gives the patches of its levelled depth (NumPy plane reference), and on the flat
    original the levelling leaves the patches within float rounding."""
    import jax.numpy as jnp

    from hybgrax.depth import level_table
    from hybgrax.observe import prepare_image

    rgb, depth, _ = scene
    h, w = depth.shape
    ramp = np.linspace(0.0, 0.12, h, dtype=np.float32)[:, None] * np.ones((1, w), np.float32)
    # jitted: run op by op, the first localize call took 52 s of compiling single ops (jit: 17)
    localize, crop = jax.jit(hybgrasp.localize), jax.jit(hybgrasp.crop)
    for tilt in (0.0, 1.0):
        d = depth + tilt * ramp
        rgb_t, d_t = prepare_image(rgb, d, hybgrasp.working_shape(rgb.shape))
        pts = localize(rgb_t, d_t)
        _, pdep, _ = crop(rgb_t, d_t, pts)
        want = level_table(d_t, min_height=hybgrasp.min_height)
        cut = [crop_patch_jax(want, pts.x[i], pts.y[i], hybgrasp.patch_scale,
                              hybgrasp.gadanext_config.size) for i in range(2)]
        np.testing.assert_allclose(np.asarray(pdep[:2]), np.stack(cut), atol=2e-4)
        table = np.asarray(pdep[0])[np.asarray(pdep[0]) >= np.percentile(pdep[0], 60)]
        assert np.ptp(table) < 0.01  # level under the object, whatever the tilt
        if tilt == 0.0:
            raw = np.stack([crop_patch_jax(jnp.asarray(d_t), pts.x[i], pts.y[i],
                                           hybgrasp.patch_scale, hybgrasp.gadanext_config.size)
                            for i in range(2)])
            np.testing.assert_allclose(np.asarray(pdep[:2]), raw, atol=1e-4)


def test_grasps_map_back_to_the_input_through_pixel_centres(hybgrasp):
    """``prepare_image`` resizes with pixel centres (input u = (u' + ½) / s − ½); the answer is
    mapped back the same way, per axis: at half scale, training pixel 10 is the centre of
    input pixels 20 and 21, i.e. 20.5 (it was 20: 1.8 px off at Jacquard's 1024 → 224)."""
    from hybgrax.models.grconvnet import GraspPeaks

    one = lambda v, dt=np.float32: np.array([v], dt)  # noqa: E731
    pts = GraspPeaks(x=one(10.0), y=one(7.0), theta=one(0.0), width=one(20.0),
                     height=one(10.0), quality=one(0.5), valid=one(True, bool))
    m = hybgrasp.configured(k=1)
    g = m.choose(pts, one(0.25), one(12.0), one(0.5), one(True, bool), one(True, bool),
                 (0.25, 0.5))
    assert float(g.x[0]) == pytest.approx(20.5) and float(g.y[0]) == pytest.approx(29.5)
    assert float(g.width[0]) == pytest.approx(12.0 * m.patch_scale / 0.5)


def test_point_box_sums_equal_the_per_pixel_sums():
    """``patch_has_object`` and ``object_centroids`` use summed-area tables; here against the
    per-pixel definitions, on random masks, with points off the image and between pixels."""
    from hybgrax.models.grconvnet import GraspPeaks
    from hybgrax.points import object_centroids, patch_has_object

    rs = np.random.RandomState(0)
    has_fn = jax.jit(patch_has_object, static_argnums=2)
    cent_fn = jax.jit(object_centroids, static_argnums=2)
    for t in range(6):
        h, w = (40, 70) if t % 3 else (90, 31)
        obj = rs.rand(h, w) < rs.rand() * 0.3
        x = rs.randint(-40, w + 40, 12).astype(np.float32)
        y = rs.randint(-40, h + 40, 12).astype(np.float32)
        if t % 2:
            x += rs.rand(12).astype(np.float32)
            y += rs.rand(12).astype(np.float32)
        pts = GraspPeaks(x=x, y=y, theta=x, width=x, height=x, quality=x,
                         valid=np.ones(12, bool))
        r, c = np.indices(obj.shape).astype(np.float32)
        half, window = (32.0, 96.0) if t < 3 else (7.5, 21.0)
        has = np.asarray(has_fn(obj, pts, half))
        cx, cy, n = map(np.asarray, cent_fn(obj, pts, window))
        for i in range(12):
            assert has[i] == np.any(obj & (np.abs(c - x[i]) < half) & (np.abs(r - y[i]) < half))
            near = obj & (np.abs(c - x[i]) <= window / 2) & (np.abs(r - y[i]) <= window / 2)
            assert n[i] == near.sum()
            den = np.float32(max(near.sum(), 1))
            assert cx[i] == np.sum(np.where(near, c, 0), dtype=np.float32) / den
            assert cy[i] == np.sum(np.where(near, r, 0), dtype=np.float32) / den


def test_tighten_closes_to_the_narrowest_contiguously_feasible_width(hybgrasp):
    """``cascade.tighten`` against a plain loop over widths with ``score_pose``: a bar, a
    second bar beside it (the fingers must not jump across the gap between them) and an
    infeasible pose, which is left as it is."""
    from hybgrax.pipeline.cascade import tighten
    from hybgrax.quality import score_pose

    m = hybgrasp.configured(tighten=True, tighten_slack=1.5)
    spec, size = m.spec, m.gadanext_config.size
    masks = np.zeros((3, size, size), bool)
    c = size // 2
    masks[0, :, c - 2:c + 2] = True  # a 4 px bar through the middle
    masks[1, :, c - 2:c + 2] = True
    masks[1, :, c + 12:c + 15] = True  # and a bar 10 px beside it
    masks[2, :, :] = True  # all object: nothing is feasible
    theta = np.full(3, 0.0, np.float32)  # closing along x, across the bars
    width = np.array([spec.width_max, spec.width_max, 30.0], np.float32)

    one = jax.jit(lambda mask, th, x: score_pose(mask, spec, th, x, m.q_params).feasible)

    def ref(mask, th, w):
        feas = lambda x: bool(one(mask, th, x))  # noqa: E731
        if not feas(w):
            return w
        best = w
        for x in np.arange(w - 1.0, float(spec.width_min) - 1.0, -1.0):
            x = max(float(x), float(spec.width_min))
            if not feas(x):
                break
            best = x
        return min(best + m.tighten_slack, w)

    got = tighten(m, jnp.asarray(masks), jnp.asarray(theta), jnp.asarray(width))
    want = [ref(masks[i], theta[i], width[i]) for i in range(3)]
    np.testing.assert_allclose(np.asarray(got), want, atol=1e-4)
    assert want[0] < width[0] and want[2] == width[2]
    assert want[1] > want[0]  # it stops before the second bar, short of the first's width
    with pytest.raises(ValueError, match="tighten_slack"):
        hybgrasp.configured(tighten_slack=-1.0)


def test_the_pipelines_opening_is_the_narrowest_feasible_one_plus_the_slack(scene, hybgrasp):
    """End to end (``HybGrasp.tighten``, default): on the observed mask at the grasp's point,
    the answer's opening less ``tighten_slack`` is feasible and 1 px narrower is not. Without
    tightening the sample scene's grasp opens 21 px, where 15 px are feasible, so this fails."""
    import math

    from hybgrax.observe import prepare_image
    from hybgrax.quality import score_pose

    rgb, depth, _ = scene
    b = hybgrasp(rgb, depth).to_list()[0]
    _, dep = prepare_image(rgb, depth, hybgrasp.working_shape(depth.shape))
    mask = hybgrasp.observe(crop_patch_jax(dep, b["x"], b["y"], 1.0, 64)[None])[0]

    def feas(w):
        return bool(score_pose(mask, hybgrasp.spec, math.radians(b["theta_deg"]), w,
                               hybgrasp.q_params).feasible)

    tight = b["width_px"] - hybgrasp.tighten_slack
    assert hybgrasp.tighten and feas(b["width_px"]) and feas(tight)
    assert tight - 1.0 < hybgrasp.spec.width_min or not feas(tight - 1.0)


def test_an_enclosing_grasp_is_widened_to_the_masks_clearance_in_numpy(hybgrasp):
    """``rules.enclose_widths`` against a NumPy copy of its rule (``render_pose_np``'s open
    fingers dilated ``CLEARANCE_PX``, over bare table): three 4 cm blocks, a 2f closing
    across each. Fingers that clear the 12 px block by 1 px but not 2 are opened to the
    first width that clears it by 2 (14 → 16 px); a pose already clear keeps its width; a
    pose that no width up to ``enclose_widen`` clears keeps its width, and so does one that
    only a width past ``width_max`` would clear (48 px across a 46 px block, 2f's limit 49)."""
    from hybgrax.numpy_ref import render_pose_np, spec_to_np
    from hybgrax.pipeline.rules import CLEARANCE_PX, enclose_widths

    d = np.full((64, 272), 0.8, np.float32)
    for c0, side in ((26, 12), (90, 12), (149, 20), (210, 46)):  # centres 31.5, 95.5, ...
        d[26:38, c0:c0 + side] -= 0.04
    plane = jnp.full(d.shape, 0.8)
    xs = np.array([31.5, 95.5, 158.5, 232.5])
    pts = GraspPeaks(x=jnp.asarray(xs), y=jnp.full(4, 31.5), theta=jnp.zeros(4),
                     width=jnp.zeros(4), height=jnp.zeros(4), quality=jnp.zeros(4),
                     valid=jnp.ones(4, bool))
    theta, width = np.zeros(4, np.float32), np.array([14.0, 20.0, 14.0, 48.0], np.float32)
    m = hybgrasp.configured(spec=get_gripper("2f"), enclose_widen=4)
    got = np.asarray(jax.jit(enclose_widths)(
        m, jnp.asarray(d), plane, pts, jnp.asarray(theta), jnp.asarray(width)))

    fingers, _, cd = spec_to_np(m.spec)
    up = 0.8 - d

    def clear(x, w):
        box = up[:, int(x - 31.5):int(x + 32.5)]
        open_mask, _ = render_pose_np(fingers, None, cd, 0.0, w, 64, float(CLEARANCE_PX))
        return box[open_mask].max() < m.tip_clearance

    want = []
    for x, w in zip(xs, width):
        ws = [min(w + i, float(m.spec.width_max)) for i in range(5)]
        ok = [clear(x, v) for v in ws]
        want.append(w if ok[0] or not any(ok) else ws[ok.index(True)])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got, [16.0, 20.0, 14.0, 48.0])  # as the docstring says
    # 0 leaves the widths alone; out of range is refused by name
    off = jax.jit(enclose_widths)(m.configured(enclose_widen=0), jnp.asarray(d), plane, pts,
                                  jnp.asarray(theta), jnp.asarray(width))
    np.testing.assert_array_equal(off, width)
    for bad in (5, -1, 1.5):
        with pytest.raises(ValueError, match="enclose_widen"):
            hybgrasp.configured(enclose_widen=bad)
    with pytest.raises(ValueError, match="enclose_margin"):
        hybgrasp.configured(enclose_margin=float("nan"))


def test_pm_opening_offset_moves_the_rectangles_opening_by_metres(hybgrasp):
    """``pm_opening_offset`` (an ablation of the PM baseline, ``cascade.pm_pose``): the
    opening GR-ConvNet's width gives, plus the offset at the gripper's px/m, clipped to its
    range; 0 is the rectangle as it is; out of range or NaN is refused by name."""
    from hybgrax.pipeline.cascade import pm_pose

    pts = GraspPeaks(x=jnp.zeros(3), y=jnp.zeros(3), theta=jnp.array([0.5, -0.5, 7.0]),
                     width=jnp.array([30.0, 12.0, 60.0]), height=jnp.zeros(3),
                     quality=jnp.zeros(3), valid=jnp.ones(3, bool))
    m = hybgrasp.configured(spec=get_gripper("3f-v2"), variant="pm")
    s, ppm = m.patch_scale, float(m.spec.px_per_m)
    lo, hi = float(m.spec.width_min), float(m.spec.width_max)
    th0, w0 = pm_pose(m, pts)
    np.testing.assert_allclose(w0, np.clip(np.array([30.0, 12.0, 60.0]) / s, lo, hi), rtol=1e-6)
    np.testing.assert_allclose(th0, np.mod([0.5, -0.5, 7.0], 2 * np.pi), rtol=1e-6)
    th, w = pm_pose(m.configured(pm_opening_offset=-0.018), pts)
    np.testing.assert_allclose(w, np.clip(np.array([30.0, 12.0, 60.0]) / s - 0.018 * ppm,
                                          lo, hi), rtol=1e-6)
    np.testing.assert_array_equal(th, th0)
    assert float(w[0]) < float(w0[0])
    for bad in (0.2, float("nan"), "1"):
        with pytest.raises(ValueError, match="pm_opening_offset"):
            m.configured(pm_opening_offset=bad)


def test_weighted_centroid_matches_numpy_and_unit_weights_give_the_plain_centroid():
    """``points.weighted_centroid`` (``HybGrasp.centroid_weight="height"``): each object pixel
    counts by its weight inside the window; unit weights give ``object_centroids``
    exactly."""
    from hybgrax.points import object_centroids, weighted_centroid

    rng = np.random.default_rng(0)
    obj = rng.random((40, 50)) > 0.6
    weight = np.where(obj, rng.random((40, 50)), 0.0).astype(np.float32)
    xs, ys = np.array([10.0, 30.0, 49.0]), np.array([12.0, 20.0, 0.0])
    pts = GraspPeaks(x=jnp.asarray(xs), y=jnp.asarray(ys), theta=jnp.zeros(3),
                     width=jnp.zeros(3), height=jnp.zeros(3), quality=jnp.zeros(3),
                     valid=jnp.ones(3, bool))
    cx, cy, n = jax.jit(weighted_centroid, static_argnums=3)(jnp.asarray(obj),
                                                             jnp.asarray(weight), pts, 16.0)
    rows, cols = np.indices(obj.shape)
    for i, (x, y) in enumerate(zip(xs, ys)):
        inside = obj & (np.abs(cols - x) <= 8) & (np.abs(rows - y) <= 8)
        w = np.where(inside, weight.astype(np.float64), 0.0)
        np.testing.assert_allclose([cx[i], cy[i]], [(w * cols).sum() / w.sum(),
                                                    (w * rows).sum() / w.sum()], atol=1e-4)
        assert int(n[i]) == int((inside & (weight > 0)).sum())
    ux, uy, un = weighted_centroid(jnp.asarray(obj), jnp.asarray(obj, jnp.float32), pts, 16.0)
    ax, ay, an = object_centroids(jnp.asarray(obj), pts, 16.0)
    np.testing.assert_allclose(ux, ax, atol=1e-4)
    np.testing.assert_allclose(uy, ay, atol=1e-4)
    np.testing.assert_array_equal(un, an)
