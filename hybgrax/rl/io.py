"""DRLR's file I/O, all of it: runner checkpoints and the metrics log of a training run,
shipped policies, and mask files. Everything else in ``hybgrax.rl`` is pure.

* **Runner checkpoints and metrics** (``checkpointer``, ``metrics_log``, ``resume``): the one
  mechanism the other trainers use, ``hybgrax.train.common.Checkpointer`` / ``MetricsLog``, under
  ``<workdir>/checkpoints`` and ``<workdir>/metrics.jsonl``. The checkpoint is the whole
  ``RunnerState`` of every seed (network and optimizer state, environment states,
  observations, PRNG key data, update counter), restored into an abstract target built from a
  freshly initialised state, so the pytree has exactly the structure, shapes and dtypes the
  compiled chunk expects; a damaged newest checkpoint is skipped with a one-line warning.
  (Before 2026-12-15 DRLR had its own orbax manager with another layout; a workdir from then
  does not resume: train it again.)
* **Policies** (``save_policy`` / ``load_policy``): the network parameters of one seed as flax
  msgpack plus ``policy.json`` (network, environment settings, gripper), a few hundred kB:
  what ``hybgrax/checkpoints/drlr/<gripper>/`` ships and ``refine`` needs.
* **Mask files** (``load_mask_set``): a directory of ``.npy`` / ``.npz`` files, or one such
  file, or a patch set written by ``hybgrax label``:

  * ``.npy``: a (S, S) or (N, S, S) array, bool or 0/1.
  * ``.npz``: the *patch-set schema* below; a file with no ``masks`` key contributes every
    array of shape (S, S) or (N, S, S) it holds.

  Patch-set schema (what a Data shard writes so that DRLR reads it without code changes)::

      masks          (N, S, S) bool     object masks (ground truth or depth-derived)
      label_thetas   (N, K) float32     optional: weak labels / GAdaNext outputs, radians
      label_widths   (N, K) float32     optional: px
      label_valid    (N, K) bool        optional: which of the K slots hold a label
      gripper        () str             optional: the gripper the labels are for

  Labels are used only when every file carries them and ``gripper`` matches (when present);
  otherwise the caller computes weak labels with ``hybgrax.quality``. A patch set written by
  ``hybgrax label`` (a folder with ``manifest.json``) is read with ``hybgrax.data.shards``, the one
  patch-set reader; another layout plugs in by building a ``MaskSet``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np
from flax import serialization

from hybgrax.quality import QParams
from hybgrax.rl.masks import MaskSet
from hybgrax.rl.networks import make_network

__all__ = ["checkpointer", "metrics_log", "resume", "Policy", "save_policy", "load_policy",
           "load_mask_set", "POLICY_FILE", "POLICY_META", "METRICS_FILE"]

POLICY_FILE = "policy.msgpack"
POLICY_META = "policy.json"
METRICS_FILE = "metrics.jsonl"


def checkpointer(workdir: str):
    """The runner checkpoints of a DRLR workdir (``hybgrax.train.common.Checkpointer``; the
    two newest are kept), the workdir created. Close it when done."""
    from hybgrax.train.common import Checkpointer
    os.makedirs(workdir, exist_ok=True)
    return Checkpointer(workdir, max_to_keep=2)


def resume(ckpt, log, runner, run_config: dict, *, resume: bool):
    """Restore the newest intact checkpoint of ``ckpt`` into ``runner`` (a freshly initialised
    RunnerState with a leading seed axis) and cut ``log`` after the updates it holds:
    ``hybgrax.train.common.resume_run`` with DRLR's counter (``runner.update``) and its
    0-based update records. Returns (runner, updates done)."""
    from hybgrax.train.common import resume_run
    return resume_run(ckpt, log, runner, run_config, resume=resume, first_key=0,
                      step_of=lambda r: int(np.asarray(r.update)[0]))


def metrics_log(workdir: str):
    """The workdir's ``metrics.jsonl``: one record per PPO update, keyed by ``update``."""
    from hybgrax.train.common import MetricsLog
    return MetricsLog(Path(workdir) / METRICS_FILE, key="update")


class Policy(NamedTuple):
    """A trained DRLR policy. params: flax params; network: the module; meta: policy.json."""

    params: Any
    network: Any
    meta: dict

    @property
    def dtheta(self) -> float:
        """Rotation step the policy was trained with, radians."""
        return math.radians(self.meta["dtheta_deg"])

    @property
    def dw(self) -> float:
        """Width step the policy was trained with, px."""
        return float(self.meta["dw"])

    @property
    def q_params(self) -> QParams:
        """The weights of Q the policy was trained with."""
        return QParams(**self.meta["q_params"])

    @property
    def steps(self) -> int:
        """Episode length the policy was trained with (``max_steps_in_episode``)."""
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
    """Load a policy written by ``save_policy`` (or a shipped one); a ValueError for weights
    with NaN or inf (``hybgrax.train.common.check_finite``)."""
    meta_path = os.path.join(directory, POLICY_META)
    if not os.path.exists(meta_path):
        raise FileNotFoundError(f"no {POLICY_META} in {directory}")
    with open(meta_path) as f:
        meta = json.load(f)
    net = make_network(meta["network"], **{k: tuple(v) if isinstance(v, list) else v
                                           for k, v in meta["net_kwargs"].items()})
    size = int(meta.get("size", 64))
    import jax.numpy as jnp

    # the structure only (eval_shape): running the initialisers compiled ~50 small programs,
    # 4-5 s of every CLI start; the shapes are then checked here, since from_bytes does not
    like = jax.eval_shape(net.init, jax.random.key(0), jnp.zeros((1, size, size, 3), jnp.uint8))
    path = os.path.join(directory, POLICY_FILE)
    with open(path, "rb") as f:
        params = serialization.from_bytes(like, f.read())
    for (key, want), got in zip(jax.tree_util.tree_leaves_with_path(like),
                                jax.tree.leaves(params)):
        got = np.asarray(got)
        if got.shape != want.shape or got.dtype != want.dtype:
            raise ValueError(f"{path}: {jax.tree_util.keystr(key)} is {got.dtype}{got.shape}, "
                             f"the network in {POLICY_META} needs {want.dtype}{want.shape}")
    from hybgrax.train.common import check_finite

    check_finite(params, f"DRLR policy {directory}")
    return Policy(params=params, network=net, meta=meta)


# mask sides a DRLR environment is trained on, px: below 16 no gripper's footprint fits; above
# 512 one step's rendered candidates outgrow memory (4000 px masks asked for 116 GB); the
# pipeline's patches are 64 px
MASK_SIDES = (16, 512)


def _as_stack(arr, name: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1] != arr.shape[2]:
        raise ValueError(f"{name}: masks must be (S, S) or (N, S, S), got {arr.shape}")
    lo, hi = MASK_SIDES
    if not lo <= arr.shape[1] <= hi:
        raise ValueError(f"{name}: masks are {arr.shape[1]}×{arr.shape[2]} px; DRLR trains on "
                         f"{lo}–{hi} px patches (the pipeline's are 64 px)")
    if arr.dtype != bool and not np.isin(np.unique(arr), (0, 1)).all():
        raise ValueError(f"{name}: masks must be bool or 0/1, got values of dtype {arr.dtype}")
    return arr.astype(bool)


def _load_file(path: str):
    name = os.path.basename(path)
    try:
        return _read_file(path, name)
    except (EOFError, OSError, ValueError) as e:  # empty, truncated, pickled, not NumPy
        if str(e).startswith(name + ":"):
            raise
        raise ValueError(f"{path}: not a readable mask file (.npy of (N, S, S) masks or .npz; "
                         f"{type(e).__name__}: {str(e).splitlines()[0][:120] if str(e) else 'empty'})"
                         ) from None


def _read_file(path: str, name: str):
    if path.endswith(".npy"):
        return _as_stack(np.load(path, allow_pickle=False), name), None
    with np.load(path, allow_pickle=False) as z:
        if "masks" in z.files:
            masks = _as_stack(z["masks"], name)
            labels = None
            if all(k in z.files for k in ("label_thetas", "label_widths", "label_valid")):
                labels = tuple(np.asarray(z[k]) for k in ("label_thetas", "label_widths",
                                                          "label_valid"))
                labels += (str(z["gripper"]) if "gripper" in z.files else None,)
            return masks, labels
        stacks = [_as_stack(z[k], f"{name}:{k}") for k in z.files if np.ndim(z[k]) in (2, 3)]
        if not stacks:
            raise ValueError(f"{name}: no (S, S) or (N, S, S) arrays in it")
        return np.concatenate(stacks), None


def _load_patch_set(path: str, gripper: str | None) -> MaskSet:
    """A labelled patch set written by ``hybgrax label`` (``hybgrax.data.shards``): the
    depth-derived object masks, and its weak labels when they are for ``gripper``."""
    from hybgrax.data.shards import load_patch_set

    ps = load_patch_set(path)
    d = ps.get(np.arange(len(ps)), ["mask", "label_theta", "label_width", "label_valid"])
    if gripper is not None and ps.manifest["config"]["gripper"]["name"] != gripper:
        return MaskSet(d["mask"], source=f"{path} (labels for another gripper dropped)")
    return MaskSet(d["mask"], d["label_theta"], d["label_width"], d["label_valid"], source=path)


def load_mask_set(path: str, gripper: str | None = None) -> MaskSet:
    """Load masks (and labels, when present) from a directory or a file. See the module doc.

    Args:
      path: a directory of ``.npy``/``.npz`` files (read in sorted order) or one file.
      gripper: the gripper name the labels must be for; labels for another are dropped.

    Raises:
      FileNotFoundError: if the path does not exist. ValueError: no masks, or bad shapes.
    """
    if os.path.isfile(os.path.join(path, "manifest.json")):
        return _load_patch_set(path, gripper)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no such mask file or directory: {path}")
    if os.path.isdir(path):
        files = sorted(os.path.join(path, f) for f in os.listdir(path)
                       if f.endswith((".npy", ".npz")))
        if not files:
            raise ValueError(f"{path}: no .npy or .npz files in this directory")
    else:
        files = [path]
    masks, labels = zip(*(_load_file(f) for f in files))
    sizes = {m.shape[1] for m in masks}
    if len(sizes) != 1:
        raise ValueError(f"{path}: masks of different sizes {sorted(sizes)}")
    out = MaskSet(masks=np.concatenate(masks), source=os.path.abspath(path))
    usable = all(lb is not None and (gripper is None or lb[3] in (None, gripper))
                 for lb in labels)
    if usable:
        k = {lb[0].shape[1] for lb in labels}
        if len(k) == 1:
            th, wd, va = (np.concatenate([lb[i] for lb in labels]) for i in range(3))
            out = out._replace(label_thetas=th.astype(np.float32),
                               label_widths=wd.astype(np.float32),
                               label_valid=va.astype(bool))
    return out
