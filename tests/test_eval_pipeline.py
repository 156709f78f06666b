"""The pipeline in physics from RGB-D alone: household objects, the eval CLI, the demo."""

import pickle

import numpy as np
import pytest

from hybgrax.eval.methods import get_method
from hybgrax.eval.rgbd import PipelineMethod
from hybgrax.eval.runner import evaluate
from hybgrax.grippers import get_gripper
from hybgrax.sim.household import FAMILIES, household_objects, household_urdf
from hybgrax.sim.trials import Scene

from strict_json import last_json


def test_household_set_is_split_and_deterministic():
    dev, test = household_objects("dev"), household_objects("test")
    assert len(dev) == len(test) == 3 * len(FAMILIES)
    assert not {o.name for o in dev} & {o.name for o in test}
    assert {o.category for o in test} == {f"household-{c}" for c in set(FAMILIES.values())}
    assert household_urdf("mug", 4) == household_urdf("mug", 4)
    assert household_urdf("mug", 4) != household_urdf("mug", 5)
    train = household_objects("train")  # training-data instances, disjoint from both
    assert len(train) == 12 * len(FAMILIES)
    assert not {o.name for o in train} & {o.name for o in dev + test}
    with pytest.raises(ValueError, match="split"):
        household_objects("val")


@pytest.mark.parametrize("family", ["ball", "can", "bowl", "screwdriver"])
def test_round_and_concave_household_objects_settle_in_view(family):
    """Objects that roll settle on the table (not skipped), inside the camera's view."""
    scene = Scene()
    try:
        for obj in household_objects("test", families=[family]):
            obs = scene.setup([obj], seed=3)
            rows, cols = np.nonzero(obs.frame.seg == obs.target)
            size = obs.camera.size
            assert rows.size > 100 and rows.min() > 0 and cols.min() > 0
            assert rows.max() < size - 1 and cols.max() < size - 1
    finally:
        scene.close()


def test_frame_family_objects_lie_flat_with_their_centroid_in_a_hole():
    """The frame family (ladder, trivet, picture frame): each test instance settles flat, in
    view, lying (not on edge); a trivet's and a frame's pixel centroid is off the object (a
    hole), the case the pipeline's bare-table rules are for."""
    scene = Scene()
    try:
        for obj in household_objects("test", families=["ladder", "trivet", "frame"]):
            assert obj.category == "household-frame"
            obs = scene.setup([obj], seed=5)
            mask = obs.frame.seg == obs.target
            rows, cols = np.nonzero(mask)
            assert rows.size > 500 and rows.min() > 0 and rows.max() < obs.camera.size - 1
            assert 0.008 < obs.frame.height[mask].max() < 0.03  # lying, not on edge
            if not obj.name.startswith("ladder"):  # an odd rung count puts a rung there
                assert not mask[round(rows.mean()), round(cols.mean())]
    finally:
        scene.close()


def test_pipeline_method_sees_only_rgbd_and_grasps_household_objects():
    """Two household test objects end to end; the method's grasp maps the pipeline's pixel to
    the world through the camera; pickled for workers without its models."""
    spec = get_gripper("3f-v1")
    objs = [o for o in household_objects("test") if o.name in ("cup_3", "block_4")]
    m = get_method("hybgrasp")
    assert isinstance(m, PipelineMethod) and m.name == "hybgrasp"
    rep = evaluate(objs, spec, m, trials=2, seed=0)
    assert rep.trials == 2 and not rep.broken and not rep.unsettled
    for r in rep.records:
        info = r["info"]
        cam = Scene().params.camera
        x, y = cam.pixel_to_world(info["col"], info["row"])
        assert r["grasp"][:2] == pytest.approx([x, y], abs=1e-4)
        assert r["grasp"][3] == pytest.approx(info["width_px"] / float(spec.px_per_m), abs=1e-4)
    assert rep.sr >= 0.5  # a cup and a block are easy for 3f-v1 (both succeed when measured)
    clone = pickle.loads(pickle.dumps(m))
    assert clone._models == {} and m._models


@pytest.mark.slow  # 11-22 s; CI runs it (the fast suite's 10-minute budget)
def test_pipeline_method_abstains_where_no_pose_fits():
    """A box longer than 4f-v2's widest opening: no pose is collision-free on the observed mask,
    so the method declines (a failure, not a collision) and the runner still records what the
    executed guess did; ``abstain=False`` executes it."""
    spec = get_gripper("4f-v2")
    box = [o for o in household_objects("test") if o.name == "box_4"]
    m = get_method("hybgrasp")
    rep = evaluate(box, spec, m, trials=1, seed=0)
    (r,) = rep.records
    assert r["info"]["feasible"] is False and r["cause"] == "abstained" and not r["success"]
    assert r["executed"]["cause"] == "collision"  # measured: a finger lands on the box
    assert rep.cfr == 0.0 and rep.by_category["household-box"]["causes"]["abstained"] == 1
    assert rep.executed["cfr"] == 1.0 and rep.executed["causes"]["abstained"] == 0
    assert get_method("hybgrasp", abstain=False).abstain is False
    m.abstain = False  # the same models, executing every guess
    rep = evaluate(box, spec, m, trials=1, seed=0)
    assert rep.records[0]["cause"] == "collision" and "executed" not in rep.records[0]
    assert rep.cfr == 1.0


def test_eval_cli_pipeline_methods_and_oracles(capsys):
    from hybgrax.cli import main

    assert main(["eval", "sim", "--objects", "household-test", "--gripper", "2f", "--method",
                 "pm", "--trials", "2", "--json", "--no-progress"]) == 0
    d = last_json(capsys.readouterr().out)
    assert d["method"] == "pm" and d["trials"] == 2
    assert set(d["by_category"]) <= {f"household-{c}" for c in FAMILIES.values()}
    assert main(["eval", "sim", "--objects", "household-test", "--gripper", "2f", "--method",
                 "hybgrasp", "--mask", "depth", "--trials", "1"]) == 2
    assert "--mask applies to" in capsys.readouterr().err
    assert main(["eval", "sim", "--objects", "named", "--gripper", "2f", "--method",
                 "rule-oracle", "--execute-all", "--trials", "1"]) == 2
    assert "--execute-all applies to" in capsys.readouterr().err


def test_demo_quick_runs_and_draws(tmp_path, capsys):
    from hybgrax.cli import main

    out = tmp_path / "demo.png"
    assert main(["demo", "--quick", "--out", str(out), "--json", "--no-progress"]) == 0
    d = last_json(capsys.readouterr().out)
    assert set(d["results"]) == {"2f", "4f-v2"}
    for r in d["results"].values():
        assert r["trials"] == 1 and 0.0 <= r["sr"] <= 1.0 and r["ms_per_grasp"] > 0
    import cv2
    img = cv2.imread(str(out))
    assert img.shape == (2 * 200, 2 * 200, 3)  # one row per gripper: image + lifted frame


def test_pipeline_method_takes_a_grconvnet_workdir(tmp_path):
    """``grconvnet=WORKDIR`` runs that checkpoint in place of the shipped one; its files'
    digest is in ``config()`` (the physics cache key), so another checkpoint is another run;
    a path that is not a folder is refused."""
    import shutil
    from importlib import resources

    import jax

    shipped = str(resources.files("hybgrax") / "checkpoints" / "grconvnet")
    work = tmp_path / "gr"
    shutil.copytree(shipped, work)
    spec = get_gripper("2f")
    m = PipelineMethod("hybgrasp", grconvnet=str(work))
    base = PipelineMethod("hybgrasp")
    assert "grconvnet" not in base.config() and len(m.config()["grconvnet"]) == 16
    same = jax.tree.map(lambda a, b: bool(np.array_equal(a, b)),
                        m.model(spec, 500.0).grconvnet, base.model(spec, 500.0).grconvnet)
    assert all(jax.tree.leaves(same))
    digest = m.config()["grconvnet"]
    with open(work / "metrics.jsonl", "a") as fh:
        fh.write("\n")
    assert PipelineMethod("hybgrasp", grconvnet=str(work)).config()["grconvnet"] != digest
    with pytest.raises(ValueError, match="grconvnet"):
        PipelineMethod("hybgrasp", grconvnet=str(tmp_path / "missing"))
