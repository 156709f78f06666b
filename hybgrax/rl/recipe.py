"""The DRLR training recipe behind ``hybgrax train drlr``: data → env → chunked PPO → eval → export.

``load_masks(data)`` accepts ``shapes`` / ``shapes:N`` (the generated bank of
``hybgrax.rl.masks``, N masks, default 4096) or a directory / file of mask ``.npy``/``.npz`` files
(``load_mask_set``; the Data issue's patch-set schema). Masks are split 9:1 into train and
held-out test sets (``split_indices``); weak labels come from the files when they carry them
for this gripper, else they are computed (``compute_weak_labels``).

``train_drlr`` trains, picks the seed with the best mean Q over the last tenth of training,
evaluates patch success on the held-out masks before/after refinement from perturbed weak labels
(σθ = 15°, σw = 6 px) and from uniform starts, and writes the policy (``save_policy``) with its
metrics to ``<workdir>/policy``.
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import numpy as np

from hybgrax.grippers import GripperSpec
from hybgrax.rl.io import load_mask_set, save_policy
from hybgrax.rl.driver import train_chunked
from hybgrax.rl.env import EnvParams, make_env_params
from hybgrax.rl.masks import MaskSet, shape_bank, split_indices
from hybgrax.quality import q_params_dict
from hybgrax.rl.ppo import PPOConfig, PPOHParams
from hybgrax.rl.refine import evaluate_refinement

__all__ = ["load_masks", "split_env_params", "evaluate_policy", "train_drlr"]

DEFAULT_SHAPES = 4096


def load_masks(data: str, gripper: str | None = None, seed: int = 0) -> MaskSet:
    """``shapes[:N]`` → generated masks from ``seed``; anything else → ``load_mask_set``."""
    if data == "shapes" or data.startswith("shapes:"):
        n = int(data.split(":", 1)[1]) if ":" in data else DEFAULT_SHAPES
        return MaskSet(masks=shape_bank(jax.random.key(seed), n), source=f"shapes:{n}@{seed}")
    return load_mask_set(data, gripper)


def mask_env_params(mask_set: MaskSet, spec: GripperSpec, **env_kwargs) -> EnvParams:
    """EnvParams over every mask of ``mask_set``, its labels as initial poses when it has
    them (else ``make_env_params`` computes weak labels)."""
    kw = {}
    if mask_set.label_thetas is not None:
        kw = dict(init_thetas=mask_set.label_thetas, init_widths=mask_set.label_widths,
                  init_valid=mask_set.label_valid)
    return make_env_params(mask_set.masks, spec, **kw, **env_kwargs)


def split_env_params(mask_set: MaskSet, spec: GripperSpec, *, test_fraction: float = 0.1,
                     seed: int = 0, **env_kwargs) -> tuple[EnvParams, EnvParams]:
    """(train, test) EnvParams over a 9:1 split of the masks (labels computed if absent)."""
    tr, te = split_indices(len(mask_set.masks), test_fraction, seed)
    if len(te) == 0:
        raise ValueError(f"need at least 2 masks for a train/test split, got "
                         f"{len(mask_set.masks)}")

    return (mask_env_params(mask_set.take(tr), spec, **env_kwargs),
            mask_env_params(mask_set.take(te), spec, **env_kwargs))


def evaluate_policy(params, network, test: EnvParams, key, starts: int = 4) -> dict:
    """Held-out patch success before/after refinement, with the two controls that separate
    what the policy learned from what best-by-Q selection alone gives.

    Starts: perturbed weak labels (the env's label starts) and uniform. For each: the trained
    policy returning the best visited pose (what ``refine`` does), the trained policy's last
    pose, and an untrained (freshly initialised) policy with best-by-Q selection.
    """
    steps = int(test.max_steps_in_episode)
    size = test.masks.shape[-1]
    untrained = network.init(jax.random.key(12345), np.zeros((1, size, size, 3), np.uint8))
    out = {}
    for name, p in (("weak_labels", test), ("uniform", test.replace(uniform_prob=1.0))):
        k = jax.random.fold_in(key, len(out))  # same starts for the three rows of one kind
        out[name] = evaluate_refinement(params, network, p, k, starts_per_mask=starts,
                                        steps=steps)
        out[name]["success_after_last_pose"] = evaluate_refinement(
            params, network, p, k, starts_per_mask=starts, steps=steps,
            select="last")["success_after"]
        out[name]["success_after_untrained_policy"] = evaluate_refinement(
            untrained, network, p, k, starts_per_mask=starts, steps=steps)["success_after"]
    return out


def train_drlr(mask_set: MaskSet, spec: GripperSpec, workdir: str, config: PPOConfig, *,
               hparams: PPOHParams | None = None, seeds: int = 1, seed: int = 0,
               chunk: int = 10, uniform_prob: float = 0.0, eval_starts: int = 4,
               progress: bool = True, command: str = "", q_params=None) -> dict:
    """Train DRLR for one gripper, evaluate on held-out masks, export the best seed's policy.
    ``q_params``: the Q of the reward (default ``QParams()``, the paper's; recorded in the
    policy's card, and ``HybGrasp`` scores with it).

    Returns:
      A summary dict (also in ``<workdir>/policy/policy.json`` under ``"card"``).
    """
    q_kw = {} if q_params is None else {"q_params": q_params}
    train_p, test_p = split_env_params(mask_set, spec, seed=seed, uniform_prob=uniform_prob,
                                       **q_kw)
    t0 = time.perf_counter()
    res = train_chunked(config, train_p, workdir, seeds=seeds, seed=seed, hparams=hparams,
                        chunk=chunk, progress=progress)
    q = res.metrics["q"]  # (U, seeds)
    tail = max(1, q.shape[0] // 10)
    best = int(np.argmax(q[-tail:].mean(axis=0)))
    params = jax.tree.map(lambda v: v[best], res.runner.params)
    ev = evaluate_policy(params, config.make_network(), test_p, jax.random.key(seed + 1),
                         eval_starts)
    net_kwargs = {k: list(v) if isinstance(v, tuple) else v for k, v in config.net_kwargs}
    hp = PPOHParams() if hparams is None else hparams
    card = {
        "data": mask_set.source, "n_train": int(train_p.masks.shape[0]),
        "n_test": int(test_p.masks.shape[0]), "command": command,
        "train_wall_s_this_call": round(res.wall_s, 1), "compile_s": round(res.compile_s, 1),
        "resumed_from": res.resumed_from, "seeds": seeds, "best_seed": best,
        "env_steps_per_seed": config.num_updates * config.steps_per_update,
        "ppo_config": {k: v for k, v in dataclasses.asdict(config).items() if k != "net_kwargs"},
        "hparams": {k: float(np.asarray(v).reshape(-1)[best if np.size(v) > 1 else 0])
                    for k, v in dataclasses.asdict(hp).items()},
        "final_train_q": float(q[-tail:, best].mean()),
        "final_train_feasible": float(res.metrics["feasible"][-tail:, best].mean()),
        "eval": ev, "total_s": round(time.perf_counter() - t0, 1),
    }
    meta = {"network": config.network, "net_kwargs": net_kwargs, "size": config.size,
            "dtheta_deg": math.degrees(float(train_p.dtheta)), "dw": float(train_p.dw),
            "q_params": q_params_dict(train_p.q_params),
            "max_steps_in_episode": int(train_p.max_steps_in_episode),
            "gripper": spec.name, "card": card}
    save_policy(f"{workdir}/policy", params, meta)
    return card

