"""Train GAdaNext on labelled patch sets (paper §IV-D, Eq. 7).

Loss (Eq. 7, written as a loss to minimise): over a batch, with S⁺ the valid weak-label
positives and S⁻ the sampled negatives,
``L = −(1/|S⁺|) Σ_{S⁺} log σ(f) − (1/|S⁻|) Σ_{S⁻} log(1 − σ(f))``.
Negatives: ``n_neg`` distinct candidates per patch drawn uniformly from the training grid minus
that patch's positives (every candidate that is not a weak label is a negative, as in the paper).

Augmentation: a quarter turn of the patch (``np.rot90``, counter-clockwise as seen) maps pixel
centres onto pixel centres and a pose (θ, w) onto (θ + 90°, w), so on a grid whose A angles
are a multiple of 4 the labels move by A/4 angle rows — exact, since Q is rotation invariant.
Mirror flips are not used: they map a gripper onto its mirror image, which differs for
chiral grippers.

Several patch sets (of different grippers) can be trained together: the gripper enters only
through the candidate masks, rendered once per gripper (a (G, K, S, S) uint8 bank, replicated).
All grippers must share the grid shape (the paper's five do: 36 × 11 on [9, 49]).

Paper settings: Adam, lr 2e-4, batch 128, 40 epochs. Ours: the same optimizer, lr and batch;
steps instead of epochs (``num_steps``), ``n_neg`` = 32 negatives per patch (the paper gives no
number).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

from hybgrax.grids import CandidateGrid
from hybgrax.grippers import GripperSpec
from hybgrax.models.gadanext import GAdaNext, GAdaNextConfig
from hybgrax.render import render_pose
from hybgrax.train import common
from hybgrax.train.patch_data import PatchData, load_patch_dirs  # noqa: F401 (re-exported)

__all__ = ["GAdaNextTrainConfig", "PatchData", "load_patch_dirs", "make_mask_bank", "eq7_loss",
           "sample_negatives", "rotate_examples", "make_train_step", "init_state",
           "patch_success", "cached_train_step", "train_gadanext", "load_gadanext", "evaluate_patch_set"]


@dataclasses.dataclass(frozen=True)
class GAdaNextTrainConfig(common.NestedModelConfig):
    """GAdaNext's training run (static; saved with the checkpoints).

    Attributes:
      model: the architecture. lr: Adam learning rate. batch_size: patches per step (global).
      num_steps: optimiser steps. n_neg: negatives sampled per patch (``sample_negatives``).
      rotate: random quarter-turn augmentation (``rotate_examples``).
      val_fraction: share of source images held out. val_max: at most this many val patches.
      seed: split, initialisation and batch order. ckpt_every, log_every, eval_every: steps.
    """

    model: GAdaNextConfig = GAdaNextConfig()
    lr: float = 2e-4
    batch_size: int = 128
    num_steps: int = 2000
    n_neg: int = 32
    rotate: bool = True
    val_fraction: float = 0.1
    val_max: int = 512
    seed: int = 0
    ckpt_every: int = 200
    log_every: int = 20
    eval_every: int = 200


@functools.partial(jax.jit, static_argnums=3)
def _render_bank(spec, thetas, widths, size):
    o, s = jax.vmap(render_pose, in_axes=(None, 0, 0, None))(spec, thetas, widths, size)
    return (2 * o + (s & ~o)).astype(jnp.uint8)


def make_mask_bank(specs, grid: CandidateGrid, size: int = 64) -> np.ndarray:
    """(G, K, S, S) uint8 gripper masks of every grid candidate: 2 = open, 1 = sweep only."""
    th, wd = grid.flat()
    return np.stack([np.asarray(_render_bank(s, th, wd, size)) for s in specs])


def eq7_loss(logits, pos, neg):
    """Eq. 7 as a loss: −mean_{S⁺} log σ(f) − mean_{S⁻} log(1 − σ(f)).

    Args:
      logits: (B, K) float32. pos, neg: (B, K) bool membership of S⁺ / S⁻ (disjoint).

    Returns:
      () float32 (a term whose set is empty contributes 0).
    """
    lp = jnp.sum(jnp.where(pos, jax.nn.log_sigmoid(logits), 0.0)) / jnp.maximum(jnp.sum(pos), 1)
    ln = jnp.sum(jnp.where(neg, jax.nn.log_sigmoid(-logits), 0.0)) / jnp.maximum(jnp.sum(neg), 1)
    return -(lp + ln)


def sample_negatives(key, positives, valid, n_candidates: int, n_neg: int):
    """``n_neg`` distinct candidates per patch that are not among its valid positives.

    Args:
      positives: (B, P) int32. valid: (B, P) bool. n_candidates: static K.

    Returns:
      (B, n_neg) int32.
    """
    b = positives.shape[0]
    u = jax.random.uniform(key, (b, n_candidates))
    is_pos = jnp.zeros((b, n_candidates), bool).at[jnp.arange(b)[:, None], positives].max(valid)
    return jax.lax.top_k(jnp.where(is_pos, -1.0, u), n_neg)[1].astype(jnp.int32)


def rotate_examples(k, rgb, depth, positives, grid_shape):
    """Rotate one patch by k quarter turns (CCW as seen) and its labels with it.

    Args:
      k: () int32 in [0, 4). rgb: (S, S, 3). depth: (S, S). positives: (P,) int32 flat.
      grid_shape: static (A, W), A a multiple of 4.
    """
    a, w = grid_shape
    branches = [lambda r, d, i=i: (jnp.rot90(r, i, axes=(0, 1)), jnp.rot90(d, i, axes=(0, 1)))
                for i in range(4)]
    rgb, depth = jax.lax.switch(k, branches, rgb, depth)
    row = (positives // w + k * (a // 4)) % a
    return rgb, depth, (row * w + positives % w).astype(jnp.int32)


@functools.lru_cache(maxsize=8)
def _jitted_init(model):
    return jax.jit(model.init)


def init_state(model, tx, seed: int, size: int = 64) -> common.TrainState:
    """Step-0 TrainState of ``model`` (initialised on (1, size, size) inputs, one candidate)
    and optax ``tx``; ``batch_stats`` is empty."""
    key = jax.random.key(seed, impl="rbg")  # see common.INIT_PRNG_NOTE
    params = _jitted_init(model)(key, jnp.zeros((1, size, size, 3), jnp.uint8),
                                 jnp.zeros((1, size, size)), jnp.zeros((1, 1, size, size)))
    params = params["params"]
    return common.TrainState(step=jnp.zeros((), jnp.int32), params=params, batch_stats={},
                             opt_state=tx.init(params))


def _batch_loss(model, params, batch, bank, key, n_neg, rotate, grid_shape):
    pos, valid = batch["positives"], batch["valid"]
    k_rot, k_neg = jax.random.split(key)
    rgb, depth = batch["rgb"], batch["depth"]
    if rotate:
        if grid_shape[0] % 4:
            raise ValueError(f"rotation augmentation needs A % 4 == 0, grid is {grid_shape}")
        ks = jax.random.randint(k_rot, (rgb.shape[0],), 0, 4)
        rgb, depth, pos = jax.vmap(rotate_examples, in_axes=(0, 0, 0, 0, None))(
            ks, rgb, depth, pos, grid_shape)
    neg = sample_negatives(k_neg, pos, valid, bank.shape[1], n_neg)
    idx = jnp.concatenate([pos, neg], axis=1)  # (B, P + n_neg)
    masks = bank[batch["gripper"][:, None], idx].astype(jnp.float32) / 2.0
    logits = model.apply({"params": params}, rgb, depth, masks)
    p = pos.shape[1]
    is_pos = jnp.concatenate([valid, jnp.zeros_like(neg, bool)], axis=1)
    is_neg = jnp.concatenate([jnp.zeros_like(valid), jnp.ones_like(neg, bool)], axis=1)
    loss = eq7_loss(logits, is_pos, is_neg)
    acc_pos = jnp.sum((logits[:, :p] > 0) & valid) / jnp.maximum(jnp.sum(valid), 1)
    acc_neg = jnp.mean(logits[:, p:] < 0)
    return loss, {"loss": loss, "acc_pos": acc_pos, "acc_neg": acc_neg}


def make_train_step(model, tx, mesh, *, n_neg: int, rotate: bool, grid_shape):
    """The jitted data-parallel step ``(state, batch, bank, key) -> (state, metrics)``.

    The batch is sharded along ``data``; state, bank and key are replicated.
    """
    repl, data = NamedSharding(mesh, P()), NamedSharding(mesh, P("data"))

    def step(state, batch, bank, key):
        grad_fn = jax.value_and_grad(
            lambda p: _batch_loss(model, p, batch, bank, key, n_neg, rotate, grid_shape),
            has_aux=True)
        (_, metrics), grads = grad_fn(state.params)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        return state.replace(step=state.step + 1, params=params, opt_state=opt_state), metrics

    return jax.jit(step, in_shardings=(repl, data, repl, repl), out_shardings=(repl, repl),
                   donate_argnums=0)


@functools.lru_cache(maxsize=8)
def cached_train_step(model_config: GAdaNextConfig, lr: float, mesh, *, n_neg: int,
                      rotate: bool, grid_shape: tuple):
    """``make_train_step`` for ``GAdaNext(model_config)`` and ``optax.adam(lr)``, built once per
    setting, so repeated runs in one process (resume, leave-one-out loops, tests) reuse the
    compiled step. Returns (model, tx, step)."""
    model, tx = GAdaNext(model_config), optax.adam(lr)
    return model, tx, make_train_step(model, tx, mesh, n_neg=n_neg, rotate=rotate,
                                      grid_shape=tuple(grid_shape))


def patch_success(theta, width, mask, spec: GripperSpec):
    """DESIGN.md patch success: open footprint misses ``mask``, closing sweep touches it.

    Args:
      theta, width: (N,) poses. mask: (N, S, S) bool ground truth. spec: the gripper.

    Returns:
      (N,) bool.
    """
    o, s = jax.vmap(render_pose, in_axes=(None, 0, 0, None))(spec, theta, width, mask.shape[-1])
    return ~jnp.any(o & mask, axis=(1, 2)) & jnp.any(s & mask, axis=(1, 2))


def _make_evaluate(model, data: PatchData, val_idx, bank, grid_shape, chunk: int = 32, *,
                   clearance: int | None = None, widen: float = 0.0,
                   grid_metrics: bool = True):
    """Validation: Eq. 7 on the full grid, top-1 label hit and (with masks) c2f patch success
    (``predict_pose`` with ``clearance``, None = its default; ``widen`` px added to its width,
    clipped to the gripper's range, before the check: a fixed-offset comparator for the
    clearance rule). ``grid_metrics=False`` skips the full-grid loss and label hit (most of the cost; they do
    not depend on ``clearance`` or ``widen``)."""
    from hybgrax.models.inference import DEFAULT_CLEARANCE, predict_pose

    clearance = DEFAULT_CLEARANCE if clearance is None else clearance
    score = jax.jit(lambda p, r, d, m: model.apply({"params": p}, r, d, m))
    k = bank.shape[1]

    def grid_chunk(params, b, n):
        """Full-grid Eq. 7 loss (× n) and top-1 label hits of one chunk (padded to ``chunk``)."""
        pad = chunk - n
        padded = {kk: np.concatenate([v, np.repeat(v[-1:], pad, 0)]) for kk, v in b.items()}
        masks = bank[padded["gripper"]].astype(np.float32) / 2.0
        logits = np.asarray(score(params, padded["rgb"], padded["depth"], masks))[:n]
        is_pos = np.zeros((n, k), bool)
        np.put_along_axis(is_pos, b["positives"], b["valid"], axis=1)
        return float(eq7_loss(logits, is_pos, ~is_pos)) * n, is_pos[np.arange(n), logits.argmax(1)]

    def evaluate(state) -> dict:
        if len(val_idx) == 0:
            return {}
        params = jax.device_get(state.params)
        losses, hits, succ, widths = [], [], [], []
        for i in range(0, len(val_idx), chunk):
            idx = val_idx[i:i + chunk]
            b = data.take(idx)
            if grid_metrics:
                loss, hit = grid_chunk(params, b, len(idx))
                losses.append(loss)
                hits.append(hit)
            if data.mask is not None:
                for g in np.unique(b["gripper"]):
                    sel = b["gripper"] == g
                    spec = data.specs[g]
                    pr = predict_pose(params, b["rgb"][sel], b["depth"][sel], spec,
                                      config=model.config, clearance=clearance)
                    wd = jnp.minimum(pr.width + widen, spec.width_max)
                    succ.append(np.asarray(patch_success(pr.theta, wd, data.masks(idx[sel]),
                                                         spec)))
                    widths.append(np.asarray(wd))
        out = {}
        if grid_metrics:
            out["loss_full_grid"] = sum(losses) / len(val_idx)
            out["top1_label_hit"] = float(np.mean(np.concatenate(hits)))
        if succ:
            out["c2f_patch_success"] = float(np.mean(np.concatenate(succ)))
            out["c2f_mean_width"] = float(np.mean(np.concatenate(widths)))
        return out

    return evaluate


def train_gadanext(cfg: GAdaNextTrainConfig, data: PatchData, workdir, *, mesh=None,
                   progress: bool = True, on_step=None, resume: bool = True) -> dict:
    """Train (or resume) GAdaNext; checkpoints and ``metrics.jsonl`` go to ``workdir``.

    Returns:
      {"state": final TrainState, "log": MetricsLog, "val_idx": validation indices}.
    """
    mesh = mesh or common.make_data_mesh()
    if data.rgb.shape[1] != cfg.model.size:
        raise ValueError(f"patches are {data.rgb.shape[1]} px, model expects {cfg.model.size}")
    train_idx, val_idx = common.split_groups(data.group, cfg.val_fraction, cfg.seed)
    val_idx = val_idx[:cfg.val_max]
    get_batch = common.batch_getter(mesh, data, train_idx, cfg.batch_size, cfg.seed)
    model, tx, step = cached_train_step(cfg.model, cfg.lr, mesh, n_neg=cfg.n_neg,
                                        rotate=cfg.rotate, grid_shape=data.grid.shape)
    bank_np = make_mask_bank(data.specs, data.grid, cfg.model.size)
    bank = common.replicate(mesh, jnp.asarray(bank_np))
    state = common.replicate(mesh, init_state(model, tx, cfg.seed, cfg.model.size))
    config = {"kind": "gadanext", "model": cfg.model.to_dict(), "train": cfg.to_dict(),
              "grippers": [s.name for s in data.specs],
              "grid_shape": list(data.grid.shape)}
    state, log = common.run_loop(
        workdir=workdir, state=state, config=config, num_steps=cfg.num_steps,
        train_step=lambda st, b, k: step(st, b, bank, k), get_batch=get_batch, seed=cfg.seed,
        ckpt_every=cfg.ckpt_every, log_every=cfg.log_every, eval_every=cfg.eval_every,
        evaluate=_make_evaluate(model, data, val_idx, bank_np, data.grid.shape),
        on_step=on_step, progress=progress, resume=resume,
        read_model=cfg.read_model)
    return {"state": state, "log": log, "val_idx": val_idx}


def load_gadanext(path) -> tuple[GAdaNextConfig, dict]:
    """(config, params) from a training workdir (its latest checkpoint) or its checkpoints dir."""
    def like(saved):
        cfg = GAdaNextTrainConfig.from_dict(saved["train"])
        return jax.eval_shape(functools.partial(init_state, GAdaNext(cfg.model),
                                                optax.adam(cfg.lr), 0, size=cfg.model.size))

    saved, state = common.load_trained(path, "gadanext", "GAdaNext", like)
    return GAdaNextTrainConfig.from_dict(saved["train"]).model, state.params


def evaluate_patch_set(params, config: GAdaNextConfig, data, *, limit: int = 2048,
                       clearance: int | None = None, widen: float = 0.0,
                       grid_metrics: bool = True) -> dict:
    """Coarse-to-fine results on a patch set (a folder or PatchData), e.g. a left-out gripper.

    At most ``limit`` patches, evenly spaced over the set; ``clearance`` goes to
    ``predict_pose`` (None: its default); ``widen`` px are added to the predicted width
    before the check (a comparator; 0 for the model's own pose); ``grid_metrics=False`` leaves
    out the full-grid loss and ``top1_label_hit`` (rule-independent, and most of the cost).

    Returns:
      {"gripper": names, "patches": n, "c2f_patch_success": fraction (needs ground-truth
      masks), "c2f_mean_width": px, "top1_label_hit": fraction}.
    """
    if not isinstance(data, PatchData):
        data = load_patch_dirs([data])
    from hybgrax.data.shards import evenly_spaced

    idx = evenly_spaced(len(data), limit)
    model = GAdaNext(config)
    bank = make_mask_bank(data.specs, data.grid, config.size)
    state = common.TrainState(step=0, params=params, batch_stats={}, opt_state=None)
    out = _make_evaluate(model, data, idx, bank, data.grid.shape, clearance=clearance,
                         widen=widen, grid_metrics=grid_metrics)(state)
    return {"gripper": [s.name for s in data.specs], "patches": int(len(idx)), **out}
