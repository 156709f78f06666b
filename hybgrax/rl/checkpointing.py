"""Checkpoints for DRLR: orbax runner checkpoints (resume) and small shipped policies.

* Runner checkpoints (``save_runner`` / ``restore_runner``): the whole ``RunnerState`` of every
  seed (network and optimizer state, environment states, observations, PRNG key data, update
  counter), written by orbax between jitted chunks. Restoring uses an abstract target built
  from a freshly initialised state, ``jax.tree.map(ocp.utils.to_shape_dtype_struct, state)``,
  so the restored pytree has exactly the structure, shapes and dtypes that the compiled chunk
  expects.
* Policies (``save_policy`` / ``load_policy``): the network parameters of one seed as flax
  msgpack plus ``policy.json`` (network, environment settings, gripper) — a few hundred kB,
  what ``hybgrax/checkpoints/drlr/<gripper>/`` ships and ``refine`` needs.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any, NamedTuple

import jax
import orbax.checkpoint as ocp
from flax import serialization

from hybgrax.quality import QParams
from hybgrax.rl.networks import make_network

__all__ = ["save_runner", "restore_runner", "restore_intact", "latest_step", "Policy",
           "save_policy", "load_policy", "POLICY_FILE", "POLICY_META"]

POLICY_FILE = "policy.msgpack"
POLICY_META = "policy.json"


def _manager(directory: str) -> ocp.CheckpointManager:
    opts = ocp.CheckpointManagerOptions(max_to_keep=2, create=True)
    return ocp.CheckpointManager(os.path.abspath(directory), options=opts)


def latest_step(directory: str) -> int | None:
    """The newest checkpointed update count in ``directory``, or None."""
    if not os.path.isdir(directory):
        return None
    with _manager(directory) as mgr:
        return mgr.latest_step()


def save_runner(directory: str, step: int, runner: Any) -> None:
    """Save a runner pytree at ``step`` (atomic: orbax writes a tmp dir and renames it)."""
    with _manager(directory) as mgr:
        mgr.save(step, args=ocp.args.StandardSave(runner))
        mgr.wait_until_finished()


def restore_runner(directory: str, like: Any, step: int | None = None) -> Any:
    """Restore the runner saved at ``step`` (default: newest) into the structure of ``like``."""
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
    with _manager(directory) as mgr:
        step = mgr.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {directory}")
        return mgr.restore(step, args=ocp.args.StandardRestore(abstract))


def restore_intact(directory: str, like: Any) -> tuple[Any, int] | None:
    """(runner, step) of the newest checkpoint in ``directory`` that restores, or None when
    there is none. A damaged one (a truncated data file, a deleted folder) is skipped with a
    one-line warning, so it costs one checkpoint interval; ValueError when all are damaged."""
    import warnings

    if not os.path.isdir(directory):
        return None
    with _manager(directory) as mgr:
        steps = sorted(mgr.all_steps(), reverse=True)
    for step in steps:
        try:
            return restore_runner(directory, like, step), step
        except Exception as e:  # orbax raises many kinds for a damaged step
            msg = str(e).splitlines()[0][:160] if str(e) else ""
            warnings.warn(f"{os.path.join(directory, str(step))}: damaged checkpoint "
                          f"({type(e).__name__}: {msg}); trying the previous one", stacklevel=2)
    if steps:
        raise ValueError(f"{directory}: no intact checkpoint (steps "
                         f"{', '.join(map(str, steps))} are all damaged)")
    return None


class Policy(NamedTuple):
    """A trained DRLR policy. params: flax params; network: the module; meta: policy.json."""

    params: Any
    network: Any
    meta: dict

    @property
    def dtheta(self) -> float:
        return math.radians(self.meta["dtheta_deg"])

    @property
    def dw(self) -> float:
        return float(self.meta["dw"])

    @property
    def q_params(self) -> QParams:
        return QParams(**self.meta["q_params"])

    @property
    def steps(self) -> int:
        return int(self.meta["max_steps_in_episode"])


def _atomic_write(path: str, data: bytes) -> None:
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def save_policy(directory: str, params: Any, meta: dict) -> None:
    """Write ``policy.msgpack`` and ``policy.json``. ``meta`` needs ``network``,
    ``net_kwargs`` (dict), ``dtheta_deg``, ``dw``, ``q_params`` (dict),
    ``max_steps_in_episode`` and ``gripper``; anything else is kept as is."""
    for k in ("network", "net_kwargs", "dtheta_deg", "dw", "q_params", "max_steps_in_episode",
              "gripper"):
        if k not in meta:
            raise ValueError(f"policy meta lacks {k!r}")
    os.makedirs(directory, exist_ok=True)
    params = jax.device_get(params)
    _atomic_write(os.path.join(directory, POLICY_FILE), serialization.to_bytes(params))
    _atomic_write(os.path.join(directory, POLICY_META),
                  (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode())


def load_policy(directory: str) -> Policy:
    """Load a policy written by ``save_policy`` (or a shipped one)."""
    meta_path = os.path.join(directory, POLICY_META)
    if not os.path.exists(meta_path):
        raise FileNotFoundError(f"no {POLICY_META} in {directory}")
    with open(meta_path) as f:
        meta = json.load(f)
    net = make_network(meta["network"], **{k: tuple(v) if isinstance(v, list) else v
                                           for k, v in meta["net_kwargs"].items()})
    size = int(meta.get("size", 64))
    import jax.numpy as jnp

    like = net.init(jax.random.key(0), jnp.zeros((1, size, size, 3), jnp.uint8))
    with open(os.path.join(directory, POLICY_FILE), "rb") as f:
        params = serialization.from_bytes(like, f.read())
    return Policy(params=params, network=net, meta=meta)
