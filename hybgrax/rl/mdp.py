"""The DRLR refinement MDP's pure parts, without gymnax: the parameters and state, one action,
one frame and its Q, the initial-pose draw, the mask bank's weak labels.

``hybgrax.rl.env`` wraps them as a gymnax ``Environment`` (its docstring states the MDP: actions,
observation, reward, termination, initial poses) and re-exports them. They live here so that
inference (``hybgrax.rl.refine``, the pipeline, the CLI) does not import gymnax, which costs
about 2 s at every start (it imports its own example environments, seaborn and scipy.stats).
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hybgrax.grids import training_grid
from hybgrax.grippers import GripperSpec
from hybgrax.quality import (QParams, compute_terms, score_candidates, through_hits,
                              weak_labels)
from hybgrax.render import pixel_grid, render_open, render_pose

__all__ = ["ACTIONS", "EnvParams", "EnvState", "apply_action", "compute_weak_labels",
           "make_env_params", "pose_frame", "pose_frame_and_terms", "sample_initial_pose"]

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
