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

The pure parts (parameters, state, one action, one frame and its Q, the initial-pose draw, weak
labels) are in ``hybgrax.rl.mdp``, which does not import gymnax; they are re-exported here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from gymnax.environments import environment, spaces

from hybgrax.grippers import get_gripper
from hybgrax.rl.mdp import (ACTIONS, EnvParams, EnvState, apply_action, compute_weak_labels,
                            make_env_params, pose_frame, pose_frame_and_terms,
                            sample_initial_pose)

__all__ = ["EnvParams", "EnvState", "RefineEnv", "make_env_params", "apply_action",
           "pose_frame", "pose_frame_and_terms", "sample_initial_pose", "ACTIONS", "compute_weak_labels"]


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


_DEFAULT: dict = {}


def _default_params(size: int) -> EnvParams:
    if size not in _DEFAULT:
        from hybgrax.rl.masks import shape_bank

        masks = shape_bank(jax.random.key(0), 64, size)
        _DEFAULT[size] = make_env_params(masks, get_gripper("2f"))
    return _DEFAULT[size]
