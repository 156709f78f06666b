"""The shipped checkpoints (package data) load without network and do their job.

The sample scene is the first scene of our synthetic test split (objects never seen in
training); an untrained GR-ConvNet / GAdaNext / DRLR fails these checks (checked by hand with
random weights: the point lands on the table, the pose collides).
"""

import glob
import json
import os
from importlib import resources

import numpy as np
import pytest

from hybgrax import get_gripper
from hybgrax.cli import main
from hybgrax.imageio import read_mask, sample_scene_paths

CKPT = resources.files("hybgrax") / "checkpoints"


def _success(theta, width, mask, spec):
    from hybgrax.train.gadanext import patch_success
    return bool(np.asarray(patch_success(np.float32([theta]), np.float32([width]),
                                         mask[None], spec))[0])


@pytest.mark.parametrize("gripper", ["3f-v1", "4f-v2"])
def test_predict_on_sample_scene_with_shipped_models(gripper, capsys, tmp_path):
    assert os.path.isdir(CKPT / "grconvnet" / "checkpoints")
    assert os.path.isdir(CKPT / "gadanext" / "checkpoints")
    out = tmp_path / "overlay.png"
    assert main(["predict", "--gripper", gripper, "--json", "--out", str(out)]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out.is_file()
    mask = read_mask(sample_scene_paths()[2])
    ys, xs = np.nonzero(mask)
    # GR-ConvNet's point lies on the object (within 2 px of a mask pixel)
    assert np.min(np.hypot(xs - res["x"], ys - res["y"])) <= 2.0
    from hybgrax.predict import crop_patch
    mpatch, _ = crop_patch(mask[..., None].repeat(3, -1), mask.astype(np.float32),
                           res["x"], res["y"])
    spec = get_gripper(gripper)
    assert _success(np.radians(res["theta_deg"]), res["width_px"], mpatch[..., 0] > 0, spec)


def test_shipped_model_cards_and_sizes():
    total = 0
    for name in ("grconvnet", "gadanext"):
        card = (CKPT / name / "MODEL_CARD.md").read_text()
        assert "command" in card.lower() and "wall" in card.lower()
    for f in glob.glob(str(CKPT / "**" / "*"), recursive=True):
        if os.path.isfile(f):
            total += os.path.getsize(f)
    assert total <= 20 * 2**20, total


def _drlr_success(policy, spec, n=64, seed=7):
    """Last-pose patch success of ``policy`` from uniform starts on n generated shapes."""
    import jax

    from hybgrax.rl.masks import shape_bank
    from hybgrax.rl.refine import refine_policy

    masks = np.asarray(shape_bank(jax.random.key(seed), n)).astype(bool)
    rng = np.random.default_rng(seed)
    th0 = rng.uniform(0, 2 * np.pi, n).astype(np.float32)
    w0 = rng.uniform(float(spec.width_min), float(spec.width_max), n).astype(np.float32)
    r = refine_policy(policy, masks, spec, th0, w0, select="last")
    return float(np.mean(np.asarray(r.feasible))), float(np.mean(np.asarray(r.feasible0)))


@pytest.mark.parametrize("gripper", sorted(os.path.basename(p) for p in
                                           glob.glob(str(CKPT / "drlr" / "*"))))
def test_shipped_drlr_policy_refines_uniform_starts(gripper):
    from hybgrax.rl.checkpointing import load_policy

    policy = load_policy(str(CKPT / "drlr" / gripper))
    assert policy.meta["gripper"] == gripper
    after, before = _drlr_success(policy, get_gripper(gripper))
    # random-weight policies of the same network: 0.22-0.47 (2f, 4 seeds); starts: 0.36
    assert after >= 0.7 and after > before + 0.25, (before, after)
