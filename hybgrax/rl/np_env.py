"""A plain NumPy port of the DRLR environment: the reference for tests and the SB3 baseline.

Same dynamics, observation and reward as ``hybgrax.rl.env`` (see its docstring), written the way
a NumPy/gym implementation would be: one environment, float64 rendering of each finger's
rectangle, counts by ``np.count_nonzero``. No JAX, no gymnasium import (the benchmark wraps it in
a ``gymnasium.Env``). Initial poses are drawn with a ``numpy.random.Generator`` (so they differ
from the JAX environment's draws); ``reset_to`` starts from a given pose, which is how the tests
compare the two step for step.
"""

from __future__ import annotations

import math

import numpy as np

from hybgrax.numpy_ref import q_np, render_pose_np, spec_to_np

__all__ = ["NumpyRefineEnv"]

class NumpyRefineEnv:
    """One refinement environment in NumPy, built from a JAX ``EnvParams`` (converted once).

    ``reset(rng) -> obs``, ``reset_to(mask_idx, theta, width) -> obs``,
    ``step(action) -> (obs, reward, terminated, truncated, info)`` — *without* auto-reset (a
    gym VecEnv resets on ``terminated or truncated``). obs: (S, S, 3) uint8.
    """

    def __init__(self, env_params):
        p = env_params
        self.masks = np.asarray(p.masks, bool)
        self.init_thetas = np.asarray(p.init_thetas, np.float64)
        self.init_widths = np.asarray(p.init_widths, np.float64)
        self.init_valid = np.asarray(p.init_valid, bool)
        self.spec_np = spec_to_np(p.spec)
        self.lam = tuple(float(getattr(p.q_params, f"lam{i}")) for i in range(1, 5))
        self.r1 = float(p.q_params.r1)
        extra = {k: float(getattr(p.q_params, k)) for k in ("margin", "overlap_bonus", "through")}
        if any(extra.values()) or float(p.q_params.centre_power) != 2.0 or \
                float(p.q_params.min_q) != -math.inf:
            raise ValueError(f"NumpyRefineEnv implements the paper's Q only; these QParams set "
                             f"extra terms: {p.q_params}")
        f = lambda v: float(np.asarray(v))  # noqa: E731
        self.dtheta, self.dw = f(p.dtheta), f(p.dw)
        self.wmin, self.wmax = f(p.width_min), f(p.width_max)
        self.sigma_theta, self.sigma_w = f(p.sigma_theta), f(p.sigma_w)
        self.uniform_prob, self.reward_scale = f(p.uniform_prob), f(p.reward_scale)
        self.max_steps = int(np.asarray(p.max_steps_in_episode))
        self.size = self.masks.shape[1]

    def _render(self):
        mask = self.masks[self.mask_idx]
        o, s = render_pose_np(*self.spec_np, self.theta, self.width, self.size)
        q, feas, *_ = q_np(mask, o, s, self.width, self.lam, self.r1)
        frame = mask.astype(np.uint8) + 2 * o.astype(np.uint8)
        return frame, q, feas

    def reset_to(self, mask_idx: int, theta: float, width: float):
        """Start at mask ``mask_idx``, pose (theta radians, width px); obs (S, S, 3) uint8."""
        self.mask_idx, self.theta, self.width = int(mask_idx), float(theta), float(width)
        frame, self.qv, self.feasible = self._render()
        self.frames = np.repeat(frame[..., None], 3, axis=-1)
        self.t = 0
        return self.frames.copy()

    def reset(self, rng: np.random.Generator):
        """Start at a random mask and initial pose drawn from ``rng``; obs (S, S, 3) uint8."""
        idx = int(rng.integers(len(self.masks)))
        valid = np.flatnonzero(self.init_valid[idx])
        if valid.size == 0 or rng.random() < self.uniform_prob:
            theta = rng.uniform(0, 2 * math.pi)
            width = rng.uniform(self.wmin, self.wmax)
        else:
            slot = valid[rng.integers(valid.size)]
            theta = self.init_thetas[idx, slot] + self.sigma_theta * rng.normal()
            width = self.init_widths[idx, slot] + self.sigma_w * rng.normal()
        return self.reset_to(idx, math.fmod(theta, 2 * math.pi) % (2 * math.pi),
                             min(max(width, self.wmin), self.wmax))

    def step(self, action: int):
        """One action in 0..3: (obs (S, S, 3) uint8, reward, False, truncated, {q, feasible})."""
        action = int(action)
        dt = (self.dtheta, -self.dtheta, 0.0, 0.0)[action]
        dw = (0.0, 0.0, self.dw, -self.dw)[action]
        # float32 like the JAX env, so that poses agree to the last bit after many steps.
        th = np.float32(np.float32(self.theta) + np.float32(dt))
        self.theta = float(np.mod(th, np.float32(2 * math.pi)))
        self.width = float(np.clip(np.float32(self.width) + np.float32(dw), self.wmin,
                                   self.wmax))
        frame, q, feas = self._render()
        reward = self.reward_scale * (q - self.qv)
        self.qv, self.feasible = q, feas
        self.frames = np.concatenate([self.frames[..., 1:], frame[..., None]], axis=-1)
        self.t += 1
        truncated = self.t >= self.max_steps
        return self.frames.copy(), reward, False, truncated, {"q": q, "feasible": feas}
