"""Grasp trials, methods, the runner and the CLI of hybgrax.sim."""

import math
import os

import numpy as np
import pybullet as p
import pytest

from hybgrax.grippers import get_gripper
from hybgrax.eval.methods import ParallelModel, RuleBased, get_method, register_method
from hybgrax.sim.objects import ObjectSpec, named_objects, write_box_urdf
from hybgrax.eval.runner import evaluate
from hybgrax.sim.camera import Camera
from hybgrax.sim.trials import Grasp, Scene, SimParams

from strict_json import last_json


BOX = (0.08, 0.035, 0.04)  # the calibration box of trials.py, 0.1 kg


@pytest.fixture(scope="module")
def box_scene(tmp_path_factory):
    path = write_box_urdf(str(tmp_path_factory.mktemp("box") / "calib_box.urdf"), BOX)
    scene = Scene(SimParams(drop_region=0.0))
    specs = [get_gripper(n) for n in ("2f", "3f-v1", "4f-v2")]
    scene.setup([ObjectSpec("box", path, category="box")], seed=0, grippers=specs)
    pos, orn = p.getBasePositionAndOrientation(scene.objects[0], physicsClientId=scene.client)
    yaw = p.getEulerFromQuaternion(orn)[2]
    yield scene, np.asarray(pos), yaw, path
    scene.close()


def _grasp(pos, yaw, along=0.0, across=0.0, width=0.06, long_axis=False):
    """A grasp on the box: closing across its narrow axis (or along its long axis)."""
    th = yaw + (0.0 if long_axis else math.pi / 2)
    x = pos[0] + along * math.cos(yaw) + across * math.cos(yaw + math.pi / 2)
    y = pos[1] + along * math.sin(yaw) + across * math.sin(yaw + math.pi / 2)
    return Grasp(float(x), float(y), th, width)


@pytest.mark.parametrize("name", ["2f", "3f-v1"])
def test_centred_grasp_succeeds_off_centre_fails(box_scene, name):
    scene, pos, yaw, _ = box_scene
    spec = get_gripper(name)
    ok = scene.trial(spec, _grasp(pos, yaw))
    assert ok.success and ok.cause == "ok" and ok.rise > 0.15, ok
    off = scene.trial(spec, _grasp(pos, yaw, across=0.03))
    assert not off.success and off.cause == "collision", off
    along_long = scene.trial(spec, _grasp(pos, yaw, long_axis=True))
    assert not along_long.success and along_long.cause == "collision", along_long


def test_descent_onto_object_is_collision_and_air_is_empty(box_scene):
    scene, pos, yaw, _ = box_scene
    spec = get_gripper("2f")
    narrow = scene.trial(spec, _grasp(pos, yaw, width=0.025))  # 2.5 cm < 3.5 cm box
    assert narrow.cause == "collision" and narrow.hit.startswith("object:finger"), narrow
    assert narrow.steps == 0  # nothing simulated after a collision
    table = scene.trial(spec, _grasp(pos, yaw), z=-0.01)
    assert table.cause == "collision" and table.hit.startswith("table"), table
    air = scene.trial(spec, _grasp(pos, yaw, across=0.15))
    assert air.cause == "empty" and not air.success, air
    # a 4-finger radial gripper cannot grasp the box centred across its narrow axis:
    # its side fingers land on the 8 cm long box
    radial = scene.trial(get_gripper("4f-v2"), _grasp(pos, yaw))
    assert radial.cause == "collision", radial


@pytest.mark.parametrize("name", ["2f", "3f-v1"])
def test_fingers_inside_the_box_by_half_a_mm_collide_1_mm_outside_do_not(box_scene, name):
    """The descent's contact check at its definition: open fingers whose inner faces would
    come down 0.5 or 1.5 mm inside the box's sides collide (bullet reports the overlap as
    the contact distance: −0.5, −1.5 mm); 1 mm outside they reach the table and the grasp
    holds. A check that tolerated 2 mm of penetration (a 2 mm overlap reads −2.0 mm, on the
    edge of such a tolerance) passed every other trial test."""
    scene, pos, yaw, _ = box_scene
    spec = get_gripper(name)
    for mm in (0.5, 1.5):
        inside = scene.trial(spec, _grasp(pos, yaw, width=BOX[1] - 2 * mm / 1000))
        assert inside.cause == "collision" and inside.hit.startswith("object:finger"), inside
    outside = scene.trial(spec, _grasp(pos, yaw, width=BOX[1] + 2 * 0.001))
    assert outside.cause == "ok" and outside.success, outside


def test_width_is_clamped_and_trials_do_not_disturb_each_other(box_scene):
    scene, pos, yaw, _ = box_scene
    spec = get_gripper("2f")
    r = scene.trial(spec, _grasp(pos, yaw, width=0.5))
    assert abs(r.width - float(spec.width_max) / float(spec.px_per_m)) < 1e-9
    first = scene.trial(spec, _grasp(pos, yaw, along=0.01))
    scene.trial(spec, _grasp(pos, yaw, across=0.15))
    scene.trial(get_gripper("3f-v1"), _grasp(pos, yaw))
    again = scene.trial(spec, _grasp(pos, yaw, along=0.01))
    assert first == again._replace(timings=first.timings)


def test_determinism_for_a_seed(box_scene):
    _, _, _, path = box_scene
    spec = get_gripper("3f-v1")
    outs = []
    for _ in range(2):
        scene = Scene(SimParams())
        obs = scene.setup(named_objects(["duck_vhacd"]) + [ObjectSpec("box", path)], seed=7,
                          grippers=[spec])
        x, y = obs.target_centroid()
        r = scene.trial(spec, Grasp(x, y, 0.4, 0.07))
        outs.append((obs.frame.depth.copy(), r._replace(timings=None)))
        scene.close()
    assert np.array_equal(outs[0][0], outs[1][0])
    assert outs[0][1] == outs[1][1]
    scene = Scene(SimParams())
    other = scene.setup(named_objects(["duck_vhacd"]), seed=8, grippers=[spec])
    assert not np.array_equal(other.frame.depth, outs[0][0])
    scene.close()


def test_rule_based_grasps_box_across_and_pm_keeps_angle_and_width(box_scene):
    scene, pos, yaw, _ = box_scene
    rule, pm = RuleBased(), ParallelModel()
    spec = get_gripper("2f")
    prop = rule.propose(scene.obs, spec, scene.trial)
    g = prop.grasp
    assert prop.info["feasible"]
    assert abs(g.x - pos[0]) < 0.003 and abs(g.y - pos[1]) < 0.003  # mask centroid
    d = (math.degrees(g.theta - yaw) - 90.0) % 180.0  # closing across the narrow axis
    assert min(d, 180 - d) < 35, math.degrees(g.theta - yaw)
    assert scene.trial(spec, g).success
    p2 = pm.propose(scene.obs, spec, scene.trial)
    p4 = pm.propose(scene.obs, get_gripper("4f-v2"), scene.trial)
    assert p2.grasp == p4.grasp and p2.info["verified"]
    assert scene.trial(get_gripper("4f-v2"), p4.grasp).cause == "collision"
    r4 = rule.propose(scene.obs, get_gripper("4f-v2"), scene.trial)
    assert r4.info["feasible"] and scene.trial(get_gripper("4f-v2"), r4.grasp).success


def test_runner_counts_broken_objects_and_runs_the_rest(tmp_path, monkeypatch):
    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    d = tmp_path / "objs"
    d.mkdir()
    write_box_urdf(str(d / "box_a.urdf"), (0.05, 0.03, 0.04))
    write_box_urdf(str(d / "box_b.urdf"), (0.06, 0.025, 0.03))
    (d / "broken.obj").write_text("v 0 0 0\nthis is not an obj file\n")
    from hybgrax.sim.objects import folder_objects
    rep = evaluate(folder_objects(str(d)), get_gripper("2f"), RuleBased(), trials=6, seed=1)
    assert list(rep.broken) == ["broken"] and "broken.obj" in rep.broken["broken"]
    assert rep.trials == 4 and set(rep.by_category) == {"box_a", "box_b"}
    assert rep.sr > 0.5
    assert sum(r.get("error") is not None for r in rep.records) == 2


def test_method_registry_is_extensible():
    class Fixed:
        name = "fixed"

        def extra_grippers(self, spec):
            return ()

        def propose(self, obs, spec, verify):
            from hybgrax.eval.methods import Proposal
            x, y = obs.target_centroid()
            return Proposal(Grasp(x, y, 0.0, 0.01), {})

    register_method("fixed-test", Fixed)
    rep = evaluate(named_objects(["cube_small"]), get_gripper("2f"), get_method("fixed-test"),
                   trials=1)
    assert rep.trials == 1 and rep.records[0]["cause"] == "collision"  # 2 cm < 5 cm cube
    assert rep.cfr == 1.0 and rep.executed["cfr"] == 1.0

    class Declines(Fixed):
        def propose(self, obs, spec, verify):
            return super().propose(obs, spec, verify)._replace(abstain=True)

    rep = evaluate(named_objects(["cube_small"]), get_gripper("2f"), Declines(), trials=1)
    (r,) = rep.records
    assert (r["success"], r["cause"], r["executed"]["cause"]) == (False, "abstained", "collision")
    assert rep.sr == 0.0 and rep.cfr == 0.0 and rep.executed["cfr"] == 1.0
    with pytest.raises(ValueError, match="unknown method"):
        get_method("nope")


def test_jacquard_look_changes_only_what_the_method_sees():
    """``look="jacquard"``: the frame the method is given is re-rendered (floor and object
    colours differ from the simulator's) and its depth tilted by a plane (a tilted camera's
    table), deterministically for the trial's seed; its mask, the grasp proposed from them
    and the physics outcome are the plain run's; ``max_tilt_deg=0`` keeps the depth."""
    from hybgrax.eval.methods import Proposal

    class Seen:
        name = "seen"

        def __init__(self):
            self.frames = []

        def extra_grippers(self, spec):
            return ()

        def propose(self, obs, spec, verify):
            self.frames.append(obs.frame)
            x, y = obs.target_centroid()
            return Proposal(Grasp(x, y, math.pi / 2, 0.09), {})

    objs, spec = named_objects(["cube_small"]), get_gripper("2f")
    runs = {}
    for look, tilt in (("plain", None), ("jacquard", None), ("jacquard", None),
                       ("jacquard", 0.0)):
        m = Seen()
        rep = evaluate(objs, spec, m, trials=2, seed=3, look=look, max_tilt_deg=tilt)
        runs.setdefault(look, []).append((m.frames, rep.records))
    (plain_f, plain_r), = runs["plain"]
    (jac_f, jac_r), (again_f, _), (level_f, _) = runs["jacquard"]
    cam = Camera()
    rows, cols = np.mgrid[:cam.size, :cam.size]
    design = np.c_[cols.ravel(), rows.ravel(), np.ones(cols.size)]
    for a, b, c, d in zip(plain_f, jac_f, again_f, level_f):
        ramp = (b.depth.astype(np.float64) - a.depth).ravel()
        fit, *_ = np.linalg.lstsq(design, ramp, rcond=None)
        np.testing.assert_allclose(design @ fit, ramp, atol=1e-5)  # a plane
        slope = np.hypot(*fit[:2]) * cam.px_per_m  # m of depth per m of table
        assert 0.0 < slope <= math.tan(math.radians(25.0)) + 1e-3
        np.testing.assert_array_equal(a.depth, d.depth)
        np.testing.assert_array_equal(b.depth, c.depth)
        np.testing.assert_array_equal(a.height, b.height)  # what the executor reads
        np.testing.assert_array_equal(a.seg, b.seg)
        np.testing.assert_array_equal(b.rgb, c.rgb)  # drawn from the trial's seed
        assert b.rgb.shape == a.rgb.shape and b.rgb.dtype == np.uint8
        floor = a.seg != a.seg[a.seg >= 0].max()  # not the cube: the table
        assert np.abs(a.rgb[floor].astype(int) - b.rgb[floor]).mean() > 10
    assert not np.array_equal(jac_f[0].rgb, jac_f[1].rgb)  # each trial its own look
    assert [(r["grasp"], r["cause"]) for r in plain_r] == [(r["grasp"], r["cause"])
                                                           for r in jac_r]
    with pytest.raises(ValueError, match="look must be one of"):
        evaluate(objs, spec, Seen(), trials=1, look="cornell")
    with pytest.raises(ValueError, match="max_tilt_deg"):
        evaluate(objs, spec, Seen(), trials=1, look="jacquard", max_tilt_deg=90.0)


def test_cli_trial_and_eval(tmp_path, capsys):
    from hybgrax.cli import main

    out = tmp_path / "frames.png"
    assert main(["sim", "trial", "--gripper", "2f", "--object", "cube_small", "--width", "0.07",
                 "--theta", "30", "--json", "--out", str(out)]) == 0
    d = last_json(capsys.readouterr().out)
    assert d["success"] and d["cause"] == "ok" and os.path.getsize(out) > 1000
    assert main(["eval", "sim", "--objects", "named", "--gripper", "4f-v2", "--method", "pm-oracle",
                 "--trials", "3", "--json", "--no-progress"]) == 0
    last = last_json(capsys.readouterr().out)
    assert {"sr", "cfr", "trials", "by_category"} <= set(last) and last["trials"] == 3
    assert last["look"] == "plain"
    assert main(["eval", "sim", "--objects", "named", "--gripper", "4f-v2", "--method", "pm-oracle",
                 "--trials", "3", "--json", "--no-progress", "--look", "jacquard"]) == 0
    looked = last_json(capsys.readouterr().out)  # the oracle reads the true mask, not the RGB
    assert looked["look"] == "jacquard" and (looked["sr"], looked["cfr"]) == (last["sr"],
                                                                             last["cfr"])
    assert main(["eval", "sim", "--objects", "named", "--gripper", "2f", "--look", "cornell"]) == 2
    assert "cornell" in capsys.readouterr().err
    assert main(["sim", "trial", "--gripper", "nope", "--object", "cube_small",
                 "--width", "0.05"]) == 2
    urdf = tmp_path / "g.urdf"
    assert main(["sim", "urdf", "--gripper", "4f-v1", "--out", str(urdf)]) == 0
    assert urdf.read_text().count('type="prismatic"') == 5


def test_eval_group_accepts_other_subcommands():
    import argparse

    from hybgrax.commands import eval as ev
    top = argparse.ArgumentParser()
    sub = top.add_subparsers(dest="command")
    ev.eval_subparsers(sub).add_parser("patch").set_defaults(func=lambda a: 0)
    ev.register(sub)  # after another module: same group
    assert top.parse_args(["eval", "patch"]).eval_command == "patch"


@pytest.mark.slow
def test_workers_match_single_process():
    objs = named_objects(["cube_small", "lego", "duck_vhacd"])
    one = evaluate(objs, get_gripper("3f-v2"), RuleBased(), trials=6, seed=2)
    two = evaluate(objs, get_gripper("3f-v2"), RuleBased(), trials=6, seed=2, workers=2)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]  # noqa: E731
    assert strip(one.records) == strip(two.records)


def test_same_name_different_grippers_is_an_error(box_scene):
    from hybgrax.grippers import make_gripper
    scene, _, _, path = box_scene
    fake = make_gripper([(0, 0, 8, 4), (180, 0, 8, 4)], name="2f")
    with pytest.raises(ValueError, match="both named"):
        Scene(SimParams()).setup([ObjectSpec("box", path)], 0, grippers=[get_gripper("2f"), fake])


def test_clutter_scenes_hold_several_objects():
    objs = named_objects(["cube_small", "lego", "duck_vhacd"])
    rep = evaluate(objs, get_gripper("2f"), RuleBased(), trials=3, seed=0, clutter=3)
    assert rep.trials + len(rep.unsettled) == 3
    assert [r["object"] for r in rep.records if "error" not in r] == \
        [o.name for o in objs][:rep.trials]
    scene = Scene(SimParams(drop_region=0.08))
    obs = scene.setup(objs, seed=1)
    assert len(obs.object_ids) == 3
    assert obs.object_mask().sum() > (obs.frame.seg == obs.target).sum()
    scene.close()
    with pytest.raises(ValueError, match="clutter"):
        evaluate(objs, get_gripper("2f"), RuleBased(), trials=1, clutter=0)


def test_antipodal_pm_is_verified_and_deterministic(box_scene):
    _, pos, yaw, path = box_scene
    m = get_method("pm-antipodal")
    scene = Scene(SimParams(drop_region=0.0))
    spec = get_gripper("2f")
    scene.setup([ObjectSpec("box", path)], seed=0, grippers=(spec,) + m.extra_grippers(spec))
    a = m.propose(scene.obs, get_gripper("2f"), scene.trial)
    b = m.propose(scene.obs, get_gripper("2f"), scene.trial)
    assert a == b and a.info["verified"]
    d = (math.degrees(a.grasp.theta - yaw) - 90.0) % 180.0
    d = min(d, 180 - d)  # 0: across the 3.5 cm axis, 90: along the 8 cm one
    chord = 0.035 if d <= 31 else 0.08
    assert d <= 31 or d >= 59, d  # antipodal on a box: one of its two axes
    assert abs(a.grasp.width - (chord / math.cos(math.radians(min(d, 90 - d))) + 0.02)) < 0.006
    scene.close()


def test_rule_label_grasps_at_a_verified_label_centre():
    m = get_method("rule-label")
    assert m.name == "rule-label" and m.extra_grippers(get_gripper("2f"))
    rep = evaluate(named_objects(["cube_small", "lego"]), get_gripper("3f-v1"), m, trials=2)
    assert rep.sr == 1.0
    with pytest.raises(ValueError, match="point"):
        RuleBased(point="middle")


def test_gadanext_method_uses_the_shipped_model_at_the_centroid(box_scene):
    """GAdaNext alone in physics: the pose is predict_pose on the RGB-D patch at the target's
    centroid (same clearance), and the shipped model's 2f and 3f-v1 grasps of the box hold."""
    import pickle

    from hybgrax.models.inference import predict_pose
    from hybgrax.sim.camera import crop_world_patch
    from hybgrax.eval.methods import GAdaNextMethod

    scene, pos, yaw, _ = box_scene
    from hybgrax.models.inference import DEFAULT_CLEARANCE

    m = get_method("gadanext-oracle")
    assert isinstance(m, GAdaNextMethod) and m.clearance == DEFAULT_CLEARANCE
    assert get_method("gadanext-c0").clearance == 0 and get_method("gadanext-c0").name == \
        "gadanext-c0"
    for name in ("2f", "3f-v1"):
        spec = get_gripper(name)
        prop = m.propose(scene.obs, spec, scene.trial)
        g = prop.grasp
        assert abs(g.x - pos[0]) < 0.003 and abs(g.y - pos[1]) < 0.003
        cfg, params = m._load()
        f, ppm = scene.obs.frame, float(spec.px_per_m)
        rgb = crop_world_patch(f.rgb, scene.obs.camera, g.x, g.y, ppm, 64, nearest=False)
        dep = crop_world_patch(f.depth, scene.obs.camera, g.x, g.y, ppm, 64, nearest=False,
                               fill=float(f.depth.max()))
        ref = predict_pose(params, rgb, dep.astype(np.float32), spec, config=cfg)
        assert g.theta == pytest.approx(float(ref.theta))
        assert g.width == pytest.approx(float(ref.width) / ppm)
        assert scene.trial(spec, g).success, prop.info
    clone = pickle.loads(pickle.dumps(m))  # workers get it without the loaded model
    assert clone._model is None and clone.clearance == DEFAULT_CLEARANCE


def test_gadanext_oracle_enclosing_height_is_the_pipelines_rule():
    """``GAdaNextMethod(height="enclose")``'s height: an enclosing pose over bare table goes to
    the table (at most 4 cm below the top), a pose with a finger on something keeps the
    trial's rule (None); an unknown height rule is a ValueError."""
    from hybgrax.eval.methods import GAdaNextMethod, _enclosing_height
    from hybgrax.sim.camera import RGBD
    from hybgrax.sim.trials import Observation

    cam = Camera()
    h = np.zeros((cam.size, cam.size), np.float32)
    r, c = (int(round(float(v))) for v in cam.world_to_pixel(0.0, 0.0)[::-1])
    h[r - 10:r + 10, c - 10:c + 10] = 0.045  # a 4.5 cm block, 4 cm wide
    frame = RGBD(rgb=np.zeros(h.shape + (3,), np.uint8), depth=cam.height - h, height=h,
                 seg=np.where(h > 0, 1, -1).astype(np.int32))
    obs = Observation(frame=frame, camera=cam, object_ids=(1,), target=1)
    spec = get_gripper("2f")
    z = _enclosing_height(obs, spec, 0.0, 0.0, 0.0, 30.0, 64)
    assert abs(z - 0.005) < 1e-6  # 4.5 cm − 4 cm, above the 3 mm clearance
    assert _enclosing_height(obs, spec, 0.0, 0.0, 0.0, 12.0, 64) is None  # fingers on it
    with pytest.raises(ValueError, match="height"):
        GAdaNextMethod(height="deep")


def test_stereo_sensor_noise_holes_and_determinism():
    """``sensor="stereo"``: the depth the method sees has the stereo model's noise at a 1 m
    range (σ ≈ 1.5 mm on the table, 1 mm steps) and −1 holes, most of them on the object's
    edges; the same seed gives the same depth; the executor's heights and the mask are the
    scene's; ``"perfect"`` returns the frame itself; an unknown sensor is a ValueError."""
    from hybgrax.eval.runner import with_sensor

    sc = Scene(SimParams())
    try:
        obs = sc.setup(named_objects(["cube_small"]), 5)
    finally:
        sc.close()
    a, b = with_sensor(obs, "stereo", 5), with_sensor(obs, "stereo", 5)
    assert with_sensor(obs, "perfect", 5) is obs
    np.testing.assert_array_equal(a.frame.depth, b.frame.depth)
    np.testing.assert_array_equal(a.frame.height, obs.frame.height)
    d, ref = a.frame.depth, obs.frame.depth
    holes = d == -1.0
    table = (obs.frame.seg != obs.target) & ~holes
    assert 0.8e-3 < np.std(d[table] - ref[table]) < 2.5e-3
    edge = np.zeros_like(holes)
    edge[1:-1, 1:-1] = np.abs(np.diff(ref, axis=0))[1:, 1:-1] > 0.01
    assert holes.any() and holes[edge].mean() > 0.2 and holes[~edge].mean() < 0.01
    with pytest.raises(ValueError, match="sensor must be one of"):
        evaluate(named_objects(["cube_small"]), get_gripper("2f"), RuleBased(), trials=1,
                 sensor="kinect")


def test_finger_spinning_friction_reaches_the_finger_links():
    """``SimParams.finger_spinning_friction`` is set on every finger link (pybullet's dynamics
    info, index 7), and the default leaves Bullet's 0: no torsional friction of the pads."""
    from hybgrax.sim import gripper_urdf as gu

    spec = get_gripper("3f-v1")
    for value in (0.0, 0.002):
        scene = Scene(SimParams(finger_spinning_friction=value))
        try:
            scene.setup(named_objects(["cube_small"]), seed=0, grippers=[spec])
            g = scene._grippers[spec.name][0]
            got = [p.getDynamicsInfo(g, j, physicsClientId=scene.client)[7]
                   for j in gu.finger_joints(spec)]
            assert len(got) == 3 and np.allclose(got, value), (value, got)
        finally:
            scene.close()
    assert SimParams().finger_spinning_friction == 0.0


def test_a_scene_that_does_not_settle_is_dropped_again_from_the_same_seed(monkeypatch):
    """``Scene.setup`` drops the objects again, at poses drawn next from the seed's generator,
    when they do not settle in view (``SETTLE_DROPS`` times at most, then ``SettleError``
    saying so). A scene that settles at once is the scene it always was."""
    from hybgrax.sim import trials
    from hybgrax.sim.objects import SettleError

    objs = named_objects(["cube_small"])
    scene = Scene()
    try:
        scene.setup(objs, seed=3)
        pos = lambda: p.getBasePositionAndOrientation(  # noqa: E731
            scene.objects[0], physicsClientId=scene.client)[0]
        at_once = pos()
        real, calls = Scene._settle, []

        def settle_later(self, rng):  # the first drop "rolls out of view"
            calls.append(1)
            if len(calls) == 1:
                raise SettleError("rolled away")
            return real(self, rng)

        monkeypatch.setattr(Scene, "_settle", settle_later)
        again = scene.setup(objs, seed=3)
        assert len(calls) == 2 and len(scene.objects) == 1
        assert np.hypot(*np.subtract(pos()[:2], at_once[:2])) > 1e-3  # a new pose
        assert (again.frame.seg == again.target).any()  # rendered after the second drop
        monkeypatch.setattr(Scene, "_settle", lambda self, rng: (_ for _ in ()).throw(
            SettleError("rolled away")))
        with pytest.raises(SettleError, match=f"{trials.SETTLE_DROPS} drops tried"):
            scene.setup(objs, seed=3)
        monkeypatch.setattr(Scene, "_settle", real)
        scene.setup(objs, seed=3)
        np.testing.assert_allclose(pos(), at_once, atol=1e-9)  # deterministic, as before
    finally:
        scene.close()


def test_physics_settings_reach_the_trial_and_the_runner(tmp_path, capsys):
    """``--physics KEY=VALUE`` (``SimParams.changed``) sets the trial's constants: a 10 cm lift
    rises 10 cm, not 20; fingers pressing 0.01 N cannot lift the 0.1 kg cube, so eval sim's
    one trial slips; the run's JSON records the settings."""
    from hybgrax.cli import main
    from hybgrax.sim.trials import SimParams

    prm = SimParams().changed(["finger_spinning_friction=0.001", " lift_height = 0.1",
                               "object_mass=none", "solver_iterations=30"])
    assert (prm.finger_spinning_friction, prm.lift_height, prm.object_mass,
            prm.solver_iterations) == (0.001, 0.1, None, 30)
    assert SimParams().changed([]) == SimParams()
    argv = ["sim", "trial", "--gripper", "2f", "--object", "cube_small", "--width", "0.07",
            "--json"]
    assert main(argv) == 0
    assert last_json(capsys.readouterr().out)["rise"] > 0.18
    assert main(argv + ["--physics", "lift_height=0.1"]) == 0
    d = last_json(capsys.readouterr().out)
    assert 0.08 < d["rise"] < 0.11 and d["physics"] == ["lift_height=0.1"]
    assert main(["eval", "sim", "--objects", "cube_small", "--gripper", "2f", "--method",
                 "rule-oracle", "--trials", "1", "--json", "--no-progress", "--physics",
                 "finger_force=0.01"]) == 0
    d = last_json(capsys.readouterr().out)
    (causes,) = (v["causes"] for v in d["by_category"].values())
    assert d["sr"] == 0.0 and causes["slipped"] + causes["empty"] == 1
    assert d["physics"] == ["finger_force=0.01"]

