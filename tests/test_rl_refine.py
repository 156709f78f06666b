"""DRLR masks (generator, loader), refine, policy save/load, CLI wiring."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybgrax.grippers import get_gripper
from hybgrax.quality import QParams, score_pose
from hybgrax.rl.io import load_mask_set, load_policy, save_policy
from hybgrax.rl.env import apply_action, pose_frame_and_terms
from hybgrax.rl.masks import shape_bank, split_indices
from hybgrax.rl.networks import make_network
from hybgrax.rl.refine import refine

import strict_json


def test_shape_bank_is_deterministic_and_varied():
    a = shape_bank(jax.random.key(7), 16)
    b = shape_bank(jax.random.key(7), 16)
    c = shape_bank(jax.random.key(8), 16)
    assert a.shape == (16, 64, 64) and a.dtype == bool
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    area = a.reshape(16, -1).mean(axis=1)
    assert area.min() > 0.005 and area.max() < 0.6 and len(np.unique(area)) > 10


def test_load_mask_set_dir_and_schema(tmp_path):
    m = shape_bank(jax.random.key(0), 5)
    np.save(tmp_path / "a.npy", m[0])
    np.savez(tmp_path / "b.npz", masks=m[1:3], label_thetas=np.zeros((2, 3), np.float32),
             label_widths=np.full((2, 3), 20.0, np.float32), label_valid=np.ones((2, 3), bool))
    np.savez(tmp_path / "c.npz", x=m[3:5].astype(np.uint8))
    s = load_mask_set(str(tmp_path))
    np.testing.assert_array_equal(s.masks, m[[0, 1, 2, 3, 4]])
    assert s.label_thetas is None  # not every file carries labels
    one = load_mask_set(str(tmp_path / "b.npz"), gripper="2f")
    assert one.label_widths.shape == (2, 3) and one.label_valid.all()
    np.save(tmp_path / "bad.npy", np.full((64, 64), 3, np.uint8))
    with pytest.raises(ValueError, match="bool or 0/1"):
        load_mask_set(str(tmp_path))
    with pytest.raises(FileNotFoundError):
        load_mask_set(str(tmp_path / "nope"))
    tr, te = split_indices(50, 0.1, seed=1)
    assert len(te) == 5 and not set(tr) & set(te) and sorted([*tr, *te]) == list(range(50))


@pytest.fixture(scope="module")
def policy():
    net = make_network("patch", embed=8, hidden=16)
    params = net.init(jax.random.key(0), jnp.zeros((1, 64, 64, 3), jnp.uint8))
    return net, params


def _shipped_policy():
    from importlib import resources

    pol = load_policy(str(resources.files("hybgrax") / "checkpoints" / "drlr" / "3f-v1"))
    return pol.network, pol.params, pol.steps


@pytest.mark.parametrize("select,steps", [("best", 7), ("last", 7), ("best", "shipped")])
def test_refine_returns_best_or_last_visited_pose(policy, select, steps):
    """Against a by-hand replay of every step. With the shipped 3f-v1 policy over its 100
    steps the greedy rollouts enter their cycles and ``refine`` stops early (``steps_run``),
    yet returns the pose the full replay picks, some found well after the start."""
    net, params = policy
    if steps == "shipped":
        net, params, steps = _shipped_policy()
    spec = get_gripper("3f-v1")
    n = 16
    masks = jnp.asarray(shape_bank(jax.random.key(1), n))
    th0 = jnp.linspace(0, 3, n)
    w0 = jnp.linspace(10.0, 40.0, n)
    res = refine(params, masks, spec, th0, w0, network=net, steps=steps, select=select)
    # Replay the greedy rollout by hand, one jitted step at a time.
    frame = jax.jit(jax.vmap(lambda m, t, ww: pose_frame_and_terms(m, spec, t, ww, QParams())[0]))
    q_of = jax.jit(jax.vmap(lambda m, t, ww: score_pose(m, spec, t, ww).q))
    act = jax.jit(lambda f: jnp.argmax(net.apply(params, f)[0], -1))
    frames = jnp.repeat(frame(masks, th0, w0)[..., None], 3, -1)
    th, w = th0, w0
    qs = [np.asarray(q_of(masks, th, w))]
    poses = [(np.asarray(th), np.asarray(w))]
    for _ in range(steps):
        th, w = apply_action(th, w, act(frames), np.radians(5.0), 2.0, 9.0, 49.0)
        frames = jnp.concatenate([frames[..., 1:], frame(masks, th, w)[..., None]], -1)
        qs.append(np.asarray(q_of(masks, th, w)))
        poses.append((np.asarray(th), np.asarray(w)))
    qs = np.stack(qs)
    pick = np.argmax(qs, axis=0) if select == "best" else np.full(n, steps)
    for i in range(n):
        assert float(res.theta[i]) == pytest.approx(poses[pick[i]][0][i], abs=1e-5)
        assert float(res.width[i]) == pytest.approx(poses[pick[i]][1][i])
        assert float(res.q[i]) == pytest.approx(qs[pick[i], i], abs=1e-3)
    if select == "best":
        assert (np.asarray(res.q) >= np.asarray(res.q0)).all()
        np.testing.assert_array_equal(res.best_step, pick)
    if steps == 100:
        assert int(res.steps_run[0]) < steps and pick.max() >= 8, (res.steps_run, pick)


def test_policy_roundtrip(tmp_path, policy):
    net, params = policy
    meta = {"network": "patch", "net_kwargs": {"embed": 8, "hidden": 16}, "dtheta_deg": 5.0,
            "dw": 2.0, "q_params": {"lam1": 1.0, "lam2": 0.002, "lam3": 0.02, "lam4": 0.1,
                                    "r1": 50.0}, "max_steps_in_episode": 100, "gripper": "2f"}
    save_policy(str(tmp_path), params, meta)
    pol = load_policy(str(tmp_path))
    for a, b in zip(jax.tree.leaves(pol.params), jax.tree.leaves(params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert pol.network == net and pol.steps == 100 and pol.dw == 2.0
    with pytest.raises(ValueError, match="lacks"):
        save_policy(str(tmp_path), params, {"network": "patch"})
    # weights of another width than policy.json says: refused, naming the file and the array
    # (the structure is built abstractly, so from_bytes alone would not notice)
    meta["net_kwargs"]["hidden"] = 24
    save_policy(str(tmp_path / "wide"), params, meta)
    with pytest.raises(ValueError, match=r"wide/policy.msgpack: .* is float32\(.*\), the "
                                         r"network in policy.json needs float32"):
        load_policy(str(tmp_path / "wide"))


def test_cli_has_train_drlr():
    from hybgrax.cli import build_parser

    args = build_parser().parse_args(["train", "drlr", "--gripper", "2f", "--workdir", "w",
                                      "--seeds", "3"])
    assert args.model == "drlr" and args.seeds == 3 and args.data == "shapes"


@pytest.mark.slow
def test_cli_train_drlr_tiny_run(tmp_path, capsys):
    from hybgrax.cli import main

    wd = tmp_path / "w"
    argv = ["train", "drlr", "--data", "shapes:40", "--gripper", "2f", "--workdir", str(wd),
            "--updates", "2", "--num-envs", "8", "--num-steps", "8", "--epochs", "1",
            "--minibatches", "2", "--chunk", "1", "--embed", "8", "--hidden", "16",
            "--eval-starts", "1", "--no-progress"]
    assert main(argv) == 0
    pol = load_policy(str(wd / "policy"))
    assert pol.meta["card"]["eval"]["weak_labels"]["n"] == 4
    capsys.readouterr()
    assert main(argv + ["--json"]) == 0  # resumes: nothing left to train, evaluates again
    out = capsys.readouterr().out.strip().splitlines()
    d = strict_json.loads(out[-1])  # one strict-JSON object and no text before it
    assert len(out) == 1 and d["eval"]["weak_labels"]["n"] == 4 and d["gripper"] == "2f"
    assert main(["train", "drlr", "--data", str(tmp_path / "none"), "--gripper", "2f",
                 "--workdir", str(wd)]) == 2


def test_shape_bank_prefix_stable():
    np.testing.assert_array_equal(shape_bank(jax.random.key(2), 70)[:5],
                                  shape_bank(jax.random.key(2), 5))
