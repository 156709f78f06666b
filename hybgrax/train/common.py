"""Training machinery shared by GR-ConvNet and GAdaNext: mesh, state, checkpoints, logs, loop.

* Data parallel: the state is replicated and each batch is sharded along the ``data`` axis of a
  1-D ``jax.sharding.Mesh`` over all devices (``make_data_mesh``); the step is one jitted
  function whose loss is the mean over the *global* batch, so the result does not depend on
  the number of devices. Multi-host: call ``init_distributed()`` first (``--distributed``);
  each process then feeds its own rows of the global batch
  (``jax.make_array_from_process_local_data``).
* Checkpoints: orbax ``CheckpointManager`` under ``<workdir>/checkpoints``: the ``TrainState``
  (params, BatchNorm stats, optimizer state, step) and the run config as JSON. Saves are atomic
  (orbax writes a temporary folder and renames it), so a kill leaves the last finished step.
  Restores use the abstract target ``jax.tree.map(ocp.utils.to_shape_dtype_struct, state)``.
* Logs: ``<workdir>/metrics.jsonl``, one JSON object per line ``{"step", "split", ...}``; on
  resume, lines after the restored step are dropped (atomic rewrite) so the log has no
  duplicated steps.
* Determinism: the batch of step ``s`` and its PRNG key depend only on (seed, s), so a resumed
  run computes exactly what an uninterrupted one would have.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp
from flax import struct
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

from hybgrax.jsonio import json_line

INIT_PRNG_NOTE = """Parameters are initialised from an ``rbg`` PRNG key made from the integer seed:
on this CPU a jitted Flax init with the default threefry keys compiles for 10-20 s (threefry is
unrolled per parameter), with ``rbg`` in 3-5 s. Training-step keys stay threefry
(``step_key``), whose values do not depend on how the batch is sharded."""

__all__ = ["INIT_PRNG_NOTE", "TrainState", "make_data_mesh", "init_distributed", "replicate", "shard_batch",
           "batch_indices", "split_groups", "Checkpointer", "MetricsLog", "run_loop",
           "step_key", "load_trained", "check_finite", "resume_run", "batch_getter"]


@struct.dataclass
class TrainState:
    """step: () int32; params; batch_stats (empty dict when unused); opt_state."""

    step: Any
    params: Any
    batch_stats: Any
    opt_state: Any



class NestedModelConfig:
    """``to_dict``/``from_dict`` for a frozen training-config dataclass whose ``model`` field is
    a model config with its own ``to_dict``/``from_dict`` (shared by the two trainers)."""

    def to_dict(self) -> dict:
        """A JSON-able dict, ``model`` as its own ``to_dict``."""
        d = dataclasses.asdict(self)
        d["model"] = self.model.to_dict()
        return d

    @classmethod
    def _model_cls(cls):
        return type(cls.__dataclass_fields__["model"].default)

    @classmethod
    def from_dict(cls, d: dict):
        """From a ``to_dict`` dict (the inverse of ``to_dict``)."""
        d = dict(d)
        d["model"] = cls._model_cls().from_dict(d["model"])
        return cls(**d)

    @classmethod
    def read_model(cls, d: dict) -> dict:
        """A saved "model" entry as this code reads it (``from_dict`` then ``to_dict``: fields
        added since take their defaults); ``resume_run``'s ``read_model``."""
        return cls._model_cls().from_dict(d).to_dict()


def init_distributed() -> None:
    """``jax.distributed.initialize()`` (cluster settings from the environment), once.

    Must run before any other JAX call (the CLI calls it first thing with ``--distributed``).
    """
    if not getattr(init_distributed, "done", False):
        jax.distributed.initialize()
        init_distributed.done = True


def make_data_mesh(devices=None) -> jax.sharding.Mesh:
    """A 1-D mesh ``("data",)`` over ``devices`` (default: all devices of all processes).

    ``jax.make_mesh`` defaults to Explicit axis types in this jax version; the step relies on
    sharding propagation, so the axis is made Auto.
    """
    devices = list(jax.devices() if devices is None else devices)
    return jax.make_mesh((len(devices),), ("data",), axis_types=(jax.sharding.AxisType.Auto,),
                         devices=devices)


def replicate(mesh, tree):
    """Place a pytree on every device of ``mesh``."""
    return jax.device_put(tree, NamedSharding(mesh, P()))


def shard_batch(mesh, batch: dict) -> dict:
    """Host arrays (this process's rows of the global batch) → global arrays sharded on ``data``.

    The global batch size must be a multiple of the number of devices.
    """
    sharding = NamedSharding(mesh, P("data"))
    n = mesh.devices.size
    out = {}
    for k, v in batch.items():
        v = np.asarray(v)
        if (v.shape[0] * jax.process_count()) % n:
            raise ValueError(f"global batch {v.shape[0] * jax.process_count()} is not a multiple "
                             f"of the {n} devices")
        out[k] = jax.make_array_from_process_local_data(sharding, v)
    return out


def step_key(seed: int, step: int):
    """The PRNG key of one training step: depends only on (seed, step)."""
    return jax.random.fold_in(jax.random.key(seed), step)


def batch_indices(step: int, batch_size: int, n: int, seed: int) -> np.ndarray:
    """The example indices of step ``step``: epochs of fresh permutations, (batch_size,) int64.

    Depends only on (step, batch_size, n, seed), so a resumed run sees the same batches.
    """
    if n < 1:
        raise ValueError("no training examples")
    pos = step * batch_size + np.arange(batch_size, dtype=np.int64)
    epochs, within = pos // n, pos % n
    out = np.empty(batch_size, np.int64)
    for e in np.unique(epochs):
        perm = np.random.default_rng([seed, int(e)]).permutation(n)
        sel = epochs == e
        out[sel] = perm[within[sel]]
    return out


def split_groups(groups: np.ndarray, val_fraction: float, seed: int):
    """Train / validation indices, splitting by group (e.g. source image) so no group is in both.

    Args:
      groups: (N,) group id per example. val_fraction: in [0, 1).

    Returns:
      (train_idx, val_idx) int64 arrays.
    """
    if not 0 <= val_fraction < 1:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    uniq = np.unique(groups)
    perm = np.random.default_rng([seed, 12345]).permutation(len(uniq))
    n_val = int(round(val_fraction * len(uniq)))
    if val_fraction > 0 and len(uniq) > 1:
        n_val = min(max(n_val, 1), len(uniq) - 1)
    val_groups = uniq[perm[:n_val]]
    is_val = np.isin(groups, val_groups)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


class Checkpointer:
    """Orbax checkpoints of a TrainState plus the run's JSON config under ``<workdir>/checkpoints``."""

    def __init__(self, workdir, *, max_to_keep: int = 3):
        self.directory = Path(workdir).absolute() / "checkpoints"
        self.manager = ocp.CheckpointManager(
            self.directory, options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep,
                                                                 create=True),
            item_names=("state", "config"))

    def latest_step(self) -> int | None:
        """The newest saved step, or None when there is none."""
        return self.manager.latest_step()

    def save(self, state, config: dict, step: int | None = None) -> None:
        """Save ``state`` (a TrainState, or any pytree with ``step`` given) and ``config``."""
        step = int(jax.device_get(state.step)) if step is None else int(step)
        self.manager.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                                        config=ocp.args.JsonSave(config)))

    def restore(self, like: TrainState, step: int | None = None) -> tuple[TrainState, dict]:
        """Restore into the structure, shapes, dtypes and shardings of ``like``: ``step``, or
        the newest intact checkpoint (a damaged one is skipped with a one-line warning, so a
        truncated file costs one checkpoint interval, not the run)."""
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        out = self._first_intact(step, lambda s: self.manager.restore(s, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract), config=ocp.args.JsonRestore())))
        return out["state"], out["config"]

    def read_config(self, step: int | None = None) -> dict:
        """The run config saved with ``step``, or with the newest checkpoint whose config is
        intact. Damaged ones are skipped without a warning: the ``restore`` that follows
        gives it (once)."""
        return self._first_intact(step, lambda s: self.manager.restore(s, args=ocp.args.Composite(
            config=ocp.args.JsonRestore())), warn=False)["config"]

    def _first_intact(self, step, read, warn: bool = True):
        steps = sorted(self.manager.all_steps(), reverse=True) if step is None else [step]
        if not steps:
            raise FileNotFoundError(f"no checkpoint in {self.directory}")
        why = ""
        for i, s in enumerate(steps):
            try:
                return read(s)
            except Exception as e:  # orbax raises many kinds for a damaged step
                why = f"{type(e).__name__}: {_first_words(str(e))}".rstrip(": ")
                if step is not None:
                    raise ValueError(f"{self.directory / str(s)}: damaged checkpoint "
                                     f"({why})") from None
                if warn and i + 1 < len(steps):
                    warnings.warn(f"{self.directory / str(s)}: damaged checkpoint ({why}); "
                                  f"trying step {steps[i + 1]}", stacklevel=3)
        raise ValueError(f"{self.directory}: no intact checkpoint (steps "
                         f"{', '.join(map(str, steps))} are all damaged; step {steps[-1]}: "
                         f"{why})")

    def wait(self) -> None:
        """Block until asynchronous saves have finished."""
        self.manager.wait_until_finished()

    def close(self) -> None:
        """Finish pending saves and release the checkpoint manager."""
        self.manager.wait_until_finished()
        self.manager.close()


def _first_words(text: str, limit: int = 160) -> str:
    """The first line of an error's text, cut at a word boundary near ``limit`` characters
    (orbax's and TensorStore's messages run to several KB)."""
    line = text.strip().splitlines()[0] if text.strip() else ""
    if len(line) <= limit:
        return line
    cut = line.rfind(" ", 0, limit)
    return line[:cut if cut > limit // 2 else limit].rstrip(" ,;:") + " …"


def load_trained(path, kind: str, name: str, abstract_state: Callable[[dict], Any]):
    """(saved config, state) of the latest intact checkpoint of a training workdir (or of its
    ``checkpoints`` folder) written for model ``kind``; ``abstract_state(saved)`` builds the
    (abstract) TrainState to restore into. FileNotFoundError / ValueError name the folder
    (``name``: the model, for the message). The one loader of both trainers' models."""
    path = Path(path)
    workdir = path.parent if path.name == "checkpoints" else path
    if not (workdir / "checkpoints").is_dir():
        raise FileNotFoundError(f"{name} checkpoint not found: {workdir / 'checkpoints'}")
    ckpt = Checkpointer(workdir)
    try:
        if ckpt.latest_step() is None:
            raise FileNotFoundError(f"{name} checkpoint not found in {workdir}")
        saved = ckpt.read_config()
        if saved.get("kind") != kind:
            raise ValueError(f"{workdir} is a {saved.get('kind')!r} checkpoint, not {name}")
        state, _ = ckpt.restore(abstract_state(saved))
    finally:
        ckpt.close()
    check_finite(state.params, f"{name} checkpoint {workdir}")
    return saved, state


def check_finite(params, what: str) -> None:
    """A ValueError naming ``what`` when a parameter pytree holds NaN or ±inf (a run that
    diverged, e.g. with too high a learning rate): such weights give NaN scores everywhere,
    which would read as "no grasp found"."""
    bad = [jax.tree_util.keystr(k) for k, v in jax.tree_util.tree_leaves_with_path(params)
           if not np.isfinite(np.asarray(v)).all()]
    if bad:
        raise ValueError(f"{what}: its weights hold NaN or inf ({len(bad)} of "
                         f"{len(jax.tree.leaves(params))} arrays, e.g. {bad[0]}): a diverged "
                         f"run? Train it again")


class MetricsLog:
    """Append-only JSONL metrics file (written by process 0 only); ``key``: the record field
    that counts progress ("step" for the supervised trainers, "update" for DRLR)."""

    def __init__(self, path, key: str = "step"):
        self.path = Path(path)
        self.key = key
        self.enabled = jax.process_index() == 0

    def truncate_after(self, step: int) -> None:
        """Drop records whose ``key`` is > step (atomically), e.g. after resuming from ``step``."""
        if not (self.enabled and self.path.is_file()):
            return
        keep = [ln for ln in self.path.read_text().splitlines()
                if ln.strip() and json.loads(ln).get(self.key, 0) <= step]
        tmp = self.path.with_suffix(".jsonl.tmp")
        tmp.write_text("".join(ln + "\n" for ln in keep))
        os.replace(tmp, self.path)

    def write(self, record: dict) -> None:
        """Append one record (NumPy / JAX scalars as floats) as strict JSON, a non-finite value
        (a diverged loss) as ``null`` with a warning (``hybgrax.jsonio``); a no-op off process 0."""
        if not self.enabled:
            return
        clean = {k: (float(v) if isinstance(v, (np.floating, np.integer, jax.Array)) else v)
                 for k, v in record.items()}
        with open(self.path, "a") as f:
            f.write(json_line(clean) + "\n")

    def read(self) -> list[dict]:
        """Every record, in file order ([] when there is no file)."""
        if not self.path.is_file():
            return []
        return [json.loads(ln) for ln in self.path.read_text().splitlines() if ln.strip()]


def batch_getter(mesh, data, train_idx: np.ndarray, batch_size: int, seed: int):
    """The trainers' ``get_batch``: step → this process's rows of the step's global batch
    (``batch_indices`` over ``train_idx``), sharded over ``mesh``. ``data``: anything with
    ``take(indices)`` (``GraspData``, ``PatchData``). A batch size the devices do not divide
    is refused (ValueError)."""
    n_dev = mesh.devices.size
    if batch_size % n_dev:
        raise ValueError(f"batch size {batch_size} must be a multiple of the {n_dev} devices")
    rows = batch_size // jax.process_count()
    lo = jax.process_index() * rows

    def get_batch(step: int):
        idx = train_idx[batch_indices(step, batch_size, len(train_idx), seed)]
        return shard_batch(mesh, data.take(idx[lo:lo + rows]))

    return get_batch


def resume_run(ckpt: Checkpointer, log: MetricsLog, state, config: dict, *, resume: bool,
               step_of: Callable[[Any], int], first_key: int,
               read_model: Callable[[dict], dict] | None = None) -> tuple[Any, int]:
    """The one resume step of every trainer (``run_loop``; DRLR's ``train_chunked``).

    With ``resume`` and a checkpoint in ``ckpt``: check that the checkpoint's config has this
    run's "model" entry (a ValueError naming the workdir otherwise: another model's state
    would not fit), restore the newest intact checkpoint into ``state``'s structure and read
    the steps done from it with ``step_of``. Otherwise start at 0. Either way the metrics log
    keeps only the records of steps already done, so a restarted run does not log a step
    twice: ``first_key`` is the log key of the first step's record (1 when records count
    steps done, as ``run_loop``'s do; 0 when they are 0-based update indices, as DRLR's are).

    ``read_model`` reads the saved "model" entry as this code would (the model config's
    ``from_dict`` then ``to_dict``) before the comparison: a field added to the config since
    the checkpoint was written then takes its default, which is what the older code built. So
    a GAdaNext workdir written before ``GAdaNextConfig.arch`` existed resumes as
    ``arch="head"``, where a literal comparison refused it; an entry it cannot read (a field
    this code does not know) is compared as saved, and refused.

    Returns:
      (state, steps done).
    """
    start = 0
    if resume and ckpt.latest_step() is not None:
        saved = ckpt.read_config().get("model")
        if read_model is not None and isinstance(saved, dict):
            try:
                saved = read_model(saved)
            except (TypeError, ValueError):  # a field this code does not know: another model
                pass
        if saved != config.get("model"):
            raise ValueError(f"{ckpt.directory.parent} holds a checkpoint of a different model "
                             f"({saved} vs {config.get('model')}); use another "
                             f"--workdir")
        state, _ = ckpt.restore(state)
        start = step_of(state)
    log.truncate_after(start - 1 + first_key)
    return state, start


def run_loop(*, workdir, state: TrainState, config: dict, num_steps: int,
             train_step: Callable, get_batch: Callable[[int], dict], seed: int,
             ckpt_every: int, log_every: int, eval_every: int = 0,
             evaluate: Callable[[TrainState], dict] | None = None,
             on_step: Callable[[int], None] | None = None, progress: bool = True,
             resume: bool = True,
             read_model: Callable[[dict], dict] | None = None) -> tuple[TrainState, MetricsLog]:
    """Resume if a checkpoint exists, then run ``train_step`` until ``num_steps``.

    Args:
      state: a freshly initialised (replicated) state; its structure is the restore target.
      config: JSON-serialisable run config (saved with every checkpoint; a resumed run must
        have the same "model" entry, the saved one read through ``read_model``: see
        ``resume_run``).
      train_step: (state, batch, key) -> (state, metrics dict of scalars), jitted.
      get_batch: step -> dict of global arrays (already sharded).
      on_step: called with the finished step number after it is logged/checkpointed (tests use
        it to kill the process).

    Returns:
      The final state and the metrics log.
    """
    from tqdm import tqdm

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    ckpt = Checkpointer(workdir)
    log = MetricsLog(workdir / "metrics.jsonl")
    state, start = resume_run(ckpt, log, state, config, resume=resume,
                              step_of=lambda s: int(jax.device_get(s.step)), first_key=1,
                              read_model=read_model)
    bar = tqdm(total=num_steps, initial=start, disable=not progress or jax.process_index() != 0,
               desc="train", dynamic_ncols=True)
    t0 = time.perf_counter()  # "time_s" in the log: seconds since this (re)start
    try:
        for step in range(start, num_steps):
            state, metrics = train_step(state, get_batch(step), step_key(seed, step))
            done = step + 1
            if done % log_every == 0 or done == num_steps:
                m = {k: float(v) for k, v in jax.device_get(metrics).items()}
                log.write({"step": done, "split": "train", **m,
                           "time_s": round(time.perf_counter() - t0, 2)})
                bar.set_postfix(loss=f"{m.get('loss', float('nan')):.4f}")
            if evaluate is not None and eval_every and (done % eval_every == 0
                                                        or done == num_steps):
                log.write({"step": done, "split": "val", **evaluate(state)})
            if done % ckpt_every == 0 or done == num_steps:
                ckpt.save(state, config)
                ckpt.wait()
            bar.update(1)
            if on_step is not None:
                on_step(done)
    finally:
        bar.close()
        ckpt.close()
    return state, log
