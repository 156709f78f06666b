"""The HybGrasp pipeline: stages chained on RGB-D, variants, batching, scale, bad input
(its crops, points, tightening and CLI are in ``test_pipeline_parts.py``)."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybgrax.grippers import get_gripper
from hybgrax.models.grconvnet import GraspPeaks
from hybgrax.pipeline import VARIANTS, HybGrasp

from pipeline_fixtures import every_peak, hybgrasp, near_object, scene  # noqa: F401 (fixtures)


def test_hybgrasp_grasps_the_sample_object(scene, hybgrasp):
    rgb, depth, mask = scene
    g = hybgrasp(rgb, depth)
    assert g.x.shape == (3,)
    best = g.to_list()[0]
    assert near_object(mask, best["x"], best["y"])
    spec = get_gripper("3f-v1")
    assert float(spec.width_min) <= best["width_px"] <= float(spec.width_max)
    assert best["feasible"]  # the refined pose passes the check on the observed mask
    # the refined pose is GAdaNext's start or a pose DRLR reached from it: never worse by Q
    ga = hybgrasp.configured(variant="gadanext")(rgb, depth).to_list()[0]
    assert (ga["x"], ga["y"]) == (best["x"], best["y"])


def test_grasp_height_is_the_executors_rule_in_numpy(scene, hybgrasp):
    """``RankedGrasps.height`` with ``descend="surface"``: the fingertips go ``grasp_depth``
    below the highest surface in the 3 × 3 pixels at the point, never lower than
    ``tip_clearance`` above the table (the simulator's executor, ``hybgrax.sim.trials``);
    ``tip_depth`` is that point as the camera
    reads it. Checked against NumPy on the sample scene's answer and on drawn points of a
    tilted table with a 5 cm and a 2 cm block (the 2 cm one: the clearance)."""
    rgb, depth, _ = scene
    hybgrasp = hybgrasp.configured(descend="surface")
    g = jax.tree.map(np.asarray, hybgrasp(rgb, depth))
    table = float(np.median(depth))  # the sample scene's camera looks straight down
    for i in np.flatnonzero(g.valid & g.evaluated):
        r, c = int(round(float(g.y[i]))), int(round(float(g.x[i])))
        top = table - depth[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2].min()
        want = max(top - hybgrasp.grasp_depth, hybgrasp.tip_clearance)
        assert abs(g.height[i] - want) < 1e-4 and abs(g.tip_depth[i] - (table - want)) < 1e-4
    rows, cols = np.mgrid[:64, :64].astype(np.float32)
    plane = 0.8 + 0.002 * rows - 0.001 * cols
    d = plane.copy()
    d[10:20, 10:20] -= 0.05
    d[40:50, 40:50] -= 0.02
    pts = GraspPeaks(x=jnp.array([15.0, 45.0, 30.0, 20.4]), y=jnp.array([15.0, 45.0, 5.0, 9.6]),
                     theta=jnp.zeros(4), width=jnp.zeros(4), height=jnp.zeros(4),
                     quality=jnp.zeros(4), valid=jnp.ones(4, bool))
    height, tip = jax.jit(lambda m, d, p, q: m.grasp_heights(d, p, q))(
        hybgrasp, jnp.asarray(d), jnp.asarray(plane), pts)
    # (20.4, 9.6) rounds to (20, 10): its 3 × 3 window takes in the 5 cm block's corner
    np.testing.assert_allclose(height, [0.02, 0.003, 0.003, 0.02], atol=1e-6)
    r, c = np.round(np.asarray(pts.y)).astype(int), np.round(np.asarray(pts.x)).astype(int)
    np.testing.assert_allclose(tip, plane[r, c] - np.asarray(height), atol=1e-6)


def test_an_enclosing_grasp_goes_down_to_the_table_a_pinch_keeps_the_surface_rule(hybgrasp):
    """``descend="enclose"``: a 2f closing across a 4 cm block, both fingers over bare table,
    goes down to ``tip_clearance`` (the surface rule: 1 cm); across a bowl-like wall with one
    finger inside on a 5 mm floor it keeps the surface rule; on a 12 cm block it goes at
    most ``max_grasp_depth`` below the top; a palm over that block keeps the palm
    ``finger_height`` above it."""
    from hybgrax.grippers import make_gripper

    d = np.full((64, 96), 0.8, np.float32)
    d[26:38, 26:38] -= 0.04  # a 4 cm block, 12 px
    d[20:44, 60:64] -= 0.06  # a wall, 6 cm, 4 px thick ...
    d[20:44, 64:76] -= 0.005  # ... with a 5 mm floor on its right
    d[50:62, 80:92] -= 0.12  # a 12 cm block
    plane = jnp.full(d.shape, 0.8)
    pts = GraspPeaks(x=jnp.array([31.5, 62.0, 85.5]), y=jnp.array([31.5, 32.0, 55.5]),
                     theta=jnp.zeros(3), width=jnp.zeros(3), height=jnp.zeros(3),
                     quality=jnp.zeros(3), valid=jnp.ones(3, bool))
    theta, width = jnp.zeros(3), jnp.array([20.0, 14.0, 20.0])  # closing along x
    m = hybgrasp.configured(spec=get_gripper("2f"), descend="enclose")
    f = jax.jit(lambda m, *a: m.grasp_heights(*a))
    height, tip = f(m, jnp.asarray(d), plane, pts, theta, width)
    surface, _ = f(m.configured(descend="surface"), jnp.asarray(d), plane, pts, theta, width)
    np.testing.assert_allclose(surface, [0.01, 0.03, 0.09], atol=1e-5)
    np.testing.assert_allclose(height, [0.003, 0.03, 0.12 - m.max_grasp_depth], atol=1e-5)
    np.testing.assert_allclose(tip, 0.8 - np.asarray(height), atol=1e-5)
    palm = make_gripper([(0, 0, 8, 10), (180, 0, 8, 10)], palm=((0, 0), (40, 40)),
                        name="palm2f")
    deep = m.configured(spec=palm, max_grasp_depth=0.06)  # the palm, not the depth, binds
    hp, _ = f(deep, jnp.asarray(d), plane, pts, theta, width)
    assert abs(float(hp[2]) - (0.12 - m.finger_height + 0.002)) < 1e-5
    # a stereo-like table (σ 1.5 mm) around the 4 cm block still reads bare: below 3σ of the
    # noise there, not 3 mm; a 6 mm floor under a finger does not
    noisy = d + np.random.default_rng(0).normal(0, 0.0015, d.shape).astype(np.float32)
    hn, _ = f(m, jnp.asarray(noisy), plane, pts, theta, width)
    assert float(hn[0]) < 0.006 and abs(float(hn[1]) - 0.03) < 0.006
    floor = noisy.copy()
    floor[20:44, 36:48] -= 0.006  # beside the block, under its right finger
    hf, _ = f(m, jnp.asarray(floor), plane, pts, theta, width)
    assert float(hf[0]) > 0.009  # the surface rule: 3 cm below the block's top
    with pytest.raises(ValueError, match="descend"):
        m.configured(descend="deep")


def test_bare_table_allows_for_the_sensors_noise(hybgrasp):
    """``rules.bare_table`` (``skip_bare``'s test) against a NumPy copy: on a stereo-like
    table (σ 3 mm, as on the shared Jacquard samples' stereo depth) the 3 mm test alone
    reads about a sixth of the bare table as object; below 3σ it reads nearly all of it
    bare, while a 2 cm block stays object. ``bare_sigmas=0`` and noise-free depth give
    the 3 mm test."""
    from hybgrax.pipeline.rules import bare_table

    rng = np.random.default_rng(0)
    d = np.full((96, 96), 0.8, np.float32)
    d[30:50, 30:50] -= 0.02
    noisy = (d + rng.normal(0, 0.003, d.shape)).astype(np.float32)
    plane = jnp.full(d.shape, 0.8)
    f = jax.jit(lambda m, a: bare_table(m, a, plane))
    up = 0.8 - noisy
    band = np.abs(up[::4, ::4])
    sigma = 1.4826 * np.median(band[band <= hybgrasp.min_height / 2])
    want = up < max(hybgrasp.tip_clearance, 3 * sigma)
    got = np.asarray(f(hybgrasp, jnp.asarray(noisy)))
    np.testing.assert_array_equal(got, want)
    table = np.ones(d.shape, bool)
    table[30:50, 30:50] = False
    assert got[table].mean() > 0.98 and not got[~table].any()
    old = np.asarray(f(hybgrasp.configured(bare_sigmas=0), jnp.asarray(noisy)))
    np.testing.assert_array_equal(old, up < hybgrasp.tip_clearance)
    assert old[table].mean() < 0.9
    np.testing.assert_array_equal(np.asarray(f(hybgrasp, jnp.asarray(d))), table)
    with pytest.raises(ValueError, match="bare_sigmas"):
        hybgrasp.configured(bare_sigmas=-1.0)
    with pytest.raises(ValueError, match="bare_centroid"):
        hybgrasp.configured(bare_centroid="move")
    with pytest.raises(ValueError, match="point_order"):
        hybgrasp.configured(point_order="farthest")


@pytest.mark.parametrize("variant", [v for v in VARIANTS if v != "hybgrasp"])
def test_every_variant_runs_at_the_same_points(scene, hybgrasp, variant):
    rgb, depth, _ = scene
    # PM is GR-ConvNet's own grasp: its points are the peaks, without the centroid point
    ref = (hybgrasp if variant != "pm" else hybgrasp.configured(centroid_first=False))(rgb, depth)
    g = hybgrasp.configured(variant=variant)(rgb, depth)
    # same points (the variants differ only in θ and w), ranking aside
    assert set(np.asarray(g.x[g.valid])) == set(np.asarray(ref.x[ref.valid]))
    assert np.all(np.isfinite(np.asarray(g.theta))) and np.all(np.asarray(g.theta) >= 0)
    spec = hybgrasp.spec
    wp = np.asarray(g.width_px)
    assert np.all((wp >= float(spec.width_min) - 1e-4) & (wp <= float(spec.width_max) + 1e-4))


def test_pm_applies_grconvnets_rectangle_unchanged(scene, hybgrasp):
    rgb, depth, _ = scene
    from hybgrax.models.inference import localize

    pm = hybgrasp.configured(variant="pm", k=1, margin_px=0)
    g = pm(rgb, depth)
    ref = localize(pm.grconvnet, rgb, depth, n=1)
    assert float(g.x[0]) == float(ref.x[0]) and float(g.y[0]) == float(ref.y[0])
    np.testing.assert_allclose(float(g.theta[0]), float(ref.theta[0]) % (2 * np.pi), atol=1e-5)
    np.testing.assert_allclose(float(g.width_px[0]), np.clip(float(ref.width[0]), 9, 49),
                               rtol=1e-5)


def test_batch_of_two_equals_two_single_calls(scene, hybgrasp):
    rgb, depth, _ = scene
    rgb2, depth2 = np.ascontiguousarray(rgb[::-1, ::-1]), np.ascontiguousarray(depth[::-1, ::-1])
    both = hybgrasp(np.stack([rgb, rgb2]), np.stack([depth, depth2]))
    for i, (r, d) in enumerate(((rgb, depth), (rgb2, depth2))):
        one = hybgrasp(r, d)
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(both)):
            a, b = np.asarray(a), np.asarray(b)[i]
            if a.dtype == bool:  # every discrete choice identical, values to float rounding
                np.testing.assert_array_equal(a, b)
            else:
                np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


@pytest.mark.slow  # 11-22 s; CI runs it (the fast suite's 10-minute budget)
def test_cascade_gives_the_full_rankings_best_grasp(scene, every_peak):
    """Evaluating points in order up to the first feasible one = evaluating all of them."""
    rgb, depth, _ = scene
    lazy, full = every_peak(rgb, depth), every_peak.configured(cascade=False)(rgb, depth)
    assert bool(np.asarray(full.evaluated).all())
    assert 1 <= int(np.asarray(lazy.evaluated).sum()) <= 3
    a, b = lazy.to_list()[0], full.to_list()[0]
    assert (a["x"], a["y"], a["feasible"]) == (b["x"], b["y"], b["feasible"])
    assert a["theta_deg"] == pytest.approx(b["theta_deg"], abs=1e-3)
    assert a["width_px"] == pytest.approx(b["width_px"], abs=1e-3)


def test_an_image_at_another_resolution_is_brought_to_the_training_scale(scene, hybgrasp):
    """The same scene at 2× (448 px): the grasp lands at the same place, in input pixels."""
    rgb, depth, mask = scene
    big = cv2.resize(rgb, (448, 448), interpolation=cv2.INTER_NEAREST)
    bigd = cv2.resize(depth, (448, 448), interpolation=cv2.INTER_NEAREST)
    a, b = hybgrasp(rgb, depth).to_list()[0], hybgrasp(big, bigd).to_list()[0]
    assert abs(b["x"] - 2 * a["x"]) <= 4 and abs(b["y"] - 2 * a["y"]) <= 4
    assert b["width"] == pytest.approx(2 * b["width_px"])  # widths reported in input pixels
    # the camera's scale (1000 px/m at 448 px) is Jacquard's side rule here: the same working
    # image, so the same answer (running it compiled a second pipeline: 7 s of the test)
    cam = hybgrasp.configured(input_px_per_m=1000.0)
    assert cam.image_scale(big.shape) == hybgrasp.image_scale(big.shape) == 0.5
    assert cam.working_shape(big.shape) == hybgrasp.working_shape(big.shape) == (224, 224)
    # and a small one (60 px, brought up to 224): the same place, inside the image
    small = cv2.resize(rgb, (60, 60), interpolation=cv2.INTER_AREA)
    smalld = cv2.resize(depth, (60, 60), interpolation=cv2.INTER_NEAREST)
    c = hybgrasp(small, smalld).to_list()[0]
    assert 0 <= c["x"] < 60 and 0 <= c["y"] < 60
    assert abs(c["x"] - a["x"] * 60 / 224) <= 3 and abs(c["y"] - a["y"] * 60 / 224) <= 3


def test_two_pixels_of_clearance_from_q_or_from_the_mask_never_both():
    """default_margin_px: the mask dilation tops the policy Q's own margin up to 2 px; the
    shipped policies carry it in Q (margin 2, the labels' Q), so their pipelines dilate
    nothing, and an explicit margin_px still wins."""
    from hybgrax.pipeline import default_margin_px
    from hybgrax.quality import LABEL_Q, QParams

    assert [default_margin_px(QParams(margin=m)) for m in (0, 1, 2, 3)] == [2, 1, 0, 0]
    m = HybGrasp.shipped("4f-v2")
    assert float(m.q_params.margin) == LABEL_Q.margin == 2 and m.margin_px == 0
    assert HybGrasp.shipped("4f-v2", margin_px=2).margin_px == 2


@pytest.mark.slow  # 12-13 s; CI runs it (the fast suite's 10-minute budget)
def test_a_tilted_table_is_levelled_before_grconvnet(scene, hybgrasp):
    """Jacquard's tilted camera (the table recedes 14.2 cm bottom to top): with
    ``level_depth`` GR-ConvNet is given the flat table's depth up to a constant (which its
    mean subtraction removes) and finds the same points; without it, it is given the tilt."""
    from hybgrax.observe import prepare_image

    rgb, depth, _ = scene
    h = depth.shape[0]
    ramp = (0.142 * (0.5 - np.arange(h) / (h - 1)))[:, None].astype(np.float32)
    r, flat = prepare_image(rgb, depth, (224, 224))
    _, tilted = prepare_image(rgb, depth + ramp, (224, 224))
    level = jax.jit(lambda m, d: m.network_depth(d))  # jitted: eager, the test took 34 s
    a, b = level(hybgrasp, flat), level(hybgrasp, tilted)
    off = np.asarray(b - a)
    assert np.ptp(off) < 2e-3, np.ptp(off)  # a constant, to the plane fit's noise
    loc = jax.jit(lambda m, rgb, d: m.localize(rgb, d))
    pa, pb = loc(hybgrasp, r, flat), loc(hybgrasp, r, tilted)
    np.testing.assert_allclose(np.asarray(pb.x)[:3], np.asarray(pa.x)[:3], atol=1.0)
    np.testing.assert_allclose(np.asarray(pb.y)[:3], np.asarray(pa.y)[:3], atol=1.0)
    raw = hybgrasp.configured(level_depth=False)
    assert np.ptp(np.asarray(level(raw, tilted) - level(raw, flat))) > 0.1


def test_depth_holes_do_not_reach_the_networks(scene, hybgrasp):
    """NaN, −1 (Jacquard's stereo holes) and zeros: a finite grasp on the object."""
    rgb, depth, mask = scene
    rng = np.random.default_rng(0)
    holes = depth.copy()
    for value in (np.nan, -1.0, 0.0, np.inf):
        holes[rng.random(depth.shape) < 0.05] = value
    g = hybgrasp(rgb, holes)
    leaves = [np.asarray(v, np.float64) for v in jax.tree.leaves(g)]
    assert all(np.all(np.isfinite(v)) for v in leaves)
    best = g.to_list()[0]
    assert near_object(mask, best["x"], best["y"])


def test_no_grasp_on_an_empty_table_none_on_the_border_and_clear_errors(scene, hybgrasp,
                                                                        every_peak):
    rgb = np.full((224, 224, 3), 128, np.uint8)
    depth = np.full((224, 224), 0.8, np.float32)
    assert not np.any(np.asarray(every_peak(rgb, depth).valid))  # "no grasp found"
    g = every_peak(*scene[:2])
    x, y = np.asarray(g.x)[np.asarray(g.valid)], np.asarray(g.y)[np.asarray(g.valid)]
    assert x.size > 1 and np.all((x >= 5) & (y >= 5) & (x <= 224 - 6) & (y <= 224 - 6))
    with pytest.raises(ValueError, match="depth must be"):
        hybgrasp(rgb, depth[:50])
    with pytest.raises(ValueError, match="float metres"):
        hybgrasp(rgb, (depth * 1000).astype(np.uint16))
    with pytest.raises(ValueError, match="too small"):
        hybgrasp(rgb[:8, :8], depth[:8, :8])
    with pytest.raises(ValueError, match="variant"):
        hybgrasp.configured(variant="nope")
    with pytest.raises(ValueError, match="clearance"):
        hybgrasp.configured(clearance=-1)


def test_images_in_other_units_are_refused_not_guessed(scene, hybgrasp):
    """``check_images``: RGB that is neither 8-bit nor float [0, 1], and float depth in
    millimetres, are one-line errors; before, float 0–255 RGB (or a list of ints) saturated
    to white and float millimetre depth gave a silent "no grasp found". Integer 0–255 RGB
    is uint8; float [0, 1] is as uint8 / 255."""
    from hybgrax.pipeline.grasps import check_images

    rgb, depth, _ = scene
    refused = {
        "float rgb must lie in \\[0, 1\\], got values 0…255; divide by 255":
            (np.broadcast_to(np.float32([0, 128, 255]), rgb.shape), depth),
        "got int16 with values -300…": (rgb.astype(np.int16) - 300 - rgb.min(), depth),
        "got uint16 with values": (rgb.astype(np.uint16) * 257, depth),
        "got bool": (rgb > 100, depth),
        "NaN": (np.where(rgb > rgb.mean(), np.nan, rgb / 255.0), depth),
        "median valid reading is 600: in millimetres that is 0.6 m; multiply by 0.001":
            (rgb, np.where(depth > 0, 0.6, 0) * 1000),
        "image 1's median": (np.stack([rgb, rgb]), np.stack([depth, depth * 100])),
    }
    for said, (a, b) in refused.items():
        with pytest.raises(ValueError, match=said):
            check_images(a, b)
    as_list = check_images(rgb.astype(np.int64).tolist(), depth)[0]
    assert as_list.dtype == np.uint8 and np.array_equal(as_list[0], rgb)
    unit = check_images(rgb / 255.0 + 1e-4, depth)[0]  # rounding past 1 is clipped
    assert unit.dtype == np.float32 and unit.max() <= 1
    holes = check_images(rgb, np.full_like(depth, np.nan))[1]  # left to "no grasp found"
    assert np.all(np.isnan(holes))
    g = hybgrasp(rgb.astype(np.int64).tolist(), depth.tolist())
    ref = hybgrasp(rgb, depth)
    np.testing.assert_allclose(np.asarray(g.x), np.asarray(ref.x))


