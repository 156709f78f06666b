"""The shipped checkpoints (package data) load without network and do their job.

The sample scene is the first scene of our synthetic test split (objects never seen in
training). Random weights fail these checks (checked by hand): a random GR-ConvNet's point
lands 76–134 px from the object (3 seeds); a random GAdaNext scores 0.65 against the shipped
model's 1.00 on the packaged test patches (0.61 vs 1.00 with the paper's argmax, clearance 0;
the model trained on the paper's labels scored 0.94 / 0.82); random DRLR policies end at
0.22–0.47.
"""

import glob
import os
from importlib import resources

import numpy as np
import pytest

from hybgrax import get_gripper
from hybgrax.cli import main
from hybgrax.images import read_mask, sample_scene_paths

import strict_json
from strict_json import last_json


CKPT = resources.files("hybgrax") / "checkpoints"


@pytest.mark.parametrize("gripper", ["3f-v1", pytest.param("4f-v2", marks=pytest.mark.slow)])
def test_predict_on_sample_scene_with_shipped_models(gripper, capsys, tmp_path):
    assert os.path.isdir(CKPT / "grconvnet" / "checkpoints")
    assert os.path.isdir(CKPT / "gadanext" / "checkpoints")
    out = tmp_path / "overlay.png"
    assert main(["predict", "--gripper", gripper, "--json", "--out", str(out)]) == 0
    res = last_json(capsys.readouterr().out)
    assert out.is_file()
    mask = read_mask(sample_scene_paths()[2])
    ys, xs = np.nonzero(mask)
    # GR-ConvNet's point lies on the object (within 2 px of a mask pixel)
    assert np.min(np.hypot(xs - res["x"], ys - res["y"])) <= 2.0
    spec = get_gripper(gripper)
    assert float(spec.width_min) - 1e-3 <= res["width_px"] <= float(spec.width_max) + 1e-3


def test_predict_clearance_option(capsys):
    """--clearance 0 is the paper's argmax; a bad value is a one-line error, exit code 2."""
    assert main(["predict", "--gripper", "2f", "--json", "--clearance", "0"]) == 0
    assert set(last_json(capsys.readouterr().out)) == {
        "gripper", "variant", "x", "y", "theta_deg", "width", "width_px", "quality", "score",
        "feasible", "height_m", "tip_depth_m", "grasps"}
    assert main(["predict", "--gripper", "2f", "--clearance", "-1"]) == 2
    assert "--clearance: '-1' is not an integer in [0, 8]" in capsys.readouterr().err


@pytest.mark.slow  # 43 s: the default suite must stay under 10 min on 2 cores
def test_shipped_gadanext_beats_an_untrained_one_on_test_patches():
    """64 evenly spaced patches of the synthetic test split (tests/data, objects unseen in
    training): coarse-to-fine patch success (default clearance 5) of the shipped model vs the
    same network with random weights, for every paper gripper (measured: 1.00 vs 0.65 on
    average; 4f-v1, where random weights do best, 1.00 vs 0.81)."""
    from hybgrax.models.gadanext import random_params
    from hybgrax.models.inference import predict_pose
    from hybgrax.train.gadanext import load_gadanext, patch_success

    d = np.load(os.path.join(os.path.dirname(__file__), "data", "test_split_patches.npz"))
    cfg, params = load_gadanext(str(CKPT / "gadanext"))
    rand = random_params(cfg)
    got = {}
    for g in ("2f", "3f-v1", "3f-v2", "4f-v1", "4f-v2"):
        spec = get_gripper(g)
        got[g] = []
        for p in (params, rand):
            pr = predict_pose(p, d["rgb"], d["depth"], spec, config=cfg)
            got[g].append(float(np.mean(np.asarray(
                patch_success(pr.theta, pr.width, d["mask_gt"], spec)))))
    trained, untrained = (np.mean([v[i] for v in got.values()]) for i in (0, 1))
    assert trained >= 0.85 and trained >= untrained + 0.2, got
    assert min(v[0] for v in got.values()) >= 0.8, got


def _card_commands(card: str) -> list[str]:
    """The ``hybgrax …`` commands of a model card's command(s) row."""
    import re

    row = next(ln for ln in card.splitlines() if re.match(r"\| commands? \|", ln))
    return re.findall(r"`(hybgrax [^`]+)`", row)


def test_shipped_model_cards_match_their_checkpoints_and_sizes():
    """Each card's training command is one our CLI accepts, its steps are the checkpoint's,
    and GR-ConvNet's card reports the validation accuracies its own log holds."""
    import re
    import shlex

    from hybgrax.cli import build_parser

    total = 0
    for name in ("grconvnet", "gadanext"):
        card = (CKPT / name / "MODEL_CARD.md").read_text()
        assert "wall" in card.lower()
        (cmd, *_) = _card_commands(card)
        cmd = re.sub(r"\{([^,}]+)[^}]*\}", r"\1", re.sub(r"\([^)]*\)", "", cmd))  # one --data
        argv = shlex.split(cmd)[1:]
        args = build_parser().parse_args(argv[:argv.index("--workdir") + 2] + ["--steps", "1"])
        assert args.model == name
        steps = sorted(int(d) for d in os.listdir(CKPT / name / "checkpoints") if d.isdigit())
        log = [strict_json.loads(ln)
               for ln in (CKPT / name / "metrics.jsonl").read_text().splitlines()]
        assert steps[-1] == max(r["step"] for r in log)
        assert f"--steps {steps[-1]}" in card
    log = [strict_json.loads(ln)
           for ln in (CKPT / "grconvnet" / "metrics.jsonl").read_text().splitlines()]
    val = [f"{100 * r['rect_accuracy']:.1f}" for r in log if r["split"] == "val"]
    card = (CKPT / "grconvnet" / "MODEL_CARD.md").read_text()
    row = re.search(r"\| validation [^|]*\| ([\d. /]+) % \|", card)  # the card's val row
    assert row is not None and row.group(1).split(" / ") == val
    for f in glob.glob(str(CKPT / "**" / "*"), recursive=True):
        if os.path.isfile(f):
            total += os.path.getsize(f)
    assert total <= 20 * 2**20, total


def _drlr_success(policy, spec, n=64, seed=7):
    """Last-pose patch success (under the policy's own Q) of ``policy`` from uniform starts on
    n generated shapes, the starts' own, and that of a random-weight policy of the same
    network (the control)."""
    import jax
    import jax.numpy as jnp

    from hybgrax.rl.io import Policy
    from hybgrax.rl.masks import shape_bank
    from hybgrax.rl.refine import refine_policy

    masks = np.asarray(shape_bank(jax.random.key(seed), n)).astype(bool)
    rng = np.random.default_rng(seed)
    th0 = rng.uniform(0, 2 * np.pi, n).astype(np.float32)
    w0 = rng.uniform(float(spec.width_min), float(spec.width_max), n).astype(np.float32)
    r = refine_policy(policy, masks, spec, th0, w0, select="last")
    size = int(policy.meta.get("size", 64))
    untrained = Policy(params=policy.network.init(
        jax.random.key(1), jnp.zeros((1, size, size, 3), jnp.uint8)), network=policy.network,
        meta=policy.meta)
    c = refine_policy(untrained, masks, spec, th0, w0, select="last")
    return (float(np.mean(np.asarray(r.feasible))), float(np.mean(np.asarray(r.feasible0))),
            float(np.mean(np.asarray(c.feasible))))


@pytest.mark.parametrize("gripper", sorted(os.path.basename(p) for p in
                                           glob.glob(str(CKPT / "drlr" / "*"))))
def test_shipped_drlr_policy_refines_uniform_starts(gripper):
    from hybgrax.rl.io import load_policy

    policy = load_policy(str(CKPT / "drlr" / gripper))
    assert policy.meta["gripper"] == gripper
    after, before, control = _drlr_success(policy, get_gripper(gripper))
    # The shipped policies' Q carries a 2 px margin, so fewer poses on these generated shapes
    # are feasible at all: trained 0.62-0.77, random weights 0.09-0.13, starts 0.11-0.23
    # (measured 2026-12-15; with the paper's Q the trained ones reached 0.7-0.9)
    assert after >= 0.6 and after > before + 0.25 and after > control + 0.4, (
        before, after, control)
