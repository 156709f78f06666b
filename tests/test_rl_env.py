"""DRLR environment: step for step against the NumPy port, auto-reset, truncation, starts."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import q_np, random_blob_masks, render_pose_np, spec_to_np

from hybgrax.grippers import get_gripper
from hybgrax.quality import QParams, score_pose
from hybgrax.rl.env import (RefineEnv, make_env_params, pose_frame, pose_frame_and_terms,
                            sample_initial_pose)
from hybgrax.rl.masks import shape_bank
from hybgrax.rl.np_env import NumpyRefineEnv

MAX_STEPS = 12


@pytest.fixture(scope="module")
def masks():
    return shape_bank(jax.random.key(3), 24)


@pytest.mark.parametrize("gripper", ["2f", "3f-v2"])
def test_step_matches_numpy_reference(masks, gripper):
    spec = get_gripper(gripper)
    params = make_env_params(masks, spec, max_steps_in_episode=MAX_STEPS, uniform_prob=0.3)
    env = RefineEnv()
    ref = NumpyRefineEnv(params)
    step = jax.jit(env.step)
    obs, state = jax.jit(env.reset)(jax.random.key(11), params)
    ref_obs = ref.reset_to(int(state.mask_idx), float(state.theta), float(state.width))
    np.testing.assert_array_equal(np.asarray(obs), ref_obs)
    actions = np.random.default_rng(0).integers(0, 4, 2 * MAX_STEPS + 5)
    keys = jax.random.split(jax.random.key(12), len(actions))
    resets = 0
    for t, (a, k) in enumerate(zip(actions, keys)):
        obs, state, reward, term, trunc, info = step(k, state, int(a), params)
        r_obs, r_reward, r_term, r_trunc, r_info = ref.step(int(a))
        assert bool(term) is False and bool(trunc) == r_trunc, t
        np.testing.assert_allclose(float(reward), r_reward, atol=2e-4, err_msg=f"step {t}")
        assert bool(info["feasible"]) == r_info["feasible"]
        np.testing.assert_allclose(float(info["q"]), r_info["q"], atol=1e-3)
        np.testing.assert_array_equal(np.asarray(info["final_observation"]), r_obs)
        if r_trunc:  # auto-reset: a fresh episode at a new start, frames all equal
            resets += 1
            assert int(state.time) == 0
            f = np.asarray(obs)
            assert (f[..., 0] == f[..., 2]).all() and (f[..., 1] == f[..., 2]).all()
            r_obs = ref.reset_to(int(state.mask_idx), float(state.theta), float(state.width))
            np.testing.assert_array_equal(np.asarray(obs), r_obs)
        else:
            assert int(state.time) == ref.t
            np.testing.assert_allclose(float(state.theta), ref.theta, atol=1e-6)
            assert float(state.width) == ref.width
            np.testing.assert_array_equal(np.asarray(obs), r_obs)
    assert resets == 2


def test_frame_and_q_match_score_pose_and_reference():
    masks = random_blob_masks(6, 64, seed=5)
    spec = get_gripper("4f-v1")
    fingers, palm, close = spec_to_np(spec)
    rng = np.random.default_rng(1)
    for m in masks:
        th, w = float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(9, 49))
        frame, terms = pose_frame_and_terms(jnp.asarray(m), spec, th, w, QParams())
        direct = score_pose(m, spec, th, w)
        assert float(terms.q) == pytest.approx(float(direct.q), abs=1e-4)
        assert bool(terms.feasible) == bool(direct.feasible)
        np.testing.assert_array_equal(np.asarray(frame), np.asarray(pose_frame(m, spec, th, w)))
        o, s = render_pose_np(fingers, palm, close, th, w)
        q, feas, *_ = q_np(m, o, s, w)
        assert float(terms.q) == pytest.approx(q, abs=1e-3) and bool(terms.feasible) == feas
        np.testing.assert_array_equal(np.asarray(frame), m.astype(np.uint8) + 2 * o)


def test_truncation_at_episode_limit_under_vmap(masks):
    params = make_env_params(masks, get_gripper("2f"), max_steps_in_episode=5)
    env = RefineEnv()
    n = 8
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(0), n),
                                                        params)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    truncs = []
    for t in range(11):
        obs, state, r, term, trunc, _ = step(jax.random.split(jax.random.key(t), n), state,
                                             jnp.full(n, t % 4), params)
        truncs.append(np.asarray(trunc))
        assert not np.asarray(term).any()
    truncs = np.stack(truncs)
    np.testing.assert_array_equal(truncs.any(axis=1), [t in (4, 9) for t in range(11)])
    assert truncs[[4, 9]].all()
    assert (np.asarray(state.time) == 1).all()


def test_initial_pose_distribution(masks):
    spec = get_gripper("2f")
    base = make_env_params(masks, spec, sigma_theta=0.0, sigma_w=0.0)
    keys = jax.random.split(jax.random.key(1), 256)
    idx = jnp.arange(256) % masks.shape[0]
    draw = jax.jit(jax.vmap(sample_initial_pose, in_axes=(0, None, 0)))
    th, w = (np.asarray(v) for v in draw(keys, base, idx))
    lab_t, lab_w = np.asarray(base.init_thetas), np.asarray(base.init_widths)
    valid = np.asarray(base.init_valid)
    for i, (t, ww) in enumerate(zip(th, w)):  # without noise: exactly one of the valid labels
        j = int(idx[i])
        hits = valid[j] & np.isclose(lab_t[j], t, atol=1e-5) & np.isclose(lab_w[j], ww)
        assert hits.any() or not valid[j].any()
    uni = base.replace(uniform_prob=1.0)
    th, w = (np.asarray(v) for v in draw(keys, uni, idx))
    assert th.min() >= 0 and th.max() < 2 * math.pi and abs(th.mean() - math.pi) < 0.4
    assert w.min() >= 9 and w.max() <= 49 and w.std() > 8
    noisy = make_env_params(masks, spec)
    th, w = (np.asarray(v) for v in draw(keys, noisy, idx))
    assert 9 <= w.min() and w.max() <= 49 and len(np.unique(th)) > 200


def test_gymnax_api_and_spaces():
    env = RefineEnv()
    params = env.default_params
    obs, state = env.reset(jax.random.key(0), params)
    assert obs.shape == (64, 64, 3) and obs.dtype == jnp.uint8
    assert env.observation_space(params).contains(obs)
    assert env.num_actions == 4 and env.action_space(params).n == 4
    out = env.step(jax.random.key(1), state, 2, params)
    assert len(out) == 6 and {"q", "feasible", "final_observation"} <= set(out[5])
    # never terminated (episodes end by truncation only), even at the step limit
    late = state.replace(time=jnp.int32(params.max_steps_in_episode))
    assert env.is_terminated(late, params).dtype == jnp.bool_
    assert not bool(env.is_terminated(state, params)) and not bool(env.is_terminated(late, params))
    assert env.name == "DRLR-Refine"
    space = env.observation_space(params)
    assert space.shape == (64, 64, 3) and space.dtype == jnp.uint8
    assert (space.low, space.high) == (0, 3)


def test_pose_frame_is_uint8_object_plus_twice_the_footprint(masks):
    """Mutation run (issue 15): the frame's dtype was unchecked (``pose_frame`` is the
    observation's definition, and the observation space is uint8 in {0, 1, 2, 3})."""
    from hybgrax.render import render_open

    spec = get_gripper("3f-v1")
    f = jax.jit(pose_frame)(masks[3], spec, 0.7, 25.0)
    assert f.dtype == jnp.uint8 and set(np.unique(np.asarray(f))) <= {0, 1, 2, 3}
    grip = np.asarray(render_open(spec, 0.7, 25.0, masks.shape[-1]))
    np.testing.assert_array_equal(np.asarray(f), np.asarray(masks[3], np.uint8) + 2 * grip)


def test_resets_draw_every_mask_and_envs_compare_by_size(masks):
    """Mutation run: a reset that always took mask 0 (``u / n`` for ``u · n``) and an
    equality that ignored the type went unnoticed. 200 resets over 24 masks draw each one
    (the chance that a uniform draw misses one is 24 · (23/24)^200 ≈ 5e-3, seeded here);
    envs are equal (and hash equal, for jit) exactly when of the same type and size."""
    spec = get_gripper("2f")
    params = make_env_params(masks, spec, max_steps_in_episode=MAX_STEPS)
    env = RefineEnv()
    _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(
        jax.random.split(jax.random.key(5), 200), params)
    counts = np.bincount(np.asarray(states.mask_idx), minlength=len(masks))
    assert len(counts) == len(masks) and counts.min() >= 1, counts
    assert RefineEnv(64) == RefineEnv(64) and hash(RefineEnv(64)) == hash(RefineEnv(64))
    assert RefineEnv(64) != RefineEnv(32) and RefineEnv(64) != "RefineEnv"


def test_initial_poses_of_the_wrong_shape_are_named(masks):
    spec = get_gripper("2f")
    n = len(masks)
    with pytest.raises(ValueError, match=rf"initial poses must be \(N, K\) with N = {n}, got "
                                         rf"\(3, 2\), \(3, 2\), \(3, 2\)"):
        make_env_params(masks, spec, init_thetas=np.zeros((3, 2)), init_widths=np.zeros((3, 2)))


def test_widths_stay_in_range_at_both_ends(masks):
    """Mutation run: the upper clip of a width step (``apply_action`` and the env's step)
    could be removed unnoticed. +dw at w_max and −dw at w_min stay put; θ wraps."""
    from hybgrax.rl.mdp import apply_action

    th, w = apply_action(jnp.float32(6.2), jnp.float32(49.0), jnp.int32(2), 0.2, 2.0, 9.0, 49.0)
    assert float(w) == 49.0 and float(th) == pytest.approx(6.2)
    _, w = apply_action(0.0, 9.0, 3, 0.2, 2.0, 9.0, 49.0)
    assert float(w) == 9.0
    th, _ = apply_action(6.2, 20.0, 0, 0.2, 2.0, 9.0, 49.0)
    assert float(th) == pytest.approx(6.4 - 2 * math.pi, abs=1e-5)
    params = make_env_params(masks[:2], get_gripper("2f"), dw=4.0)
    env = RefineEnv()
    _, state = env.reset_to(params, 0, 1.0, 47.0)
    _, state, *_ = env.step_env(jax.random.key(0), state, 2, params)
    assert float(state.width) == 49.0
    _, state = env.reset_to(params, 0, 1.0, 11)  # a Python int: the state is float32 anyway
    assert state.width.dtype == jnp.float32 and state.theta.dtype == jnp.float32
    _, state, *_ = env.step_env(jax.random.key(0), state, 3, params)
    assert float(state.width) == 9.0


def test_step_info_reports_the_new_and_the_initial_pose(masks):
    spec = get_gripper("2f")
    params = make_env_params(masks[:2], spec)
    env = RefineEnv()
    _, s0 = env.reset_to(params, 1, 0.5, 20.0)
    _, s1, reward, term, info = env.step_env(jax.random.key(0), s0, 2, params)
    assert set(info) == {"q", "feasible", "q0", "feasible0"}
    q1 = score_pose(masks[1], spec, s1.theta, s1.width, params.q_params)
    assert float(info["q"]) == pytest.approx(float(q1.q), abs=1e-6)
    assert bool(info["feasible"]) == bool(q1.feasible)
    assert float(info["q0"]) == float(s0.q) and bool(info["feasible0"]) == bool(s0.feasible0)
    assert float(reward) == pytest.approx(params.reward_scale * (float(q1.q) - float(s0.q)),
                                          abs=1e-7)


def test_label_starts_carry_their_noise_and_a_single_label_is_used(masks):
    """Mutation run: σ_w · noise → σ_w / noise, and "uniform when exactly one label is valid"
    for "when none is", went unnoticed (the distribution test ran without noise)."""
    spec = get_gripper("2f")
    n = 2000
    thetas = np.full((1, 3), 1.0, np.float32)
    widths = np.full((1, 3), 29.0, np.float32)
    one = np.array([[False, True, False]])  # exactly one valid label
    params = make_env_params(masks[:1], spec, init_thetas=thetas, init_widths=widths,
                             init_valid=one, sigma_theta=0.1, sigma_w=3.0, uniform_prob=0.0)
    draw = jax.jit(jax.vmap(sample_initial_pose, in_axes=(0, None, None)))
    th, w = (np.asarray(v) for v in draw(jax.random.split(jax.random.key(2), n), params, 0))
    assert abs(w.mean() - 29.0) < 0.3 and 2.7 < w.std() < 3.3  # N(29, 3²), far from the clips
    assert abs(th.mean() - 1.0) < 0.02 and 0.09 < th.std() < 0.11
    ints = make_env_params(masks[:1], spec, init_thetas=thetas, init_widths=widths,
                           init_valid=np.array([[0, 1, 0]]))
    assert ints.init_valid.dtype == jnp.bool_


def test_pose_frame_at_another_patch_size():
    from hybgrax.render import render_open

    spec = get_gripper("2f")
    mask = np.zeros((48, 48), bool)
    mask[20:28, 18:30] = True
    f = np.asarray(pose_frame(jnp.asarray(mask), spec, 0.3, 21.0))
    grip = np.asarray(render_open(spec, 0.3, 21.0, 48))
    assert f.shape == (48, 48)
    np.testing.assert_array_equal(f, mask.astype(np.uint8) + 2 * grip)


def test_default_params_are_64_shapes_at_the_envs_size():
    """Mutation run: the built-in bank's size argument dropped (every env got 64 px masks)
    and its count went unchecked."""
    env = RefineEnv(32)
    params = env.default_params
    assert params.masks.shape == (64, 32, 32) and params.masks.dtype == jnp.bool_
    assert float(params.width_max) == float(get_gripper("2f").width_max)
    assert env.default_params is params  # cached per size
    obs, _ = env.reset(jax.random.key(0), params)
    assert obs.shape == (32, 32, 3)


def test_initial_pose_draws_cover_every_valid_label_and_are_independent(masks):
    """Mutation run (the full one): which label is drawn (``u · n`` → ``u / n``, the last one
    never, an invalid one for ``>=``), independence of the draws (θ and w sharing one random
    number), the uniform law's mean, the uniform share and "no valid label → uniform" were
    not pinned. 4000 draws per law, seeded."""
    spec = get_gripper("2f")
    n = 4000
    keys = jax.random.split(jax.random.key(7), n)
    draw = jax.jit(jax.vmap(sample_initial_pose, in_axes=(0, None, None)))

    def law(valid, **kw):
        p = make_env_params(masks[:1], spec, init_thetas=np.array([[0.5, 5.0, 1.5, 2.5]]),
                            init_widths=np.array([[15.0, 40.0, 25.0, 35.0]]),
                            init_valid=np.array([valid]), **kw)
        return (np.asarray(v) for v in draw(keys, p, 0))

    th, w = law([True, False, True, True], sigma_theta=0.0, sigma_w=0.0)
    slot = np.array([{0.5: 0, 5.0: 1, 1.5: 2, 2.5: 3}[round(float(t), 4)] for t in th])
    np.testing.assert_allclose(w, np.array([15.0, 40.0, 25.0, 35.0])[slot])  # one slot's pair
    share = np.bincount(slot, minlength=4) / n
    assert share[1] == 0 and np.all(np.abs(share[[0, 2, 3]] - 1 / 3) < 0.04), share
    th, w = law([True] * 4, uniform_prob=1.0)
    assert abs(th.mean() - math.pi) < 0.1 and abs(w.mean() - 29.0) < 0.8  # U[0, 2π) × U[9, 49]
    assert abs(np.corrcoef(th, w)[0, 1]) < 0.06
    th, w = law([False, True, False, False], sigma_theta=0.1, sigma_w=3.0)
    assert abs(np.corrcoef(th - 5.0, w - 40.0)[0, 1]) < 0.06  # independent noises
    th, w = law([False, True, False, False], sigma_theta=0.0, sigma_w=0.0, uniform_prob=0.5)
    at_label = np.isclose(th, 5.0) & np.isclose(w, 40.0)
    assert abs(at_label.mean() - 0.5) < 0.04
    assert w[~at_label].min() < 11 and w[~at_label].max() > 47  # the whole width range
    th, w = law([False] * 4, sigma_theta=0.0, sigma_w=0.0)  # no valid label: uniform
    assert abs(th.mean() - math.pi) < 0.1 and th.std() > 1.7 and w.std() > 10


def test_reset_to_records_the_initial_poses_q_and_feasibility():
    """Mutation run: ``feasible0`` left unset (None) at reset went unnoticed."""
    spec = get_gripper("2f")
    yy, xx = np.mgrid[:64, :64]
    disc = ((xx - 31.5) ** 2 + (yy - 31.5) ** 2 <= 8 ** 2)[None]
    params = make_env_params(disc, spec, init_thetas=np.zeros((1, 1)),
                             init_widths=np.full((1, 1), 30.0))
    env = RefineEnv()
    for width, feasible in ((40.0, True), (9.0, False)):  # open around it; closed inside it
        _, s = env.reset_to(params, 0, 0.0, width)
        ref = score_pose(jnp.asarray(disc[0]), spec, 0.0, width, params.q_params)
        assert bool(ref.feasible) is feasible
        assert s.feasible0.dtype == jnp.bool_ and bool(s.feasible0) is feasible
        assert float(s.q0) == float(s.q) == pytest.approx(float(ref.q), abs=1e-6)
        assert int(s.time) == 0 and s.mask_idx.dtype == jnp.int32


def test_compute_weak_labels_gives_ten_per_mask_whatever_the_mask_encoding(masks):
    """Mutation run: the default N_l = 10 (the paper's) and the bool conversion of 0/255
    masks were unchecked. The labels are those of ``weak_labels`` on each mask alone."""
    from hybgrax.grids import training_grid
    from hybgrax.quality import score_candidates, weak_labels
    from hybgrax.rl.mdp import compute_weak_labels

    spec = get_gripper("3f-v1")
    m = np.asarray(masks[:3])
    th, w, ok = compute_weak_labels(m, spec, batch=2)  # 2 batches, the second padded
    assert th.shape == w.shape == ok.shape == (3, 10) and ok.dtype == bool
    th8, w8, ok8 = compute_weak_labels(m.astype(np.uint8) * 255, spec, batch=2)
    np.testing.assert_array_equal(ok8, ok)
    np.testing.assert_array_equal(th8, th)
    np.testing.assert_array_equal(w8, w)
    grid = training_grid((float(spec.width_min), float(spec.width_max)))
    for i in range(3):
        q, feas = score_candidates(jnp.asarray(m[i]), spec, grid, QParams())
        lb = weak_labels(q, feas, grid, 10)
        np.testing.assert_array_equal(ok[i], np.asarray(lb.valid))
        np.testing.assert_allclose(th[i][ok[i]], np.asarray(lb.thetas)[ok[i]], atol=1e-6)
        np.testing.assert_allclose(w[i][ok[i]], np.asarray(lb.widths)[ok[i]], atol=1e-5)


def test_make_env_params_checks_its_masks_and_keeps_its_q(masks):
    """Mutation run: the mask-bank shape check's parts and message, the bool conversion, and
    the Q settings (for the labels it computes and the env's reward) were unpinned."""
    from hybgrax.quality import LABEL_Q
    from hybgrax.rl.mdp import compute_weak_labels

    spec = get_gripper("2f")
    for bad in (np.zeros((0, 16, 16), bool), np.zeros((2, 16, 12), bool),
                np.zeros((16, 16), bool)):
        with pytest.raises(ValueError) as e:
            make_env_params(bad, spec)
        assert str(e.value) == f"masks must be (N, S, S) with N ≥ 1, got {bad.shape}"
    m = np.asarray(masks[:2]).astype(np.uint8) * 255
    params = make_env_params(m, spec, q_params=LABEL_Q)
    assert params.masks.dtype == jnp.bool_ and params.q_params == LABEL_Q
    np.testing.assert_array_equal(np.asarray(params.masks), m > 0)
    th, w, ok = compute_weak_labels(m > 0, spec, LABEL_Q)
    np.testing.assert_array_equal(np.asarray(params.init_valid), ok)
    np.testing.assert_array_equal(np.asarray(params.init_thetas), th)
    np.testing.assert_array_equal(np.asarray(params.init_widths), w)
    dflt = compute_weak_labels(m > 0, spec)  # the default Q labels these masks otherwise,
    assert not all(np.array_equal(a, b) for a, b in zip(dflt, (th, w, ok)))  # so it shows


@pytest.mark.parametrize("preset", ["labels", "authors"])
def test_frame_and_q_match_score_pose_under_every_q_preset(preset):
    """Mutation run: the collision margin, the through check and the patch size were dropped
    from the env's Q unnoticed, because the test above uses the paper's Q (no margin, no
    through check) on poses that all touch the object. 64 poses on each of 8 blobs and on a
    corner speck that most sweeps miss; the through check both passes and fails among them."""
    from hybgrax.quality import Q_PRESETS

    qp = Q_PRESETS[preset]
    spec = get_gripper("3f-v2")
    rng = np.random.default_rng(4)
    speck = np.zeros((1, 64, 64), bool)
    speck[0, 2:5, 58:62] = True
    th = jnp.asarray(rng.uniform(0, 2 * math.pi, 64), jnp.float32)
    w = jnp.asarray(rng.uniform(9, 49, 64), jnp.float32)
    env_q = jax.jit(jax.vmap(lambda m, t, ww: pose_frame_and_terms(m, spec, t, ww, qp)[1],
                             in_axes=(None, 0, 0)))
    ref_q = jax.jit(jax.vmap(lambda m, t, ww: score_pose(m, spec, t, ww, qp),
                             in_axes=(None, 0, 0)))
    seen_through, seen_empty = set(), set()
    for m in np.concatenate([random_blob_masks(8, 64, seed=9), speck]):
        a, b = env_q(jnp.asarray(m), th, w), ref_q(jnp.asarray(m), th, w)
        for f in ("q", "r1", "r2", "r3", "r4"):
            np.testing.assert_allclose(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)),
                                       atol=1e-4, err_msg=f)
        np.testing.assert_array_equal(np.asarray(a.feasible), np.asarray(b.feasible))
        np.testing.assert_array_equal(np.asarray(a.through), np.asarray(b.through))
        seen_through |= set(np.asarray(b.through).tolist())
        seen_empty |= set((np.asarray(b.r2) == 0).tolist())
    assert seen_empty == {True, False}
    if qp.through:
        assert seen_through == {True, False}
