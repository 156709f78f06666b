"""Greedy DRLR refinement at inference time, and the patch-success evaluation of a policy.

``refine`` runs the policy greedily (argmax action) for ``steps`` steps on a batch of observed
object masks and returns the **best pose visited, by Q on the observed mask** (the initial pose
included). Why not the last pose: the action set has no "stop", so a greedy policy that has
reached a good pose keeps moving — typically it oscillates between neighbours of the optimum,
and the last pose is an arbitrary member of that cycle. Q on the observed mask is what the
policy was trained to raise and is available at run time (no ground truth is used), and taking
the maximum over the trajectory guarantees the result is never worse than the start on that
mask. ``select="last"`` returns the last pose instead (for comparison).

**Stopping at the cycle** (``select="best"``): the greedy policy is a deterministic function of
its state — the last three poses' frames on a fixed mask — so once the last three poses equal
the three of ``p`` steps before, every later step repeats that cycle and no unseen pose can
become the best. ``refine`` then stops (checked for periods ``p ≤ MAX_PERIOD``, poses equal
within ``POSE_TOL``; a batch stops when every member has), and returns what the full
``steps`` would (up to float rounding of θ in the cycle). The shipped policies enter such a
cycle after a median 14–16 steps of their 100 (p90 18–22; measured on 256 test patches each of
``2f``, ``3f-v1``, ``4f-v2``, a few ``4f-v2`` trajectories run to the end), which is most of
the pipeline's refinement time.
"""

from __future__ import annotations

import functools
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hybgrax.grippers import GripperSpec
from hybgrax.quality import QParams, score_pose
from hybgrax.rl.mdp import EnvParams, apply_action, pose_frame_and_terms, sample_initial_pose

__all__ = ["RefineResult", "refine", "refine_policy", "evaluate_refinement", "MAX_PERIOD"]

MAX_PERIOD = 8  # longest cycle looked for (poses kept: 3 + MAX_PERIOD)
POSE_TOL = (1e-4, 1e-3)  # rad, px: poses this close render the same frame


@struct.dataclass
class RefineResult:
    """Per patch, (B,) arrays: theta (rad), width (px), q, feasible (on the observed mask) of
    the returned pose; q0, feasible0 of the start; best_step: int32, when the best pose was
    reached (0 = the start); steps_run: int32, the policy steps taken (fewer than ``steps``
    when the batch stopped at its cycles, module docstring)."""

    theta: jnp.ndarray
    width: jnp.ndarray
    q: jnp.ndarray
    feasible: jnp.ndarray
    q0: jnp.ndarray
    feasible0: jnp.ndarray
    best_step: jnp.ndarray
    steps_run: jnp.ndarray


@partial(jax.jit, static_argnames=("network", "steps", "select"))
def refine(policy_params, obs_mask, spec: GripperSpec, theta0, w0, *, network,
           q_params: QParams = QParams(), dtheta=float(np.radians(5.0)), dw=2.0,
           steps: int = 100, select: str = "best") -> RefineResult:
    """Refine a batch of poses with a trained policy.

    Args:
      policy_params: the network's parameters.
      obs_mask: (B, S, S) bool, observed object masks.
      spec: the gripper (its width range bounds w).
      theta0: (B,) float32 radians. w0: (B,) float32 px.
      network: the flax module (static; ``Policy.network``).
      q_params, dtheta (rad), dw (px): as in training (``Policy`` has them).
      steps: static number of policy steps. select: ``"best"`` or ``"last"`` (module doc).

    Returns:
      RefineResult of (B,) arrays.
    """
    if select not in ("best", "last"):
        raise ValueError(f"select must be 'best' or 'last', got {select!r}")
    obs_mask = jnp.asarray(obs_mask)
    if obs_mask.ndim != 3:
        raise ValueError(f"obs_mask must be (B, S, S), got {obs_mask.shape}")
    wmin, wmax = spec.width_min, spec.width_max
    theta0 = jnp.mod(jnp.asarray(theta0, jnp.float32), 2 * jnp.pi)
    w0 = jnp.clip(jnp.asarray(w0, jnp.float32), wmin, wmax)
    pose = jax.vmap(pose_frame_and_terms, in_axes=(0, None, 0, 0, None))
    frame0, terms0 = pose(obs_mask, spec, theta0, w0, q_params)
    frames0 = jnp.repeat(frame0[..., None], 3, axis=-1)
    best0 = (theta0, w0, terms0.q, terms0.feasible, jnp.zeros_like(theta0, jnp.int32))

    def step(frames, theta, width, best, t):
        logits, _ = network.apply(policy_params, frames)
        action = jnp.argmax(logits, axis=-1)
        theta, width = apply_action(theta, width, action, dtheta, dw, wmin, wmax)
        frame, terms = pose(obs_mask, spec, theta, width, q_params)
        frames = jnp.concatenate([frames[..., 1:], frame[..., None]], axis=-1)
        better = terms.q > best[2]
        new = (theta, width, terms.q, terms.feasible, jnp.full_like(best[4], t + 1))
        best = jax.tree.map(lambda n, b: jnp.where(better, n, b), new, best)
        return frames, theta, width, best, terms

    if select == "last":
        def body(carry, t):
            frames, theta, width, best, terms = step(*carry, t)
            return (frames, theta, width, best), (terms.q, terms.feasible)

        (_, theta, width, best), (qs, feas) = jax.lax.scan(
            body, (frames0, theta0, w0, best0), jnp.arange(steps))
        best = (theta, width, qs[-1], feas[-1], jnp.full_like(best[4], steps))
        ran = jnp.int32(steps)
    else:
        h = 3 + MAX_PERIOD  # the last h poses, newest last; NaN until visited
        hist0 = jnp.full(theta0.shape + (h, 2), jnp.nan, jnp.float32)
        hist0 = hist0.at[..., -1, :].set(jnp.stack([theta0, w0], axis=-1))

        def cycling(hist):  # a period p: the last three poses equal the three p steps before
            def same(i, k):
                a, b = hist[..., i, :], hist[..., k, :]
                d_th = jnp.abs(jnp.mod(a[..., 0] - b[..., 0] + jnp.pi, 2 * jnp.pi) - jnp.pi)
                return (d_th < POSE_TOL[0]) & (jnp.abs(a[..., 1] - b[..., 1]) < POSE_TOL[1])

            per = [same(h - 1, h - 1 - p) & same(h - 2, h - 2 - p) & same(h - 3, h - 3 - p)
                   for p in range(1, MAX_PERIOD + 1)]
            return functools.reduce(jnp.logical_or, per)

        def cond(c):
            t, _, _, _, _, hist = c
            return (t < steps) & ~jnp.all(cycling(hist))

        def body(c):
            t, frames, theta, width, best, hist = c
            frames, theta, width, best, _ = step(frames, theta, width, best, t)
            hist = jnp.concatenate([hist[..., 1:, :], jnp.stack([theta, width], -1)[..., None, :]],
                                   axis=-2)
            return t + 1, frames, theta, width, best, hist

        out = jax.lax.while_loop(cond, body, (jnp.int32(0), frames0, theta0, w0, best0, hist0))
        ran, best = out[0], out[4]
    return RefineResult(theta=best[0], width=best[1], q=best[2], feasible=best[3],
                        q0=terms0.q, feasible0=terms0.feasible, best_step=best[4],
                        steps_run=jnp.full_like(best[4], ran))


def refine_policy(policy, obs_mask, spec: GripperSpec, theta0, w0, select: str = "best"):
    """``refine`` with the network and environment settings of a loaded ``Policy``."""
    return refine(policy.params, obs_mask, spec, theta0, w0, network=policy.network,
                  q_params=policy.q_params, dtheta=policy.dtheta, dw=policy.dw,
                  steps=policy.steps, select=select)


def evaluate_refinement(policy_params: Any, network, env_params: EnvParams, key, *,
                        starts_per_mask: int = 1, steps: int = 100, select: str = "best",
                        batch: int = 512, true_masks=None) -> dict:
    """Patch success (DESIGN.md) before and after refinement on every mask of ``env_params``.

    Starts are drawn as the environment's reset draws them (``sample_initial_pose``: perturbed
    labels or uniform, per ``env_params``). Success is judged on ``true_masks`` (default: the
    observed masks themselves) with the same footprint/sweep check as Q's ``feasible``.

    Returns:
      dict: success_before, success_after (fractions), q_gain (mean Q after − before on the
      observed mask), n (patches evaluated).
    """
    masks = env_params.masks
    n = masks.shape[0]
    idx = jnp.repeat(jnp.arange(n), starts_per_mask)
    keys = jax.random.split(key, idx.shape[0])
    th0, w0 = jax.vmap(sample_initial_pose, in_axes=(0, None, 0))(keys, env_params, idx)
    truth = masks if true_masks is None else jnp.asarray(true_masks)
    check = jax.jit(jax.vmap(lambda m, t, w: score_pose(m, env_params.spec, t, w,
                                                        env_params.q_params).feasible))
    before, after, gain = [], [], []
    for i in range(0, idx.shape[0], batch):
        sl = slice(i, i + batch)
        res = refine(policy_params, masks[idx[sl]], env_params.spec, th0[sl], w0[sl],
                     network=network, q_params=env_params.q_params, dtheta=env_params.dtheta,
                     dw=env_params.dw, steps=steps, select=select)
        before.append(np.asarray(check(truth[idx[sl]], th0[sl], w0[sl])))
        after.append(np.asarray(check(truth[idx[sl]], res.theta, res.width)))
        gain.append(np.asarray(res.q - res.q0))
    before, after, gain = (np.concatenate(v) for v in (before, after, gain))
    return {"success_before": float(before.mean()), "success_after": float(after.mean()),
            "q_gain": float(gain.mean()), "n": int(before.size)}
