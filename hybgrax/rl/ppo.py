"""PPO for DRLR, written so that a whole training run is one compiled loop.

``make_train(config) -> train(key, hparams=None, env_params=None)``: rollout (``lax.scan`` over
steps of ``vmap``-ed environments), GAE (a reverse ``lax.scan``), ``update_epochs`` × shuffled
minibatches (``lax.scan``), the clipped surrogate with value and entropy terms, optax Adam with
global-norm clipping and a linear learning-rate schedule; then ``lax.scan`` over updates.

Two kinds of settings:

* ``PPOConfig`` (static, hashable): everything that fixes shapes or the program — number of
  environments, rollout length, epochs, minibatches, updates, the network.
* ``PPOHParams`` (a pytree of floats): learning rate, entropy and value coefficients, clip ε,
  γ, λ, gradient-norm limit, final learning-rate fraction. ``jax.vmap(train)`` over keys and
  ``PPOHParams`` runs seeds × learning rates × entropy coefficients in one compiled call.

``make_trainer(config)`` exposes the pieces the chunked driver (``hybgrax.rl.driver``) needs:
``init(key, hparams, env_params) -> RunnerState`` and ``run(runner, hparams, env_params,
num_updates) -> (runner, metrics)``; ``train`` is ``init`` followed by ``run`` of all updates, so a
run split into chunks is the same computation as an uninterrupted one.

Truncation: the environment only truncates (``hybgrax.rl.env``), so the value of the final
observation is bootstrapped into the last reward, ``r_T + γ V(s_T)``, and the episode boundary
cuts GAE. This costs one more forward pass per rollout step (the final observation).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hybgrax.rl.env import EnvParams, RefineEnv
from hybgrax.rl.networks import make_network

__all__ = ["PPOConfig", "PPOHParams", "RunnerState", "Trainer", "Transition", "make_trainer",
           "make_train", "compute_gae", "bootstrap", "ppo_loss", "update_metrics",
           "stack_hparams"]


@struct.dataclass
class PPOHParams:
    """Hyperparameters that do not change shapes (vmap over any of them)."""

    lr: float = 3e-4
    lr_end_frac: float = 0.1
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    clip_eps: float = 0.2
    gamma: float = 0.99
    gae_lambda: float = 0.95
    max_grad_norm: float = 0.5


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Static settings. ``net_kwargs`` is a tuple of (name, value) pairs (hashable)."""

    num_envs: int = 64
    num_steps: int = 64
    num_updates: int = 100
    update_epochs: int = 4
    num_minibatches: int = 4
    network: str = "patch"
    net_kwargs: tuple = ()
    size: int = 64

    def __post_init__(self):
        for f in ("num_envs", "num_steps", "num_updates", "update_epochs", "num_minibatches"):
            if int(getattr(self, f)) < 1:
                raise ValueError(f"PPOConfig.{f} must be ≥ 1, got {getattr(self, f)}")
        if (self.num_envs * self.num_steps) % self.num_minibatches:
            raise ValueError(f"num_envs*num_steps = {self.num_envs * self.num_steps} is not "
                             f"divisible by num_minibatches = {self.num_minibatches}")

    def make_network(self):
        """The actor-critic module named by ``network`` and ``net_kwargs``."""
        return make_network(self.network, **dict(self.net_kwargs))

    @property
    def steps_per_update(self) -> int:
        """Environment steps per update: ``num_envs * num_steps``."""
        return self.num_envs * self.num_steps


@struct.dataclass
class RunnerState:
    """Everything a run carries between updates (checkpointed between chunks).

    key: raw key data (uint32, ``jax.random.key_data``) so that orbax stores it as an array.
    ep_return: (num_envs,) float32, running undiscounted return of each env's episode.
    update: () int32, updates done.
    """

    params: Any
    opt_state: Any
    env_state: Any
    obs: jnp.ndarray
    ep_return: jnp.ndarray
    key: jnp.ndarray
    update: jnp.ndarray


class Transition(NamedTuple):
    """One rollout step of all environments; a rollout stacks them to (T, B, ...).

    Per step (B = num_envs, S = patch size): obs (B, S, S, 3) uint8, the observation acted on;
    action (B,) int32; logp (B,) float32, log π_old(action); value (B,) float32, V(obs);
    reward (B,) float32, bootstrapped at truncation (``bootstrap``); done (B,) bool, the episode
    ended after this step; q (B,) float32 and feasible (B,) bool, of the new pose;
    ep_return (B,) float32, undiscounted return so far including this step; feasible0 (B,)
    bool, of the episode's initial pose.
    """

    obs: jnp.ndarray
    action: jnp.ndarray
    logp: jnp.ndarray
    value: jnp.ndarray
    reward: jnp.ndarray
    done: jnp.ndarray
    q: jnp.ndarray
    feasible: jnp.ndarray
    ep_return: jnp.ndarray
    feasible0: jnp.ndarray


def compute_gae(rewards, values, dones, last_value, gamma, lam):
    """Generalised advantage estimates by a reverse scan.

    Args:
      rewards, values: (T, B) float32; dones: (T, B) bool, episode ended after step t
      (its reward already includes any bootstrap); last_value: (B,) value of the state after
      the last step. gamma, lam: () float.

    Returns:
      advantages, returns: (T, B) float32 (returns = advantages + values).
    """
    def body(carry, xs):
        gae, next_value = carry
        r, v, d = xs
        nonterminal = 1.0 - d.astype(jnp.float32)
        delta = r + gamma * next_value * nonterminal - v
        gae = delta + gamma * lam * nonterminal * gae
        return (gae, v), gae

    _, adv = jax.lax.scan(body, (jnp.zeros_like(last_value), last_value),
                          (rewards, values, dones), reverse=True)
    return adv, adv + values


def bootstrap(reward, terminated, truncated, final_value, gamma):
    """The reward a step trains on: ``r + γ V(s_T)`` where the episode was *truncated* (cut by
    the step limit, not ended: its future is the value of the state it was cut at,
    ``final_value``), ``r`` where it terminated or goes on. Arrays of one shape."""
    return reward + jnp.where(truncated & ~terminated, gamma * final_value, 0.0)


def ppo_loss(params, hp: PPOHParams, batch, apply_fn):
    """The PPO loss of one minibatch (Schulman et al. 2017, Eq. 9 with the value and entropy
    terms): ``total = pg + vf_coef · v_loss − ent_coef · entropy``, with

    * ``pg = −mean(min(ρ Â, clip(ρ, 1 − ε, 1 + ε) Â))``, ρ = π(a|s) / π_old(a|s) and Â the
      advantages normalised over the minibatch;
    * ``v_loss = ½ mean((V(s) − target)²)``; ``entropy`` the mean policy entropy.

    Args:
      params: network parameters. hp: PPOHParams (clip_eps, vf_coef, ent_coef).
      batch: (obs, action, old_logp, adv, target) of M samples: obs (M, S, S, 3) uint8;
        action (M,) int32; old_logp (M,) float32, log π_old(action); adv (M,) float32, GAE
        advantages (unnormalised); target (M,) float32, value targets.
      apply_fn: ``(params, obs) → (logits (M, 4), value (M,))``.

    Returns:
      (total, (pg, v_loss, entropy, approx_kl, clip_frac)), all () float32.
    """
    obs, action, old_logp, adv, target = batch
    logits, value = apply_fn(params, obs)
    logp_all = jax.nn.log_softmax(logits)
    logp = jnp.take_along_axis(logp_all, action[:, None], 1)[:, 0]
    ratio = jnp.exp(logp - old_logp)
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = -jnp.minimum(ratio * adv,
                      jnp.clip(ratio, 1 - hp.clip_eps, 1 + hp.clip_eps) * adv).mean()
    v_loss = 0.5 * jnp.mean((value - target) ** 2)
    entropy = -jnp.mean(jnp.sum(jnp.exp(logp_all) * logp_all, axis=-1))
    total = pg + hp.vf_coef * v_loss - hp.ent_coef * entropy
    kl = jnp.mean((ratio - 1) - (logp - old_logp))
    clip_frac = jnp.mean(jnp.abs(ratio - 1) > hp.clip_eps)
    return total, (pg, v_loss, entropy, kl, clip_frac)


def _optimizer(hp: PPOHParams, config: PPOConfig):
    total = config.num_updates * config.update_epochs * config.num_minibatches

    def schedule(count):
        frac = jnp.minimum(count / total, 1.0)
        return hp.lr * (1.0 - (1.0 - hp.lr_end_frac) * frac)

    return optax.chain(optax.clip_by_global_norm(hp.max_grad_norm),
                       optax.adam(schedule, eps=1e-5))


class Trainer(NamedTuple):
    """The pieces of a PPO run, from ``make_trainer``.

    ``init(key, hparams, env_params) -> RunnerState``; ``run(runner, hparams, env_params,
    num_updates) -> (runner, metrics)``; ``train(key, hparams=None, env_params=None) ->
    (runner, metrics)``; metrics a dict of (num_updates,) arrays (``update_metrics``).
    ``network`` is the flax module, ``env`` the environment. The steps ``run`` is made of,
    for whoever builds another loop (and for the tests): ``rollout(runner, key, hparams,
    env_params) -> (runner, Transition of (num_steps, num_envs) arrays)`` and
    ``update(runner, hparams, env_params) -> (runner, metrics of that update)``.
    """

    config: PPOConfig
    network: Any
    env: RefineEnv
    init: Any
    run: Any
    train: Any
    rollout: Any
    update: Any


def update_metrics(traj: Transition, aux) -> dict:
    """One update's metrics, each a () array, from its rollout ``traj`` ((T, B) fields) and
    the ``ppo_loss`` aux outputs ``aux`` (5 arrays, one value per epoch and minibatch):

    * ``reward``, ``q``, ``feasible``: means over every step of the rollout (the reward as
      stored, i.e. bootstrapped at truncation);
    * ``episodes``: the number of episodes that ended in it; ``episode_return`` their mean
      undiscounted return, ``final_feasible`` / ``initial_feasible`` the share of them whose
      last / first pose was collision-free (all three 0 when no episode ended);
    * ``pg_loss``, ``v_loss``, ``entropy``, ``approx_kl``, ``clip_frac``: means of ``aux``.
    """
    n_done = jnp.sum(traj.done)
    denom = jnp.maximum(n_done, 1)
    return {
        "reward": traj.reward.mean(),
        "q": traj.q.mean(),
        "feasible": traj.feasible.mean(),
        "episodes": n_done,
        "episode_return": jnp.sum(jnp.where(traj.done, traj.ep_return, 0.0)) / denom,
        "final_feasible": jnp.sum(traj.done & traj.feasible) / denom,
        "initial_feasible": jnp.sum(traj.done & traj.feasible0) / denom,
        "pg_loss": aux[0].mean(), "v_loss": aux[1].mean(), "entropy": aux[2].mean(),
        "approx_kl": aux[3].mean(), "clip_frac": aux[4].mean(),
    }


def make_trainer(config: PPOConfig, env: RefineEnv | None = None) -> Trainer:
    """Build the pure functions of a PPO run (none is jitted here; jit/vmap them as needed)."""
    env = env or RefineEnv(config.size)
    net = config.make_network()
    n_env, n_steps = config.num_envs, config.num_steps
    batch = n_env * n_steps
    mb = batch // config.num_minibatches
    v_reset = jax.vmap(env.reset, in_axes=(0, None))
    v_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def init(key, hparams: PPOHParams, env_params: EnvParams) -> RunnerState:
        k_net, k_env, k_run = jax.random.split(key, 3)
        obs, env_state = v_reset(jax.random.split(k_env, n_env), env_params)
        params = net.init(k_net, obs[:1])
        opt_state = _optimizer(hparams, config).init(params)
        return RunnerState(params=params, opt_state=opt_state, env_state=env_state, obs=obs,
                           ep_return=jnp.zeros(n_env, jnp.float32),
                           key=jax.random.key_data(k_run), update=jnp.int32(0))

    def rollout(runner: RunnerState, key, hp: PPOHParams, env_params: EnvParams):
        def body(carry, k):
            env_state, obs, ep_ret = carry
            k_act, k_env = jax.random.split(k)
            logits, value = net.apply(runner.params, obs)
            action = jax.random.categorical(k_act, logits)
            logp = jnp.take_along_axis(jax.nn.log_softmax(logits), action[:, None], 1)[:, 0]
            nobs, env_state, reward, term, trunc, info = v_step(
                jax.random.split(k_env, n_env), env_state, action, env_params)
            _, v_final = net.apply(runner.params, info["final_observation"])
            done = term | trunc
            ep_ret = ep_ret + reward
            tr = Transition(obs, action, logp, value,
                            bootstrap(reward, term, trunc, v_final, hp.gamma), done, info["q"],
                            info["feasible"], ep_ret, info["feasible0"])
            return (env_state, nobs, jnp.where(done, 0.0, ep_ret)), tr

        (env_state, obs, ep_ret), traj = jax.lax.scan(
            body, (runner.env_state, runner.obs, runner.ep_return), jax.random.split(key, n_steps))
        return runner.replace(env_state=env_state, obs=obs, ep_return=ep_ret), traj

    def loss_fn(params, hp: PPOHParams, b):
        return ppo_loss(params, hp, b, net.apply)

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def update(runner: RunnerState, hp: PPOHParams, env_params: EnvParams):
        key = jax.random.wrap_key_data(runner.key)
        key, k_roll, k_perm = jax.random.split(key, 3)
        runner, traj = rollout(runner, k_roll, hp, env_params)
        _, last_value = net.apply(runner.params, runner.obs)
        adv, targets = compute_gae(traj.reward, traj.value, traj.done, last_value, hp.gamma,
                                   hp.gae_lambda)
        flat = jax.tree.map(lambda x: x.reshape((batch,) + x.shape[2:]),
                            (traj.obs, traj.action, traj.logp, adv, targets))
        tx = _optimizer(hp, config)

        def epoch(carry, k):
            def step(carry, idx):
                params, opt_state = carry
                b = jax.tree.map(lambda x: x[idx], flat)
                (_, aux), grads = grad_fn(params, hp, b)
                upd, opt_state = tx.update(grads, opt_state, params)
                return (optax.apply_updates(params, upd), opt_state), aux

            perm = jax.random.permutation(k, batch).reshape(config.num_minibatches, mb)
            return jax.lax.scan(step, carry, perm)

        (params, opt_state), aux = jax.lax.scan(
            epoch, (runner.params, runner.opt_state), jax.random.split(k_perm,
                                                                        config.update_epochs))
        metrics = update_metrics(traj, aux)
        runner = runner.replace(params=params, opt_state=opt_state,
                                key=jax.random.key_data(key), update=runner.update + 1)
        return runner, metrics

    def run(runner: RunnerState, hparams: PPOHParams, env_params: EnvParams, num_updates: int):
        """``num_updates`` (static) updates; metrics are (num_updates,) arrays."""
        return jax.lax.scan(lambda r, _: update(r, hparams, env_params), runner, None,
                            length=num_updates)

    def train(key, hparams: PPOHParams | None = None, env_params: EnvParams | None = None):
        hparams = PPOHParams() if hparams is None else hparams
        if env_params is None:  # the default mask bank is built with NumPy: eagerly, even
            with jax.ensure_compile_time_eval():  # when train is being traced by jit or vmap
                env_params = env.default_params
        runner = init(key, hparams, env_params)
        return run(runner, hparams, env_params, config.num_updates)

    return Trainer(config=config, network=net, env=env, init=init, run=run, train=train,
                   rollout=rollout, update=update)


def make_train(config: PPOConfig, env: RefineEnv | None = None):
    """``train(key, hparams=None, env_params=None) -> (RunnerState, metrics)``, jittable.

    Metrics: dict of (num_updates,) arrays (see ``make_trainer``). Vmap over ``key`` and any
    ``PPOHParams`` fields; pass ``env_params`` unbatched (``in_axes=None``).
    """
    return make_trainer(config, env).train


def stack_hparams(**grid) -> tuple[PPOHParams, tuple[int, ...]]:
    """A flattened outer product of hyperparameter values, for vmap.

    ``stack_hparams(lr=[1e-4, 3e-4], ent_coef=[0.0, 0.01])`` → (PPOHParams with (4,) fields
    where gridded and scalars elsewhere broadcast to (4,), shape (2, 2)).
    """
    names = list(grid)
    values = [jnp.asarray(grid[n], jnp.float32) for n in names]
    shape = tuple(v.shape[0] for v in values)
    mesh = jnp.meshgrid(*values, indexing="ij") if values else []
    size = int(jnp.prod(jnp.asarray(shape))) if shape else 1
    base = PPOHParams()
    fields = {f.name: jnp.full((size,), getattr(base, f.name), jnp.float32)
              for f in dataclasses.fields(base)}
    for n, m in zip(names, mesh):
        if n not in fields:
            raise ValueError(f"unknown hyperparameter {n!r}; choose from {', '.join(fields)}")
        fields[n] = m.reshape(-1)
    return PPOHParams(**fields), shape
