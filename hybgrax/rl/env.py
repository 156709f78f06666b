"""The DRLR refinement environment (paper §IV-C) as a gymnax 1.0 ``Environment``.

An episode refines one grasp pose (θ, w) on one object mask. Actions (``ACTIONS``):
0: θ += dθ, 1: θ −= dθ, 2: w += dw, 3: w −= dw; θ wraps to [0, 2π), w is clipped to the width
range. The observation is the last 3 frames, oldest first, ``(S, S, 3) uint8``; frame k holds
``object + 2 * gripper`` per pixel (0 background, 1 object, 2 gripper, 3 both), with "gripper" the
open footprint O(θ, w) of ``hybgrax.render``. The paper writes ρ = M_o ∩ M_g but describes it as
the *sum* of the two masks; a plain sum cannot tell object from gripper, the code above can.
At reset all three frames show the initial pose.

Reward: ``reward_scale * (Q(s') − Q(s))``, Q as ``hybgrax.quality.score_pose`` computes it. Why a change in
Q: the undiscounted return of an episode telescopes to ``reward_scale * (Q_T − Q_0)``, the gain
the refinement achieved, so returns are comparable across masks whatever their absolute Q; and
with discount γ < 1 the discounted return equals ``−Q_0 + (1 − γ)/γ · Σ_{t≥1} γ^t Q_t`` (times
the scale): −Q_0 does not depend on the policy, so PPO maximises the discounted *average* Q of
the poses it visits — reach a good pose fast and stay near it. Rewarding Q itself would make
the value scale depend on the mask; potential-based shaping γQ(s') − Q(s) alone would make every
policy equally good.

Termination: never. There is no "stop" among the four actions and the best pose is not known to
the agent, so an episode ends only by truncation after ``max_steps_in_episode`` steps (100 as in
the paper); ``terminated`` is always False and PPO bootstraps the value at truncation.
``hybgrax.rl.refine`` returns the best pose visited, by Q on the observed mask.

Initial poses (``reset``): with probability ``uniform_prob`` (and for masks without any valid
label) θ ~ U[0, 2π), w ~ U[w_min, w_max] — the paper's "Only DRLR"; otherwise one of the mask's
valid labels (weak labels, or GAdaNext outputs put in the same arrays) plus Gaussian noise
(σθ, σw), w clipped. Reset renders one pose; gymnax computes a reset on every step.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import environment, spaces

from hybgrax.grids import training_grid
from hybgrax.grippers import GripperSpec, get_gripper
from hybgrax.quality import (QParams, compute_terms, score_candidates, through_hits,
                              weak_labels)
from hybgrax.render import pixel_grid, render_open, render_pose

__all__ = ["EnvParams", "EnvState", "RefineEnv", "make_env_params", "apply_action",
           "pose_frame", "pose_frame_and_terms", "sample_initial_pose", "ACTIONS", "compute_weak_labels"]

ACTIONS = ("+dtheta", "-dtheta", "+dw", "-dw")
TWO_PI = 2.0 * math.pi
_HIGHEST = jax.lax.Precision.HIGHEST


@struct.dataclass
class EnvParams:
    """Everything the environment needs, on device (pytree; vmap over any field that is float).

    Attributes:
      masks: (N, S, S) bool, the object-mask bank.
      init_thetas, init_widths: (N, K) float32, per-mask initial poses (rad, px).
      init_valid: (N, K) bool, which slots are usable.
      spec: the gripper. q_params: weights of Q.
      dtheta: () rad, rotation step. dw: () px, width step.
      width_min, width_max: () px.
      sigma_theta: () rad, sigma_w: () px: noise added to label starts.
      uniform_prob: () probability of a uniform start.
      reward_scale: () multiplies ΔQ.
      max_steps_in_episode: () int, truncation length.
    """

    masks: jnp.ndarray
    init_thetas: jnp.ndarray
    init_widths: jnp.ndarray
    init_valid: jnp.ndarray
    spec: GripperSpec
    q_params: QParams = QParams()
    dtheta: float = math.radians(5.0)
    dw: float = 2.0
    width_min: float = 9.0
    width_max: float = 49.0
    sigma_theta: float = math.radians(15.0)
    sigma_w: float = 6.0
    uniform_prob: float = 0.0
    reward_scale: float = 0.02
    max_steps_in_episode: int = 100


@struct.dataclass
class EnvState:
    """One environment's state.

    mask_idx: () int32. theta: () float32 rad. width: () float32 px. q: () float32, Q of the
    current pose. q0: () float32 and feasible0: () bool, of the initial pose. frames: (S, S, 3)
    uint8, oldest first. time: () int32, steps taken this episode.
    """

    mask_idx: jnp.ndarray
    theta: jnp.ndarray
    width: jnp.ndarray
    q: jnp.ndarray
    q0: jnp.ndarray
    feasible0: jnp.ndarray
    frames: jnp.ndarray
    time: jnp.ndarray


def apply_action(theta, width, action, dtheta, dw, width_min, width_max):
    """The pose after one action (θ wrapped to [0, 2π), w clipped): theta radians, width px
    and action int32 (0: θ+, 1: θ−, 2: w+, 3: w−) of any broadcastable shapes → (theta,
    width) of their broadcast shape."""
    action = jnp.asarray(action)
    d_t = jnp.where(action == 0, dtheta, jnp.where(action == 1, -dtheta, 0.0))
    d_w = jnp.where(action == 2, dw, jnp.where(action == 3, -dw, 0.0))
    theta = jnp.mod(jnp.asarray(theta, jnp.float32) + d_t, TWO_PI).astype(jnp.float32)
    width = jnp.clip(jnp.asarray(width, jnp.float32) + d_w, width_min, width_max)
    return theta, width.astype(jnp.float32)


def pose_frame(mask, spec: GripperSpec, theta, width):
    """One frame: ``object + 2 * open footprint``, (S, S) uint8."""
    grip = render_open(spec, theta, width, mask.shape[-1])
    return mask.astype(jnp.uint8) + 2 * grip.astype(jnp.uint8)


def pose_frame_and_terms(mask, spec: GripperSpec, theta, width, q_params: QParams):
    """The frame and Q of one pose, rendering once.

    Equal to ``pose_frame`` and ``hybgrax.quality.score_pose`` (tested), but the pixel counts
    and centroid sums are dot products, which on CPU halves the cost of a step against
    ``score_pose``'s masked sums (both exact: integer and half-integer sums below 2^24).

    Args:
      mask: (S, S) bool. theta: () rad. width: () px.

    Returns:
      frame: (S, S) uint8. terms: QTerms of ().
    """
    size = mask.shape[-1]
    open_mask, sweep = render_pose(spec, theta, width, size, q_params.margin)
    m = mask.astype(jnp.float32).reshape(-1)
    x, y = pixel_grid(size)
    cols = np.stack([np.ones(size * size, np.float32), x.reshape(-1), -y.reshape(-1)], 1)
    hit = sweep.reshape(-1).astype(jnp.float32) * m
    n_open = jnp.dot(open_mask.reshape(-1).astype(jnp.float32), m, precision=_HIGHEST)
    sums = jnp.dot(hit, cols, precision=_HIGHEST)
    ok = through_hits(m, theta, width, q_params, size)
    terms = compute_terms(n_open, sums[0], sums[1], sums[2], width, q_params, size, ok)
    frame = mask.astype(jnp.uint8) + 2 * open_mask.astype(jnp.uint8)
    return frame, terms


def sample_initial_pose(key, params: EnvParams, mask_idx):
    """An initial pose for mask ``mask_idx`` (module docstring: label + noise, or uniform).

    Returns:
      theta: () float32 in [0, 2π). width: () float32 in the width range.
    """
    # Two draws only (threefry under vmap is a visible part of a step on CPU).
    k_u, k_n = jax.random.split(key)
    u = jax.random.uniform(k_u, (4,))
    noise = jax.random.normal(k_n, (2,))
    valid = params.init_valid[mask_idx]
    n_valid = jnp.sum(valid)
    # The j-th valid slot, j uniform in [0, n_valid): the first slot whose running count > j.
    j = jnp.minimum((u[0] * n_valid).astype(jnp.int32), jnp.maximum(n_valid - 1, 0))
    slot = jnp.argmax(jnp.cumsum(valid) > j)
    th_l = params.init_thetas[mask_idx, slot] + params.sigma_theta * noise[0]
    w_l = params.init_widths[mask_idx, slot] + params.sigma_w * noise[1]
    th_u = u[1] * TWO_PI
    w_u = params.width_min + u[2] * (params.width_max - params.width_min)
    uniform = (u[3] < params.uniform_prob) | (n_valid == 0)
    theta = jnp.mod(jnp.where(uniform, th_u, th_l), TWO_PI).astype(jnp.float32)
    width = jnp.clip(jnp.where(uniform, w_u, w_l), params.width_min, params.width_max)
    return theta, width.astype(jnp.float32)


class RefineEnv(environment.Environment[EnvState, EnvParams]):
    """Pose refinement on an object mask. See the module docstring."""

    def __init__(self, size: int = 64):
        super().__init__()
        self.size = size

    def __hash__(self):
        return hash((type(self), self.size))

    def __eq__(self, other):
        return type(other) is type(self) and other.size == self.size

    @property
    def default_params(self) -> EnvParams:
        """EnvParams of a built-in bank of 64 random shapes and the 2f gripper (cached)."""
        return _default_params(self.size)

    def _pose(self, params: EnvParams, mask_idx, theta, width):
        return pose_frame_and_terms(params.masks[mask_idx], params.spec, theta, width,
                                    params.q_params)

    def step_env(self, key, state: EnvState, action, params: EnvParams):
        """One action: (obs (S, S, 3) uint8, state, reward () float32, terminated () bool, info).

        ``info``: q, feasible (of the new pose), q0, feasible0 (of the initial pose), all ().
        """
        del key
        theta, width = apply_action(state.theta, state.width, action, params.dtheta, params.dw,
                                    params.width_min, params.width_max)
        frame, terms = self._pose(params, state.mask_idx, theta, width)
        frames = jnp.concatenate([state.frames[..., 1:], frame[..., None]], axis=-1)
        reward = params.reward_scale * (terms.q - state.q)
        new = state.replace(theta=theta, width=width, q=terms.q, frames=frames,
                            time=state.time + 1)
        info = {"q": terms.q, "feasible": terms.feasible, "q0": state.q0,
                "feasible0": state.feasible0}
        return new.frames, new, reward.astype(jnp.float32), jnp.bool_(False), info

    def reset_env(self, key, params: EnvParams):
        """A random mask and initial pose: (obs (S, S, 3) uint8, state)."""
        k_idx, k_pose = jax.random.split(key)
        n = params.masks.shape[0]
        idx = jnp.minimum((jax.random.uniform(k_idx) * n).astype(jnp.int32), n - 1)
        theta, width = sample_initial_pose(k_pose, params, idx)
        return self.reset_to(params, idx, theta, width)

    def reset_to(self, params: EnvParams, mask_idx, theta, width):
        """Start an episode at a given mask and pose: (obs, state)."""
        frame, terms = self._pose(params, mask_idx, theta, width)
        frames = jnp.repeat(frame[..., None], 3, axis=-1)
        state = EnvState(mask_idx=jnp.asarray(mask_idx, jnp.int32),
                         theta=jnp.asarray(theta, jnp.float32),
                         width=jnp.asarray(width, jnp.float32), q=terms.q, q0=terms.q,
                         feasible0=terms.feasible, frames=frames, time=jnp.int32(0))
        return frames, state

    def get_obs(self, state: EnvState, params=None, key=None):
        """The frame stack, (S, S, 3) uint8, oldest first."""
        return state.frames

    def is_terminated(self, state: EnvState, params: EnvParams):
        """Always False: episodes end only by truncation."""
        return jnp.bool_(False)

    @property
    def name(self) -> str:
        """The environment's name, ``"DRLR-Refine"``."""
        return "DRLR-Refine"

    @property
    def num_actions(self) -> int:
        """Number of discrete actions (4, ``ACTIONS``)."""
        return len(ACTIONS)

    def action_space(self, params: EnvParams | None = None):
        """``Discrete(4)``, indices into ``ACTIONS``."""
        return spaces.Discrete(len(ACTIONS))

    def observation_space(self, params: EnvParams | None = None):
        """``Box(0, 3, (S, S, 3), uint8)``, the frame stack."""
        return spaces.Box(0, 3, (self.size, self.size, 3), jnp.uint8)


@partial(jax.jit, static_argnames=("n",))
def _label_batch(masks, spec: GripperSpec, grid, q_params: QParams, n: int):
    def one(mask):
        q, feas = score_candidates(mask, spec, grid, q_params)
        lb = weak_labels(q, feas, grid, n)
        return lb.thetas, lb.widths, lb.valid

    return jax.vmap(one)(masks)


def compute_weak_labels(masks, spec: GripperSpec, q_params: QParams = QParams(), n: int = 10,
                        batch: int = 256):
    """Weak labels (training grid, top ``n`` feasible) for every mask.

    Masks go through one jitted function in fixed batches of ``batch`` (the last one padded),
    so any number of masks compiles once per gripper.

    Returns:
      thetas, widths: (N, n) float32; valid: (N, n) bool (NumPy).
    """
    grid = training_grid((float(spec.width_min), float(spec.width_max)))
    masks = np.asarray(masks, bool)
    outs = []
    for i in range(0, len(masks), batch):
        chunk = masks[i:i + batch]
        pad = np.zeros((batch - len(chunk),) + masks.shape[1:], bool)
        res = _label_batch(jnp.asarray(np.concatenate([chunk, pad])), spec, grid, q_params, n)
        outs.append([np.asarray(r)[:len(chunk)] for r in res])
    return tuple(np.concatenate([o[j] for o in outs]) for j in range(3))


def make_env_params(masks, spec: GripperSpec, *, init_thetas=None, init_widths=None,
                    init_valid=None, q_params: QParams = QParams(), **kwargs: Any) -> EnvParams:
    """EnvParams for a mask bank; computes weak labels when no initial poses are given.

    Args:
      masks: (N, S, S) bool or 0/1.
      spec: the gripper (its width range is the default range).
      init_thetas, init_widths, init_valid: optional (N, K) initial poses (e.g. GAdaNext
        outputs); ``init_valid`` defaults to all True.
      q_params: weights of Q. **kwargs: any other EnvParams field (dtheta, uniform_prob, …).
    """
    masks = np.asarray(masks)
    if masks.ndim != 3 or masks.shape[1] != masks.shape[2] or masks.shape[0] < 1:
        raise ValueError(f"masks must be (N, S, S) with N ≥ 1, got {masks.shape}")
    masks = masks.astype(bool)
    if init_thetas is None:
        init_thetas, init_widths, init_valid = compute_weak_labels(masks, spec, q_params)
    init_thetas = np.asarray(init_thetas, np.float32)
    init_widths = np.asarray(init_widths, np.float32)
    if init_valid is None:
        init_valid = np.ones(init_thetas.shape, bool)
    if not (init_thetas.shape == init_widths.shape == np.shape(init_valid)) or \
            init_thetas.shape[0] != masks.shape[0] or init_thetas.ndim != 2:
        raise ValueError(f"initial poses must be (N, K) with N = {masks.shape[0]}, got "
                         f"{init_thetas.shape}, {init_widths.shape}, {np.shape(init_valid)}")
    kwargs.setdefault("width_min", float(spec.width_min))
    kwargs.setdefault("width_max", float(spec.width_max))
    return EnvParams(masks=jnp.asarray(masks), init_thetas=jnp.asarray(init_thetas),
                     init_widths=jnp.asarray(init_widths),
                     init_valid=jnp.asarray(init_valid, bool), spec=spec, q_params=q_params,
                     **kwargs)


_DEFAULT: dict = {}


def _default_params(size: int) -> EnvParams:
    if size not in _DEFAULT:
        from hybgrax.rl.masks import shape_bank

        masks = shape_bank(jax.random.key(0), 64, size)
        _DEFAULT[size] = make_env_params(masks, get_gripper("2f"))
    return _DEFAULT[size]
