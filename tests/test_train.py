"""Training: Eq. 7, negative sampling, loss goes down, resume after a kill, data parallel."""

import dataclasses
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from hybgrax import get_gripper
from hybgrax.models.gadanext import GAdaNextConfig
from hybgrax.models.grconvnet import GRConvNet, GRConvNetConfig
from hybgrax.train import common
from hybgrax.train import gadanext as tg
from hybgrax.train import grconvnet as tr
from hybgrax.train.toy_data import synthetic_grasp_images, synthetic_patches

import strict_json


TINY = GAdaNextConfig(dim=8, depths=(1, 1), head_hidden=(16, 8))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def patches():
    return synthetic_patches(16, get_gripper("2f"), seed=0)


def test_eq7_hand_worked():
    ln3 = np.log(3.0)
    logits = jnp.array([[ln3, 0.0, -ln3, 5.0]])
    pos = jnp.array([[True, False, False, False]])  # the 4th slot is in neither set
    neg = jnp.array([[False, True, True, False]])
    want = -np.log(0.75) - (np.log(0.5) + np.log(0.75)) / 2
    np.testing.assert_allclose(tg.eq7_loss(logits, pos, neg), want, rtol=1e-6)
    # means are over the whole batch's sets, not per row
    logits2 = jnp.array([[ln3, 0.0], [0.0, -ln3]])
    pos2, neg2 = jnp.array([[True, False], [True, False]]), jnp.array([[False, True],
                                                                       [False, True]])
    want2 = -(np.log(0.75) + np.log(0.5)) / 2 - (np.log(0.5) + np.log(0.75)) / 2
    np.testing.assert_allclose(tg.eq7_loss(logits2, pos2, neg2), want2, rtol=1e-6)


def test_negatives_are_distinct_and_never_valid_positives():
    pos = jnp.array([[0, 1, 2, 3], [5, 6, 7, 8]], jnp.int32)
    valid = jnp.array([[True, True, True, False], [True, False, True, True]])
    neg = np.asarray(tg.sample_negatives(jax.random.key(3), pos, valid, 12, 8))
    assert neg.shape == (2, 8)
    for row, p, v in zip(neg, np.asarray(pos), np.asarray(valid)):
        assert len(set(row)) == 8 and set(row) <= set(range(12))
        assert not set(row) & set(p[v])
    assert 3 in neg[0] or len(set(range(12)) - {0, 1, 2}) > 8  # invalid slot is a negative


def test_rotate_examples_moves_labels_a_quarter_of_the_rows():
    rgb = jnp.arange(64 * 64 * 3, dtype=jnp.float32).reshape(64, 64, 3)
    pos = jnp.array([0, 11 * 35 + 10, 11 * 9 + 3], jnp.int32)  # (row, col) on (36, 11)
    r, d, p = tg.rotate_examples(jnp.int32(1), rgb, rgb[..., 0], pos, (36, 11))
    np.testing.assert_array_equal(r, np.rot90(np.asarray(rgb)))
    np.testing.assert_array_equal(p, [9 * 11, 8 * 11 + 10, 18 * 11 + 3])


@pytest.mark.slow  # 12-13 s; CI runs it (the fast suite's 10-minute budget)
def test_gadanext_steps_lower_the_loss(patches):
    mesh = common.make_data_mesh()
    # the setting of the resume test below, so both share one compiled step
    model, tx, step = tg.cached_train_step(TINY, 3e-3, mesh, n_neg=8, rotate=True,
                                           grid_shape=patches.grid.shape)
    bank = jnp.asarray(tg.make_mask_bank(patches.specs, patches.grid))
    state = common.replicate(mesh, tg.init_state(model, tx, 0))
    batch = common.shard_batch(mesh, patches.take(np.arange(8)))
    losses = []
    for i in range(12):
        state, m = step(state, batch, bank, jax.random.key(7))  # same negatives, same turns
        losses.append(float(m["loss"]))
    assert losses[-1] < losses[0] - 0.1, losses


def test_grconvnet_steps_lower_the_loss():
    data = synthetic_grasp_images(8, size=32, seed=1)
    model, tx = GRConvNet(GRConvNetConfig(channels=4, res_blocks=1)), optax.adam(3e-3)
    mesh = common.make_data_mesh()
    state = tr.init_state(model, tx, 0, 32)
    step = tr.make_train_step(model, tx, mesh, augment=False)
    batch = common.shard_batch(mesh, data.take(np.arange(8)))
    losses = []
    for i in range(10):
        state, m = step(state, batch, jax.random.key(0))
        losses.append(float(m["loss"]))
    assert losses[-1] < 0.7 * losses[0], losses


_RESUME = textwrap.dedent("""
    import os, signal, sys
    sys.path.insert(0, {root!r})
    from hybgrax import get_gripper, training_grid
    from hybgrax.models.gadanext import GAdaNextConfig
    from hybgrax.train import gadanext as tg
    import numpy as np
    a = np.load(sys.argv[2])
    data = tg.PatchData(rgb=a["rgb"], depth=a["depth"], positives=a["positives"],
                        valid=a["valid"], gripper=a["gripper"], group=a["group"],
                        specs=[get_gripper("2f")], grid=training_grid())
    cfg = tg.GAdaNextTrainConfig(model=GAdaNextConfig(dim=8, depths=(1, 1), head_hidden=(16, 8)),
                                 batch_size=8, num_steps=6, n_neg=8, ckpt_every=2, log_every=1,
                                 eval_every=0, val_fraction=0.0, lr=3e-3)
    def kill(step):
        if step == {kill_at}:
            os.kill(os.getpid(), signal.SIGKILL)
    tg.train_gadanext(cfg, data, sys.argv[1], progress=False, on_step=kill)
""")


@pytest.mark.slow  # 20 s; CI runs it
def test_checkpoint_kill_and_resume_continues(tmp_path, patches):
    killed, fresh = tmp_path / "killed", tmp_path / "fresh"
    script = _RESUME.format(root=ROOT, kill_at=5)
    npz = tmp_path / "patches.npz"
    np.savez(npz, **{k: getattr(patches, k) for k in ("rgb", "depth", "positives", "valid",
                                                       "gripper", "group")})
    r = subprocess.run([sys.executable, "-c", script, str(killed), str(npz)],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == -9, r.stderr[-2000:]
    ck = common.Checkpointer(killed)
    assert ck.latest_step() == 4  # step 5 ran (and was logged) but was never saved
    ck.close()
    assert [rec["step"] for rec in common.MetricsLog(killed / "metrics.jsonl").read()] == \
        [1, 2, 3, 4, 5]
    cfg = tg.GAdaNextTrainConfig(model=TINY, batch_size=8, num_steps=6, n_neg=8, ckpt_every=2,
                                 log_every=1, eval_every=0, val_fraction=0.0, lr=3e-3)
    started = []
    out = tg.train_gadanext(cfg, patches, killed, progress=False, on_step=started.append)
    assert started == [5, 6]  # continued from the saved step 4, did not restart
    recs = common.MetricsLog(killed / "metrics.jsonl").read()
    assert [rec["step"] for rec in recs] == [1, 2, 3, 4, 5, 6]
    ref = tg.train_gadanext(cfg, patches, fresh, progress=False)
    for a, b in zip(jax.tree.leaves(out["state"].params), jax.tree.leaves(ref["state"].params)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    cfg_loaded, params = tg.load_gadanext(killed)
    assert cfg_loaded == TINY
    np.testing.assert_array_equal(jax.tree.leaves(params)[0],
                                  jax.tree.leaves(out["state"].params)[0])


_PARALLEL = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {root!r})
    import jax, jax.numpy as jnp, numpy as np, optax
    from hybgrax import get_gripper, training_grid
    from hybgrax.models.gadanext import GAdaNext, GAdaNextConfig
    from hybgrax.models.grconvnet import GRConvNet, GRConvNetConfig
    from hybgrax.train import common, gadanext as tg, grconvnet as tr
    from hybgrax.train.toy_data import synthetic_grasp_images, synthetic_patches
    assert len(jax.devices()) == 8, jax.devices()
    patches = synthetic_patches(8, get_gripper("3f-v1"), seed=2)
    images = synthetic_grasp_images(8, size=32, seed=2)
    bank = jnp.asarray(tg.make_mask_bank(patches.specs, patches.grid))
    which = sys.argv[1].split(",")
    out = {{}}
    for n in (1, 8):
      out[n] = {{}}
      if "gadanext" in which:
        mesh = common.make_data_mesh(jax.devices()[:n])
        out[n]["devices"] = mesh.devices.size
        model, tx = GAdaNext(GAdaNextConfig(dim=8, depths=(1, 1), head_hidden=(16, 8))), optax.adam(1e-3)
        st = common.replicate(mesh, tg.init_state(model, tx, 0))
        step = tg.make_train_step(model, tx, mesh, n_neg=8, rotate=True, grid_shape=patches.grid.shape)
        b = common.shard_batch(mesh, patches.take(np.arange(8)))
        ga = []
        for i in range(2):
            st, m = step(st, b, common.replicate(mesh, bank), common.step_key(0, i))
            ga.append(float(m["loss"]))
        out[n]["gadanext"] = ga
        out[n]["sharded_over"] = len(b["rgb"].sharding.device_set)
      if "grconvnet" in which:
        mesh = common.make_data_mesh(jax.devices()[:n])
        model, tx = GRConvNet(GRConvNetConfig(channels=4, res_blocks=1)), optax.adam(1e-3)
        st2 = common.replicate(mesh, tr.init_state(model, tx, 0, 32))
        step2 = tr.make_train_step(model, tx, mesh, augment=True)
        b2 = common.shard_batch(mesh, images.take(np.arange(8)))
        gr = []
        for i in range(2):
            st2, m = step2(st2, b2, common.step_key(0, i))
            gr.append(float(m["loss"]))
        out[n]["grconvnet"] = gr
        out[n]["sharded_over"] = len(b2["rgb"].sharding.device_set)
    print(json.dumps(out))
""")


def _parallel(which):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=8",
               JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", _PARALLEL.format(root=ROOT), which],
                       capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    out = strict_json.loads(r.stdout.strip().splitlines()[-1])
    assert out["8"]["sharded_over"] == 8 and out["1"]["sharded_over"] == 1
    for k in which.split(","):
        np.testing.assert_allclose(out["8"][k], out["1"][k], rtol=1e-4, err_msg=k)
        assert out["8"][k][1] != out["8"][k][0]  # the second step saw updated params


@pytest.mark.slow  # 16 s; CI runs it, with the GR-ConvNet one
def test_eight_devices_equal_one_device():
    _parallel("gadanext")


@pytest.mark.slow
def test_eight_devices_equal_one_device_grconvnet():
    _parallel("grconvnet")


def test_a_damaged_latest_checkpoint_falls_back_to_the_previous_one(tmp_path, patches):
    """Truncating a data file of the newest step costs one checkpoint interval: resume warns
    once and continues from the step before; a step asked for by number is an error naming it."""
    import warnings

    cfg = tg.GAdaNextTrainConfig(model=TINY, batch_size=8, num_steps=4, n_neg=8, ckpt_every=2,
                                 log_every=1, eval_every=0, val_fraction=0.0, lr=3e-3)
    tg.train_gadanext(cfg, patches, tmp_path, progress=False)
    files = sorted(f for f in (tmp_path / "checkpoints" / "4").rglob("*")
                   if f.is_file() and f.stat().st_size > 64 and "state" in str(f))
    assert files
    for f in files:  # every data file of the newest state: damage it for sure
        f.write_bytes(f.read_bytes()[:16])
    started = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tg.train_gadanext(dataclasses.replace(cfg, num_steps=6), patches, tmp_path,
                          progress=False, on_step=started.append)
    assert started == [3, 4, 5, 6]  # from step 2
    said = [str(w.message) for w in caught if "damaged checkpoint" in str(w.message)]
    assert len(said) == 1 and "/4" in said[0]
    ck = common.Checkpointer(tmp_path)
    try:
        assert ck.latest_step() == 6
    finally:
        ck.close()


def test_resume_reads_a_saved_model_config_written_before_a_field_existed(tmp_path, patches):
    """A workdir whose saved model config lacks a field added since (the shipped GAdaNext's
    step-1000 config predates ``arch``) resumes with that field's default; a saved config of
    another model (another width, or a field this code does not know) is still refused."""
    import json

    cfg = tg.GAdaNextTrainConfig(model=TINY, batch_size=8, num_steps=2, n_neg=8, ckpt_every=2,
                                 log_every=1, eval_every=0, val_fraction=0.0, lr=3e-3)
    tg.train_gadanext(cfg, patches, tmp_path, progress=False)
    meta = tmp_path / "checkpoints" / "2" / "config" / "metadata"
    saved = json.loads(meta.read_text())

    def write(model):
        meta.write_text(json.dumps({**saved, "model": model}))

    old = {k: v for k, v in saved["model"].items() if k != "arch"}
    assert len(old) == len(saved["model"]) - 1  # the field was there to drop
    for bad in ({**old, "dim": TINY.dim + 8}, {**saved["model"], "colour": "red"}):
        write(bad)
        with pytest.raises(ValueError, match="different model"):
            tg.train_gadanext(dataclasses.replace(cfg, num_steps=3), patches, tmp_path,
                              progress=False)
    write(old)
    started = []
    tg.train_gadanext(dataclasses.replace(cfg, num_steps=4), patches, tmp_path,
                      progress=False, on_step=started.append)
    assert started == [3, 4]  # resumed from step 2, not refused, not restarted


def test_checkpoint_fallback_names_the_step_it_tries_and_says_why_in_a_few_words(tmp_path):
    """A deleted ``state/`` of the newest step: one warning naming it and the step tried next;
    every step damaged: no "trying" on the last, one error naming every step and the last
    reason; orbax's multi-KB messages cut at a word boundary."""
    import shutil
    import warnings

    like = {"w": np.arange(3, dtype=np.float32)}
    ck = common.Checkpointer(tmp_path)
    try:
        for step in (1, 2):
            ck.save({"w": like["w"] * step}, {"step": step}, step=step)
        ck.wait()
    finally:
        ck.close()
    shutil.rmtree(tmp_path / "checkpoints" / "2" / "state")
    ck = common.Checkpointer(tmp_path)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            state, config = ck.restore(like)
        assert config == {"step": 1} and np.array_equal(state["w"], like["w"])
        said = [str(w.message) for w in caught if "damaged" in str(w.message)]
        assert len(said) == 1 and said[0].startswith(f"{tmp_path / 'checkpoints' / '2'}: "
                                                     "damaged checkpoint (")
        assert said[0].endswith("); trying step 1") and len(said[0]) < 300 + len(str(tmp_path))
        shutil.rmtree(tmp_path / "checkpoints" / "1" / "state")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with pytest.raises(ValueError) as e:
                ck.restore(like)
        assert [str(w.message) for w in caught if "damaged" in str(w.message)] == [
            said[0]]  # the last step gets no "trying"
        msg = str(e.value)
        assert msg.startswith(f"{tmp_path / 'checkpoints'}: no intact checkpoint (steps 2, 1 "
                              "are all damaged; step 1: ") and "\n" not in msg
    finally:
        ck.close()
    assert common._first_words("short\nsecond line") == "short"
    long = "word " * 100
    cut = common._first_words(long)
    assert cut.endswith("word …") and len(cut) <= 162 and "  " not in cut
    assert common._first_words("x" * 500) == "x" * 160 + " …"  # no space: cut at the limit
    assert common._first_words("") == ""


def test_patch_success_fails_on_a_single_pixel_of_overlap():
    """DESIGN.md: the open footprint must miss the object entirely; one object pixel under a
    finger is a failure, the same mask without it a success."""
    from hybgrax.grippers import get_gripper
    from hybgrax.render import render_pose

    spec = get_gripper("2f")
    theta, width = jnp.float32(0.0), jnp.float32(21.0)
    open_fp, sweep = (np.asarray(m) for m in render_pose(spec, theta, width, 64))
    obj = np.zeros((64, 64), bool)
    obj[28:36, 28:36] = True  # an 8 px block between the fingers: the sweep touches it
    assert not (obj & open_fp).any() and (obj & sweep).any()
    rows, cols = np.nonzero(open_fp)
    touching = obj.copy()
    touching[rows[0], cols[0]] = True  # one pixel under a finger
    ok = tg.patch_success(jnp.stack([theta, theta]), jnp.stack([width, width]),
                          jnp.asarray(np.stack([obj, touching])), spec)
    assert np.asarray(ok).tolist() == [True, False]


@pytest.mark.slow  # 14 s; CI runs it
def test_grconvnet_init_starts_from_another_workdirs_weights(tmp_path):
    """``--init``: a fresh run starts from the given weights (lr 0 keeps them exactly); a model
    of another width is refused by name."""
    data = synthetic_grasp_images(8, size=32, seed=1)
    small = GRConvNetConfig(channels=4, res_blocks=1)
    cfg = tr.GRConvNetTrainConfig(model=small, batch_size=4, num_steps=2, ckpt_every=2,
                                  log_every=1, eval_every=0, val_fraction=0.0, lr=3e-3)
    tr.train_grconvnet(cfg, data, tmp_path / "a", progress=False)
    _, base = tr.load_grconvnet(tmp_path / "a")
    tuned = tr.train_grconvnet(dataclasses.replace(cfg, lr=0.0, seed=5), data, tmp_path / "b",
                               progress=False, init=tmp_path / "a")
    for x, y in zip(jax.tree.leaves(base["params"]), jax.tree.leaves(tuned["state"].params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    fresh = tr.train_grconvnet(dataclasses.replace(cfg, lr=0.0, seed=5), data, tmp_path / "c",
                               progress=False)
    assert not all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(
        jax.tree.leaves(base["params"]), jax.tree.leaves(fresh["state"].params)))
    wide = dataclasses.replace(cfg, model=GRConvNetConfig(channels=8, res_blocks=1))
    with pytest.raises(ValueError, match="--channels"):
        tr.train_grconvnet(wide, data, tmp_path / "d", progress=False, init=tmp_path / "a")


def test_grasp_data_concat_repads_rectangles_and_refuses_mixed_sizes():
    a, b = synthetic_grasp_images(3, size=32, seed=1), synthetic_grasp_images(2, size=32, seed=2)
    b = tr.GraspData(rgb=b.rgb, depth=b.depth, rects=np.concatenate([b.rects] * 2, 1),
                     valid=np.concatenate([b.valid, np.zeros_like(b.valid)], 1))
    c = tr.GraspData.concat([a, b])
    assert len(c) == 5 and c.rects.shape[1] == b.rects.shape[1]
    np.testing.assert_array_equal(c.rects[:3, :a.rects.shape[1]], a.rects)
    np.testing.assert_array_equal(c.valid[:3, :a.valid.shape[1]], a.valid)
    assert not c.valid[:3, a.valid.shape[1]:].any() and not c.rects[:3, a.rects.shape[1]:].any()
    np.testing.assert_array_equal(c.rgb[3:], b.rgb)
    with pytest.raises(ValueError, match="sizes"):
        tr.GraspData.concat([a, synthetic_grasp_images(1, size=48, seed=0)])


def test_maps_loss_scores_angle_and_width_on_grasp_pixels_only():
    """The original (default) loss averages every map over every pixel; masked: quality over
    every pixel, cos/sin/width over the target's grasp pixels (NumPy by hand), where a wrong
    angle off the grasp pixels costs nothing and on them it does."""
    rng = np.random.default_rng(0)
    shape = (2, 6, 5)
    target = {n: np.zeros(shape, np.float32) for n in tr.MAPS}
    hit = rng.random(shape) < 0.2
    target["quality"][hit] = 1.0
    target["cos"][hit], target["sin"][hit] = 0.6, -0.8
    target["width"][hit] = 0.3
    pred = {n: rng.normal(0, 0.7, shape).astype(np.float32) for n in tr.MAPS}

    def huber(a, b):
        d = np.abs(a - b)
        return np.where(d <= 1, 0.5 * d * d, d - 0.5)

    want = huber(pred["quality"], target["quality"]).mean() + sum(
        huber(pred[n], target[n])[hit].sum() / hit.sum() for n in ("cos", "sin", "width"))
    assert float(tr.maps_loss(pred, target, masked=True)) == pytest.approx(want, rel=1e-5)
    plain = sum(huber(pred[n], target[n]).mean() for n in tr.MAPS)
    assert float(tr.maps_loss(pred, target)) == pytest.approx(plain, rel=1e-5)
    off = {**pred, "cos": np.where(hit, pred["cos"], 5.0).astype(np.float32)}
    assert float(tr.maps_loss(off, target, masked=True)) == pytest.approx(want, rel=1e-5)
    assert float(tr.maps_loss(off, target)) > plain + 1.0
    on = {**pred, "cos": np.where(hit, 5.0, pred["cos"]).astype(np.float32)}
    assert float(tr.maps_loss(on, target, masked=True)) > want + 1.0
    q = huber(pred["quality"], target["quality"]).mean()
    assert float(tr.maps_loss(pred, target, masked=True, weight=0.1)) == pytest.approx(
        q + 0.1 * (want - q), rel=1e-5)


def test_cosine_lr_factor_scales_adams_step_as_a_smaller_rate_would():
    """``lr_schedule="cosine"``: the factor is ½(1 + cos(π t / T)) (NumPy), and a step scaled
    by f moves the parameters as Adam at rate f·lr would (so the two schedules share one
    optimiser state); an unknown schedule is refused by name."""
    f = tr.lr_factor("cosine", 8)
    t = np.arange(10)
    np.testing.assert_allclose([float(f(jnp.int32(s))) for s in t],
                               0.5 * (1 + np.cos(np.pi * np.minimum(t, 8) / 8)), atol=1e-6)
    assert tr.lr_factor("constant", 8) is None
    data = synthetic_grasp_images(4, size=32, seed=1)
    model = GRConvNet(GRConvNetConfig(channels=4, res_blocks=1))
    mesh = common.make_data_mesh()
    batch = common.shard_batch(mesh, data.take(np.arange(4)))
    after = {}
    for name, lr, scale in [("scaled", 1e-2, lambda s: 0.25), ("smaller", 2.5e-3, None),
                            ("full", 1e-2, None)]:
        tx = optax.adam(lr)
        state = tr.init_state(model, tx, 0, 32)
        step = tr.make_train_step(model, tx, mesh, augment=False, lr_scale=scale)
        for _ in range(2):
            state, _ = step(state, batch, jax.random.key(0))
        after[name] = jax.tree.leaves(jax.device_get(state.params))
    for a, b in zip(after["scaled"], after["smaller"]):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    assert not all(np.allclose(a, b) for a, b in zip(after["scaled"], after["full"]))
    with pytest.raises(ValueError, match="lr_schedule"):
        tr.GRConvNetTrainConfig(lr_schedule="linear")
