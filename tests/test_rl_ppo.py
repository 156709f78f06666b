"""In-JAX PPO: GAE, compile-once, learning on a trivial variant, seeds under vmap, chunked resume."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybgrax.grippers import get_gripper
from hybgrax.rl.driver import broadcast_hparams, train_chunked
from hybgrax.rl.env import make_env_params
from hybgrax.rl.ppo import PPOConfig, PPOHParams, compute_gae, make_train, stack_hparams

TINY = (("embed", 8), ("hidden", 32))


def test_gae_matches_numpy_loop():
    rng = np.random.default_rng(0)
    t, b, gamma, lam = 7, 3, 0.9, 0.8
    r, v = rng.normal(size=(t, b)), rng.normal(size=(t, b))
    d = rng.random((t, b)) < 0.3
    last = rng.normal(size=b)
    adv, ret = compute_gae(jnp.asarray(r, jnp.float32), jnp.asarray(v, jnp.float32),
                           jnp.asarray(d), jnp.asarray(last, jnp.float32), gamma, lam)
    ref = np.zeros((t, b))
    gae, nv = np.zeros(b), last
    for i in reversed(range(t)):
        nt = 1.0 - d[i]
        delta = r[i] + gamma * nv * nt - v[i]
        gae = delta + gamma * lam * nt * gae
        ref[i], nv = gae, v[i]
    np.testing.assert_allclose(np.asarray(adv), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(ret), ref + v, rtol=1e-5, atol=1e-5)


def _disc_params(episode=10):
    """Trivially learnable: one disc of radius 8 at the centre, every start at w = 9 (the
    fingers collide); opening (+dw) three times frees them, anything else keeps colliding."""
    size = 64
    c = (size - 1) / 2
    yy, xx = np.mgrid[:size, :size]
    disc = ((xx - c) ** 2 + (yy - c) ** 2 <= 8 ** 2)[None]
    return make_env_params(disc, get_gripper("2f"), init_thetas=np.zeros((1, 1)),
                           init_widths=np.full((1, 1), 9.0), sigma_theta=0.3, sigma_w=0.0,
                           dw=4.0, max_steps_in_episode=episode)


@pytest.fixture(scope="module")
def disc():
    """The trivial variant's config, env and jitted train functions (compiled once each)."""
    params = _disc_params()
    cfg = PPOConfig(num_envs=16, num_steps=10, num_updates=25, update_epochs=2,
                    num_minibatches=2, net_kwargs=TINY)
    traces = []
    train = make_train(cfg)

    @jax.jit
    def single(key, hp, env_params):
        traces.append(1)
        return train(key, hp, env_params)

    vtrain = jax.jit(jax.vmap(train, in_axes=(0, 0, None)))
    return cfg, params, single, vtrain, traces


HP = PPOHParams(lr=3e-3, ent_coef=0.0)
KEYS = (0, 1)


@pytest.fixture(scope="module")
def single_runs(disc):
    _, params, single, _, _ = disc
    return [single(jax.random.key(k), HP, params) for k in KEYS]


def test_train_compiles_once_and_learns_trivial_variant(disc, single_runs):
    traces = disc[4]
    assert len(traces) == 1
    for _, metrics in single_runs:
        ret = np.asarray(metrics["episode_return"])
        assert np.asarray(metrics["episodes"]).min() == 16  # one episode per env per update
        assert ret[-5:].mean() > ret[0] + 0.4, ret  # random policy ≈ 1.2, optimum ≈ 2
        assert np.asarray(metrics["feasible"])[-3:].mean() > 0.6


METRICS = {"reward", "q", "feasible", "episodes", "episode_return", "final_feasible",
           "initial_feasible", "pg_loss", "v_loss", "entropy", "approx_kl", "clip_frac"}


def test_a_run_counts_its_updates_carries_its_observation_and_names_its_metrics(disc,
                                                                                single_runs):
    cfg = disc[0]
    for runner, m in single_runs:
        assert int(runner.update) == cfg.num_updates
        # the next rollout starts from the observation of the state the last one ended in
        np.testing.assert_array_equal(np.asarray(runner.obs), np.asarray(runner.env_state.frames))
        assert set(m) == METRICS
        assert all(np.shape(v) == (cfg.num_updates,) for v in m.values())
        ent, kl = np.asarray(m["entropy"]), np.asarray(m["approx_kl"])
        assert 1.2 < ent[0] <= np.log(4) + 1e-6  # four actions, a near-uniform initial policy
        assert np.all(kl > -1e-6) and kl[0] < 0.05  # KL ≥ 0; small steps at the start
        fin, init = np.asarray(m["final_feasible"]), np.asarray(m["initial_feasible"])
        assert np.all(init == 0.0) and fin[-3:].mean() > 0.6  # every start collides (w = 9)


@pytest.mark.slow  # about 40 s; CI runs it (.ci/run)
def test_vmap_over_seeds_is_reproducible_and_matches_single_runs(disc, single_runs):
    """vmapped seeds: bit-reproducible, different from each other, each learning; and each
    seed alone gives its vmapped result. That last check runs over 3 updates, not 25: vmap
    batches the matmuls differently, so float32 rounding differs by about 1e-7 and grows.
    Once it flips one sampled action the runs part (measured on one host: 1.7e-6 after 10
    updates, 0.045 after 25; on another host 25 updates stayed within 1e-2)."""
    cfg, params, single, vtrain, traces = disc
    keys = jnp.stack([jax.random.key(k) for k in KEYS])
    hp = broadcast_hparams(HP, 2)
    r1, m1 = vtrain(keys, hp, params)
    r2, _ = vtrain(keys, hp, params)
    leaves1, leaves2 = jax.tree.leaves(r1.params), jax.tree.leaves(r2.params)
    assert all(np.array_equal(a, b) for a, b in zip(leaves1, leaves2))
    assert any(not np.allclose(a[0], a[1]) for a in leaves1)
    ret = np.asarray(m1["episode_return"])  # (seeds, updates): each seed learns under vmap
    assert np.all(ret[:, -5:].mean(axis=1) > ret[:, 0] + 0.4), ret
    assert len(traces) == 1
    short = dataclasses.replace(cfg, num_updates=3)
    train = make_train(short)
    v3 = jax.jit(jax.vmap(train, in_axes=(0, 0, None)))(keys, hp, params)
    single3 = jax.jit(train)
    for i, k in enumerate(KEYS):
        ri, mi = single3(jax.random.key(k), HP, params)
        for a, b in zip(jax.tree.leaves(ri.params), jax.tree.leaves(v3[0].params)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b)[i], rtol=0, atol=1e-5)
        for name in ("q", "episode_return", "pg_loss"):
            np.testing.assert_allclose(np.asarray(mi[name]), np.asarray(v3[1][name])[i],
                                       rtol=1e-4, atol=1e-5)


def test_stack_hparams_outer_product():
    hp, shape = stack_hparams(lr=[1e-4, 1e-2], ent_coef=[0.0, 0.1, 0.2])
    assert shape == (2, 3) and hp.lr.shape == (6,) and hp.gamma.shape == (6,)
    np.testing.assert_allclose(hp.lr, [1e-4] * 3 + [1e-2] * 3, rtol=1e-6)
    np.testing.assert_allclose(hp.ent_coef, [0.0, 0.1, 0.2] * 2, rtol=1e-6)
    with pytest.raises(ValueError, match="unknown hyperparameter"):
        stack_hparams(learning_rate=[1.0])


def test_stack_hparams_defaults_dtypes_and_error():
    hp, shape = stack_hparams()  # no grid: one setting, the defaults
    assert shape == () and hp.lr.shape == (1,)
    base = PPOHParams()
    for f in dataclasses.fields(base):
        np.testing.assert_allclose(np.asarray(getattr(hp, f.name)), [getattr(base, f.name)],
                                   rtol=1e-7)
    hp, shape = stack_hparams(max_grad_norm=[1, 2])  # integers in: float32 out, like the rest
    assert shape == (2,) and hp.max_grad_norm.dtype == jnp.float32
    assert {getattr(hp, f.name).dtype for f in dataclasses.fields(hp)} == {jnp.dtype("float32")}
    names = ", ".join(f.name for f in dataclasses.fields(PPOHParams))
    with pytest.raises(ValueError) as e:
        stack_hparams(lr=[1e-3], learning_rate=[1.0])
    assert str(e.value) == f"unknown hyperparameter 'learning_rate'; choose from {names}"


def test_optimizer_is_clipped_adam_on_a_linear_schedule():
    """Six steps of ``_optimizer`` against Adam written out in NumPy: global-norm clipping
    (gradients above and below the limit), ε = 1e-5, and a learning rate falling linearly
    from lr to lr·lr_end_frac over num_updates·update_epochs·num_minibatches steps, then flat."""
    from hybgrax.rl.ppo import _optimizer

    hp = PPOHParams(lr=0.1, lr_end_frac=0.2, max_grad_norm=0.5)
    cfg = PPOConfig(num_envs=2, num_steps=2, num_updates=1, update_epochs=2, num_minibatches=2)
    rng = np.random.default_rng(0)
    scales = [20.0, 0.01, 3.0, 0.001, 0.2, 5.0]  # norms far above and below 0.5
    grads = [s * rng.standard_normal(3).astype(np.float32) for s in scales]
    tx = _optimizer(hp, cfg)
    params = jnp.zeros(3, jnp.float32)
    state = tx.init(params)
    p, m, v = np.zeros(3), np.zeros(3), np.zeros(3)
    for t, g in enumerate(grads):
        upd, state = tx.update(jnp.asarray(g), state, params)
        params = params + upd
        g = g.astype(np.float64)
        g = g * min(1.0, 0.5 / np.linalg.norm(g))
        m, v = 0.9 * m + 0.1 * g, 0.999 * v + 0.001 * g * g
        lr = 0.1 * (1.0 - 0.8 * min(t / 4, 1.0))  # 4 = 1 update · 2 epochs · 2 minibatches
        # optax's bias corrections 1 − β^t are float32 (β2 = 0.999 rounds to 0.99900001)
        bc1, bc2 = (1 - np.float32(b) ** np.float32(t + 1) for b in (0.9, 0.999))
        p = p - lr * (m / bc1) / (np.sqrt(v / bc2) + 1e-5)
        np.testing.assert_allclose(np.asarray(params), p, rtol=2e-6, atol=1e-9)


COUNTS = ("num_envs", "num_steps", "num_updates", "update_epochs", "num_minibatches")


@pytest.mark.parametrize("field", COUNTS)
def test_ppo_config_refuses_a_count_below_one_naming_it(field):
    ones = {f: 1 for f in COUNTS}
    assert PPOConfig(**ones).steps_per_update == 1  # 1 is allowed everywhere
    with pytest.raises(ValueError) as e:
        PPOConfig(**{**ones, field: 0})
    assert str(e.value) == f"PPOConfig.{field} must be ≥ 1, got 0"


def test_ppo_config_refuses_minibatches_that_do_not_divide_the_batch():
    assert PPOConfig(num_envs=3, num_steps=4, num_minibatches=4).steps_per_update == 12
    with pytest.raises(ValueError) as e:
        PPOConfig(num_envs=3, num_steps=5, num_minibatches=4)
    assert str(e.value) == "num_envs*num_steps = 15 is not divisible by num_minibatches = 4"


def test_ppo_config_builds_the_network_it_names_with_its_settings():
    from hybgrax.rl.networks import ConvActorCritic, PatchActorCritic

    net = PPOConfig(network="conv", net_kwargs=(("hidden", 32),)).make_network()
    assert isinstance(net, ConvActorCritic) and net.hidden == 32
    net = PPOConfig(net_kwargs=(("strip", 4), ("embed", 16))).make_network()
    assert isinstance(net, PatchActorCritic) and (net.strip, net.embed) == (4, 16)


@pytest.mark.slow  # 12-13 s; CI runs it (the fast suite's 10-minute budget)
def test_vmap_over_hyperparameters_changes_the_result(disc):
    cfg, params, _, vtrain, _ = disc
    hp, _ = stack_hparams(lr=[1e-5, 3e-3], ent_coef=[0.0])
    same_key = jnp.stack([jax.random.key(5)] * 2)
    runner, m = vtrain(same_key, hp, params)
    assert np.asarray(runner.update).tolist() == [cfg.num_updates] * 2
    ret = np.asarray(m["episode_return"])
    assert ret[1, -5:].mean() > ret[0, -5:].mean() + 0.2  # same key: only the lr differs


@pytest.mark.slow  # 17 s; CI runs it
def test_chunked_resume_equals_uninterrupted(disc, tmp_path):
    cfg, params, _, _, _ = disc
    cfg = dataclasses.replace(cfg, num_updates=10)
    kw = dict(seeds=2, hparams=HP, chunk=5, progress=False)
    a = train_chunked(cfg, params, str(tmp_path / "a"), max_chunks=1, **kw)  # "interrupted"
    assert int(np.asarray(a.runner.update)[0]) == 5
    resumed = train_chunked(cfg, params, str(tmp_path / "a"), **kw)
    assert resumed.resumed_from == 5 and resumed.metrics["q"].shape == (10, 2)
    straight = train_chunked(cfg, params, str(tmp_path / "b"), **kw)
    assert straight.resumed_from is None
    for x, y in zip(jax.tree.leaves(resumed.runner), jax.tree.leaves(straight.runner)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    for k in straight.metrics:
        np.testing.assert_array_equal(resumed.metrics[k], straight.metrics[k])
    assert not np.array_equal(resumed.metrics["q"][:, 0], resumed.metrics["q"][:, 1])


@pytest.mark.slow  # 13 s; CI runs it
def test_resume_skips_a_damaged_newest_checkpoint(disc, tmp_path):
    import warnings

    cfg, params, _, _, _ = disc
    cfg = dataclasses.replace(cfg, num_updates=15)
    kw = dict(seeds=2, hparams=HP, chunk=5, progress=False)
    train_chunked(cfg, params, str(tmp_path), max_chunks=2, **kw)  # checkpoints at 5 and 10
    newest = [f for f in tmp_path.rglob("*") if f.is_file() and "/10/" in str(f)
              and f.stat().st_size > 64]
    assert newest
    for f in newest:
        f.write_bytes(f.read_bytes()[:16])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = train_chunked(cfg, params, str(tmp_path), **kw)
    assert out.resumed_from == 5 and int(np.asarray(out.runner.update)[0]) == 15
    assert sum("damaged checkpoint" in str(w.message) for w in caught) == 1
    with pytest.raises(ValueError, match="checkpoint of a different model"):  # 3 seeds ≠ 2
        train_chunked(cfg, params, str(tmp_path), **{**kw, "seeds": 3, "hparams": None})


def _ppo_loss_np(logits, value, action, old_logp, adv, target, eps, vf, ent):
    """PPO's loss written out in NumPy from its definition (Schulman et al. 2017, Eq. 9)."""
    z = logits - logits.max(1, keepdims=True)
    logp_all = z - np.log(np.exp(z).sum(1, keepdims=True))
    ratio = np.exp(logp_all[np.arange(len(action)), action] - old_logp)
    a = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = -np.mean(np.minimum(ratio * a, np.clip(ratio, 1 - eps, 1 + eps) * a))
    v_loss = 0.5 * np.mean((value - target) ** 2)
    entropy = -np.mean(np.sum(np.exp(logp_all) * logp_all, 1))
    kl = np.mean((ratio - 1) - np.log(ratio))  # the k3 estimator of KL(old ‖ new): ≥ 0
    parts = dict(pg=pg, v_loss=v_loss, entropy=entropy, kl=kl)
    return pg + vf * v_loss - ent * entropy, parts, ratio, a


def test_ppo_loss_clips_the_ratio_and_stops_its_gradient():
    """A hand-made minibatch where clipping is active both ways (ρ > 1 + ε with Â > 0, ρ < 1 − ε
    with Â < 0): the loss equals the definition, and the clipped samples give the policy no
    gradient (with the plain ratio they would)."""
    from hybgrax.rl.ppo import PPOHParams, ppo_loss

    logits = np.array([[2.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.5, 0.5, 0.5], [-1.0, 0.0, 3.0]],
                      np.float32)
    action = np.array([0, 1, 2, 2])
    z = logits - logits.max(1, keepdims=True)
    logp = (z - np.log(np.exp(z).sum(1, keepdims=True)))[np.arange(4), action]
    old_logp = (logp - np.log([1.5, 0.6, 1.0, 1.05])).astype(np.float32)  # ρ = 1.5, 0.6, 1, 1.05
    adv = np.array([1.0, -1.0, 0.5, -0.2], np.float32)
    value = np.array([0.1, 0.2, 0.3, 0.4], np.float32)
    target = np.array([0.0, 1.0, 0.0, 1.0], np.float32)
    hp = PPOHParams(clip_eps=0.2, vf_coef=0.5, ent_coef=0.01)
    params = {"logits": jnp.asarray(logits), "value": jnp.asarray(value)}
    apply = lambda p, obs: (p["logits"], p["value"])  # noqa: E731
    batch = (jnp.zeros((4, 1)), jnp.asarray(action), jnp.asarray(old_logp), jnp.asarray(adv),
             jnp.asarray(target))
    total, (pg, v_loss, entropy, kl, clip_frac) = ppo_loss(params, hp, batch, apply)
    want, parts, ratio, a = _ppo_loss_np(logits, value, action, old_logp, adv, target,
                                         0.2, 0.5, 0.01)
    np.testing.assert_allclose(ratio, [1.5, 0.6, 1.0, 1.05], rtol=1e-5)
    assert a[0] > 0 and a[1] < 0  # so samples 0 and 1 are clipped
    np.testing.assert_allclose(float(total), want, rtol=1e-5)
    got = dict(pg=pg, v_loss=v_loss, entropy=entropy, kl=kl)
    for name, want_part in parts.items():  # each reported part, not only their weighted sum
        np.testing.assert_allclose(float(got[name]), want_part, rtol=1e-5, err_msg=name)
    assert float(kl) > 0.01  # the ratios 1.5 and 0.6 are far from 1
    assert float(clip_frac) == 0.5
    no_ent = PPOHParams(clip_eps=0.2, vf_coef=0.0, ent_coef=0.0)
    g = jax.grad(lambda p: ppo_loss(p, no_ent, batch, apply)[0])(params)["logits"]
    g = np.asarray(g)
    np.testing.assert_array_equal(g[:2], 0.0)  # clipped: no policy gradient
    assert np.abs(g[2:]).sum() > 1e-3  # unclipped samples still pull


def test_bootstrap_adds_the_cut_states_value_only_to_truncated_steps():
    from hybgrax.rl.ppo import bootstrap

    r = jnp.array([1.0, 1.0, 1.0, 1.0])
    term = jnp.array([False, True, False, True])
    trunc = jnp.array([False, False, True, True])
    v = jnp.array([10.0, 10.0, 10.0, 10.0])
    np.testing.assert_allclose(np.asarray(bootstrap(r, term, trunc, v, 0.9)),
                               [1.0, 1.0, 10.0, 1.0])  # ongoing, ended, cut (1 + 0.9·10), ended



def test_a_trainer_holds_its_config_network_env_and_steps():
    """``make_trainer``'s pieces are the configured ones (an env at the config's size, not the
    default 64) and ``train`` fills in default hyperparameters and env parameters."""
    from hybgrax.rl.ppo import make_trainer

    cfg = PPOConfig(size=48, num_envs=2, num_steps=2, num_updates=1, update_epochs=1,
                    num_minibatches=1, net_kwargs=TINY)
    tr = make_trainer(cfg)
    assert tr.config is cfg and tr.env.size == 48 and tr.network == cfg.make_network()
    key = jax.random.key(0)
    runner, metrics = jax.eval_shape(tr.train, key)  # hparams and env_params left out
    assert runner.obs.shape == (2, 48, 48, 3) and set(metrics) == METRICS
    env_params = tr.env.default_params
    start = jax.eval_shape(tr.init, key, PPOHParams(), env_params)
    assert start.obs.shape == (2, 48, 48, 3)
    after, _ = jax.eval_shape(lambda r: tr.run(r, PPOHParams(), env_params, 3), start)
    _, per_update = jax.eval_shape(lambda r: tr.update(r, PPOHParams(), env_params), start)
    assert set(per_update) == METRICS and after.obs.shape == start.obs.shape


def test_rollouts_carry_the_episode_return_across_updates_and_reset_it_at_an_end():
    """Episodes of 10 steps cut into rollouts of 5: the running return continues from one
    rollout into the next and starts again from 0 after the episode ends."""
    from hybgrax.rl.ppo import make_trainer

    cfg = PPOConfig(num_envs=2, num_steps=5, num_updates=1, update_epochs=1,
                    num_minibatches=1, net_kwargs=TINY)
    tr = make_trainer(cfg)
    params = _disc_params(episode=10)
    rollout = jax.jit(tr.rollout)
    runner = tr.init(jax.random.key(3), HP, params)
    trajs = []
    for k in range(3):
        runner, traj = rollout(runner, jax.random.key(10 + k), HP, params)
        trajs.append(jax.tree.map(np.asarray, traj))
    t1, t2, t3 = trajs
    done = np.stack([t.done for t in trajs])  # (3, 5, 2): only step 10 ends an episode
    assert done[1, 4].all() and done.sum() == 2
    np.testing.assert_allclose(t1.ep_return, np.cumsum(t1.reward, 0), rtol=1e-5, atol=1e-6)
    carried = t1.reward.sum(0) + np.cumsum(t2.reward[:4], 0)  # step 10's reward is bootstrapped
    np.testing.assert_allclose(t2.ep_return[:4], carried, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(t3.ep_return, np.cumsum(t3.reward, 0), rtol=1e-5, atol=1e-6)
    assert np.abs(t1.reward).sum() > 0  # the rewards are not all zero


def test_update_metrics_from_their_definitions():
    from hybgrax.rl.ppo import Transition, update_metrics

    z = np.zeros((3, 2), np.float32)
    done = np.array([[False, False], [True, False], [False, False]])  # one episode ended
    traj = Transition(obs=None, action=None, logp=None, value=None,
                      reward=np.array([[1, 2], [3, 4], [5, 6]], np.float32), done=done,
                      q=np.array([[0.5, 0], [1, 1], [0, 0]], np.float32),
                      feasible=np.array([[True, False], [False, True], [True, True]]),
                      ep_return=np.array([[1, 2], [7, 6], [5, 12]], np.float32),
                      feasible0=np.array([[True, True], [True, False], [False, False]]))
    aux = tuple(np.arange(4, dtype=np.float32).reshape(2, 2) + 10 * i for i in range(5))
    m = {k: float(v) for k, v in update_metrics(traj, aux).items()}
    assert m == pytest.approx({"reward": 3.5, "q": 2.5 / 6, "feasible": 4 / 6, "episodes": 1.0,
                               "episode_return": 7.0, "final_feasible": 0.0,
                               "initial_feasible": 1.0, "pg_loss": 1.5, "v_loss": 11.5,
                               "entropy": 21.5, "approx_kl": 31.5, "clip_frac": 41.5},
                              rel=1e-6), m
    two = traj._replace(done=done | np.array([[False, False], [False, False], [False, True]]))
    m2 = {k: float(v) for k, v in update_metrics(two, aux).items()}
    assert (m2["episodes"], m2["episode_return"], m2["final_feasible"]) == (2.0, 9.5, 0.5)
    assert m2["initial_feasible"] == 0.5
    none = {k: float(v) for k, v in update_metrics(traj._replace(done=z > 0), aux).items()}
    assert (none["episodes"], none["episode_return"], none["final_feasible"],
            none["initial_feasible"]) == (0.0, 0.0, 0.0, 0.0)


def test_an_update_steps_the_optimizer_per_epoch_and_minibatch_and_moves_the_key_on():
    """3 epochs × 2 minibatches: 6 optimizer steps, counted in the carried optimizer state;
    the run's key and its update counter advance."""
    from hybgrax.rl.ppo import make_trainer

    cfg = PPOConfig(num_envs=2, num_steps=4, num_updates=1, update_epochs=3,
                    num_minibatches=2, net_kwargs=TINY)
    tr = make_trainer(cfg)
    params = _disc_params()
    start = tr.init(jax.random.key(0), HP, params)
    after, _ = jax.jit(tr.update)(start, HP, params)
    counts = [int(leaf) for path, leaf in jax.tree_util.tree_flatten_with_path(after.opt_state)[0]
              if "count" in jax.tree_util.keystr(path)]
    assert counts and all(c == 6 for c in counts), counts
    assert int(after.update) == 1
    assert not np.array_equal(np.asarray(after.key), np.asarray(start.key))
    moved = [not np.allclose(a, b) for a, b in zip(jax.tree.leaves(after.params),
                                                   jax.tree.leaves(start.params))]
    assert any(moved)
