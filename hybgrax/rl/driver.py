"""The chunked DRLR training driver: K updates per jitted call, I/O between calls, resumable.

``train_chunked`` vmaps ``make_trainer(config).run`` over seeds (and per-seed hyperparameters),
compiles one chunk of ``chunk`` updates, and between chunks shows progress (tqdm), appends the
chunk's metrics to ``<workdir>/metrics.jsonl`` and writes an orbax checkpoint of the whole runner
state to ``<workdir>/checkpoints`` (all through ``hybgrax.rl.io``). Started again on the same
workdir, it restores the newest checkpoint and continues (``hybgrax.train.common.resume_run``,
the other trainers' resume step: a checkpoint of another network, env count or seed count is
refused with a clear error); because a chunk is the same scanned update as the uninterrupted
``train`` and the PRNG key lives in the runner state, the result equals an uninterrupted run
with the same key (tested).
"""

from __future__ import annotations

import collections
import contextlib
import functools
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hybgrax.rl import io
from hybgrax.rl.env import EnvParams
from hybgrax.rl.ppo import PPOConfig, PPOHParams, RunnerState, make_trainer

__all__ = ["TrainResult", "train_chunked", "seed_keys", "broadcast_hparams", "read_metrics"]



class TrainResult(NamedTuple):
    """runner: RunnerState with a leading seed axis. metrics: dict name → (U, seeds) NumPy
    (all updates in the workdir's log, resumed ones included). wall_s: this call's training
    time (compile included); compile_s: its compile time; resumed_from: update or None."""

    runner: RunnerState
    metrics: dict
    wall_s: float
    compile_s: float
    resumed_from: int | None


def seed_keys(seed: int, seeds: int):
    """The per-seed keys: ``jax.random.split(jax.random.key(seed), seeds)``."""
    return jax.random.split(jax.random.key(seed), seeds)


def broadcast_hparams(hparams: PPOHParams | None, seeds: int) -> PPOHParams:
    """Give every field a leading (seeds,) axis (scalars are repeated)."""
    hparams = PPOHParams() if hparams is None else hparams
    return jax.tree.map(lambda v: jnp.broadcast_to(jnp.asarray(v, jnp.float32), (seeds,)),
                        hparams)


def read_metrics(workdir: str, upto: int | None = None) -> list[dict]:
    """Metric records (one per update) from ``metrics.jsonl``, those with update ≤ upto."""
    return [r for r in io.metrics_log(workdir).read() if upto is None or r["update"] <= upto]


@functools.lru_cache(maxsize=8)
def _jitted(config: PPOConfig):
    """(jitted vmapped init, k → jitted vmapped run of k updates), cached per config."""
    trainer = make_trainer(config)
    init = jax.jit(jax.vmap(trainer.init, in_axes=(0, 0, None)))

    @functools.lru_cache(maxsize=4)
    def run_k(k: int):
        return jax.jit(jax.vmap(lambda r, h, e: trainer.run(r, h, e, k), in_axes=(0, 0, None)))

    return init, run_k


_COMPILED: dict = collections.defaultdict(dict)  # config → {(k, signature): executable}


def _signature(tree) -> tuple:
    leaves, treedef = jax.tree.flatten(tree)
    return (str(treedef),) + tuple((np.shape(x), str(np.asarray(x).dtype) if not hasattr(
        x, "dtype") else str(x.dtype)) for x in leaves)


def _model_entry(config: PPOConfig, seeds: int) -> dict:
    """What must match for a checkpoint to resume into this run (``resume_run``): the
    runner's shapes (network, envs, steps, patch size, seeds). ``num_updates`` may change: a
    finished run is continued by asking for more updates."""
    return {"network": config.network, "net_kwargs": [list(kv) for kv in config.net_kwargs],
            "num_envs": config.num_envs, "num_steps": config.num_steps, "size": config.size,
            "seeds": seeds}


def train_chunked(config: PPOConfig, env_params: EnvParams, workdir: str, *, seeds: int = 1,
                  seed: int = 0, hparams: PPOHParams | None = None, chunk: int = 10,
                  progress: bool = True, resume: bool = True, max_chunks: int | None = None,
                  checkpoint: bool = True) -> TrainResult:
    """Train ``seeds`` runs in parallel for ``config.num_updates`` updates, resumably.

    Args:
      config: static PPO settings. env_params: the environment (shared by all seeds).
      workdir: output directory (created).
      seeds: number of parallel runs. seed: integer seed of ``seed_keys``.
      hparams: per-seed (leading axis ``seeds``) or shared hyperparameters.
      chunk: updates per jitted call (the last chunk may be shorter: one more compile).
      progress: show a tqdm bar. resume: continue from the newest checkpoint in workdir.
      max_chunks: stop after this many chunks (simulates an interruption; tests).
      checkpoint: write orbax checkpoints between chunks.
    """
    if chunk < 1 or seeds < 1:
        raise ValueError(f"chunk and seeds must be ≥ 1, got chunk={chunk}, seeds={seeds}")
    init, run_k = _jitted(config)
    hp = hparams if hparams is not None and np.ndim(jax.tree.leaves(hparams)[0]) == 1 \
        else broadcast_hparams(hparams, seeds)
    t_start = time.perf_counter()
    runner = init(seed_keys(seed, seeds), hp, env_params)
    run_config = {"kind": "drlr", "seeds": seeds, "seed": seed, "chunk": chunk,
                  "num_updates": int(config.num_updates), "model": _model_entry(config, seeds)}
    with contextlib.closing(io.checkpointer(workdir)) as ckpt:  # creates workdir
        log = io.metrics_log(workdir)
        runner, done = io.resume(ckpt, log, runner, run_config, resume=resume)
        resumed = done if done else None  # a checkpoint is written after ≥ 1 update
        rows = log.read()

        compile_s = 0.0

        def chunk_fn(k: int):
            nonlocal compile_s
            sig = (k, _signature((runner, hp, env_params)))
            if sig not in _COMPILED[config]:
                t = time.perf_counter()
                _COMPILED[config][sig] = run_k(k).lower(runner, hp, env_params).compile()
                compile_s += time.perf_counter() - t
            return _COMPILED[config][sig]

        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=config.num_updates, initial=done, unit="upd", desc="drlr")
        n_chunks = 0
        while done < config.num_updates and (max_chunks is None or n_chunks < max_chunks):
            k = min(chunk, config.num_updates - done)
            runner, metrics = chunk_fn(k)(runner, hp, env_params)
            metrics = jax.device_get(metrics)  # dict of (seeds, k)
            for i in range(k):
                rows.append({"update": done + i,
                             **{m: np.asarray(v)[:, i].tolist() for m, v in metrics.items()}})
                log.write(rows[-1])
            done += k
            n_chunks += 1
            if checkpoint:
                ckpt.save(runner, run_config, step=done)
                ckpt.wait()
            if bar is not None:
                last = rows[-1]
                bar.set_postfix(feasible=f"{np.mean(last['feasible']):.3f}",
                                q=f"{np.mean(last['q']):.2f}")
                bar.update(k)
        if bar is not None:
            bar.close()
        wall = time.perf_counter() - t_start
        names = rows[0].keys() - {"update"} if rows else []
        stacked = {m: np.asarray([r[m] for r in rows]) for m in names}
        return TrainResult(runner=runner, metrics=stacked, wall_s=wall, compile_s=compile_s,
                           resumed_from=resumed)
