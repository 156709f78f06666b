"""DRLR training throughput: in-JAX PPO against Stable-Baselines3 PPO on a NumPy port of the env.

Both train the same task (``hybgrax.rl.env`` / ``hybgrax.rl.np_env``: same masks, gripper,
dynamics, observation, reward), with the same network (the strip-patchify actor-critic, rebuilt
in torch for SB3 with the same layer sizes), number of environments, rollout length, epochs and
minibatch size. SB3 runs its environments in a ``DummyVecEnv`` (one process: the machine has
two cores and PyTorch uses both for the network). Printed: environment steps per second of
each during training (rollouts and updates; JAX's compile time reported separately, not counted)
and their ratio, on the same machine in the same run.

Needs the ``bench`` extra: ``/work/venv/bin/pip install torch==2.13.0 stable-baselines3``.

    /work/venv/bin/python experiments/bench_drlr_vs_sb3.py --quick     # < 2 minutes
    /work/venv/bin/python experiments/bench_drlr_vs_sb3.py             # longer, steadier
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from hybgrax.grippers import get_gripper
from hybgrax.rl.env import make_env_params
from hybgrax.rl.masks import shape_bank
from hybgrax.rl.networks import count_params
from hybgrax.rl.np_env import NumpyRefineEnv
from hybgrax.rl.ppo import PPOConfig, PPOHParams, make_train


def bench_jax(params, cfg: PPOConfig, hp: PPOHParams) -> dict:
    train = jax.jit(make_train(cfg))
    t = time.perf_counter()
    compiled = train.lower(jax.random.key(0), hp, params).compile()
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    _, m = compiled(jax.random.key(0), hp, params)
    jax.block_until_ready(m)
    wall = time.perf_counter() - t
    steps = cfg.num_updates * cfg.steps_per_update
    return {"steps": steps, "wall_s": wall, "compile_s": compile_s, "sps": steps / wall,
            "feasible": float(np.asarray(m["feasible"])[-1])}


def env_only_jax(params, num_envs: int, steps: int = 200) -> float:
    """Environment steps/s of the vmapped JAX env alone (random actions, scanned)."""
    from hybgrax.rl.env import RefineEnv

    env = RefineEnv()
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    @jax.jit
    def roll(key):
        _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, num_envs), params)

        def body(st, k):
            ka, ks = jax.random.split(k)
            a = jax.random.randint(ka, (num_envs,), 0, 4)
            _, st, r, *_ = step(jax.random.split(ks, num_envs), st, a, params)
            return st, r.mean()

        return jax.lax.scan(body, state, jax.random.split(key, steps))[1]

    jax.block_until_ready(roll(jax.random.key(0)))
    t = time.perf_counter()
    jax.block_until_ready(roll(jax.random.key(1)))
    return num_envs * steps / (time.perf_counter() - t)


def env_only_numpy(params, num_envs: int, steps: int = 20) -> float:
    """Environment steps/s of the NumPy port alone, stepping ``num_envs`` envs in a loop."""
    rng = np.random.default_rng(0)
    envs = [NumpyRefineEnv(params) for _ in range(num_envs)]
    for e in envs:
        e.reset(rng)
    t = time.perf_counter()
    for _ in range(steps):
        for e in envs:
            *_, trunc, _ = e.step(int(rng.integers(4)))
            if trunc:
                e.reset(rng)
    return num_envs * steps / (time.perf_counter() - t)


def _sb3_parts(embed: int, hidden: int):
    import gymnasium as gym
    import torch
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class GymRefine(gym.Env):
        metadata: dict = {}

        def __init__(self, env_params, seed):
            self.inner = NumpyRefineEnv(env_params)
            s = self.inner.size
            self.observation_space = gym.spaces.Box(0, 3, (s, s, 3), np.uint8)
            self.action_space = gym.spaces.Discrete(4)
            self.rng = np.random.default_rng(seed)

        def reset(self, *, seed=None, options=None):
            if seed is not None:
                self.rng = np.random.default_rng(seed)
            return self.inner.reset(self.rng), {}

        def step(self, action):
            return self.inner.step(int(action))

    class StripPatch(BaseFeaturesExtractor):
        """Torch twin of hybgrax.rl.networks.PatchActorCritic's trunk (same layer sizes)."""

        def __init__(self, space, strip=8):
            super().__init__(space, features_dim=hidden)
            # Channel-last unless SB3 transposed the image space (it does not with
            # normalize_images=False); handle both.
            self.first = space.shape[0] == 3 and space.shape[-1] != 3
            s, c = (space.shape[1], space.shape[0]) if self.first else (space.shape[0],
                                                                         space.shape[2])
            self.strip, self.s = strip, s
            d_in = strip * s * c
            self.code = torch.nn.Linear(d_in, embed)
            self.grip = torch.nn.Linear(d_in, embed, bias=False)
            self.both = torch.nn.Linear(d_in, embed, bias=False)
            self.out = torch.nn.Linear((s // strip) * embed, hidden)

        def forward(self, obs):
            b = obs.shape[0]
            x = obs.permute(0, 2, 3, 1) if self.first else obs
            x = x.reshape(b, self.s // self.strip, -1)
            g, o = (x >= 2).float(), (x >= 3).float()
            h = torch.nn.functional.gelu(self.code(x) + self.grip(g) + self.both(o))
            return torch.relu(self.out(h.reshape(b, -1)))

    return GymRefine, StripPatch


def bench_sb3(params, cfg: PPOConfig, hp: PPOHParams, updates: int, embed: int,
              hidden: int) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    GymRefine, StripPatch = _sb3_parts(embed, hidden)
    venv = DummyVecEnv([lambda i=i: GymRefine(params, i) for i in range(cfg.num_envs)])
    model = PPO("CnnPolicy", venv, n_steps=cfg.num_steps,
                batch_size=cfg.steps_per_update // cfg.num_minibatches,
                n_epochs=cfg.update_epochs, learning_rate=hp.lr, ent_coef=hp.ent_coef,
                vf_coef=hp.vf_coef, clip_range=hp.clip_eps, gamma=hp.gamma,
                gae_lambda=hp.gae_lambda, max_grad_norm=hp.max_grad_norm, device="cpu",
                policy_kwargs=dict(features_extractor_class=StripPatch, net_arch=[],
                                   normalize_images=False), verbose=0, seed=0)
    steps = updates * cfg.steps_per_update
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t
    n_params = sum(p.numel() for p in model.policy.parameters())
    return {"steps": steps, "wall_s": wall, "sps": steps / wall, "params": n_params,
            "threads": torch.get_num_threads()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small run, < 2 minutes")
    ap.add_argument("--gripper", default="2f")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--num-steps", type=int, default=64)
    ap.add_argument("--jax-updates", type=int, default=None)
    ap.add_argument("--sb3-updates", type=int, default=None)
    ap.add_argument("--embed", type=int, default=32, help="network size (both trainers)")
    ap.add_argument("--hidden", type=int, default=256, help="network size (both trainers)")
    a = ap.parse_args()
    jax_updates = a.jax_updates or (8 if a.quick else 40)
    sb3_updates = a.sb3_updates or (1 if a.quick else 4)
    masks = shape_bank(jax.random.key(0), 512)
    params = make_env_params(masks, get_gripper(a.gripper))
    cfg = PPOConfig(num_envs=a.num_envs, num_steps=a.num_steps, num_updates=jax_updates,
                    update_epochs=4, num_minibatches=4,
                    net_kwargs=(("embed", a.embed), ("hidden", a.hidden)))
    net = cfg.make_network()
    hp = PPOHParams()
    n_jax = count_params(net.init(jax.random.key(0), jnp.zeros((1, 64, 64, 3), jnp.uint8)))
    print(f"DRLR PPO, {a.gripper}, {cfg.num_envs} envs × {cfg.num_steps} steps per update, "
          f"{cfg.update_epochs} epochs × {cfg.num_minibatches} minibatches; "
          f"backend {jax.default_backend()}")
    j = bench_jax(params, cfg, hp)
    print(f"jax : {j['steps']:8d} env steps in {j['wall_s']:6.1f} s → {j['sps']:8.0f} steps/s "
          f"(compile {j['compile_s']:.1f} s, not counted; {n_jax} params)")
    s = bench_sb3(params, cfg, hp, sb3_updates, embed=a.embed, hidden=a.hidden)
    print(f"sb3 : {s['steps']:8d} env steps in {s['wall_s']:6.1f} s → {s['sps']:8.0f} steps/s "
          f"({s['params']} params, torch threads {s['threads']})")
    print(f"ratio jax/sb3: {j['sps'] / s['sps']:.1f}×")
    je, ne = env_only_jax(params, cfg.num_envs), env_only_numpy(params, cfg.num_envs)
    print(f"env only (random actions, no learning): jax {je:.0f} steps/s, numpy {ne:.0f} "
          f"steps/s ({je / ne:.1f}×) — the ceilings of each trainer's throughput")


if __name__ == "__main__":
    main()
