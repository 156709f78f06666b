"""Train GR-ConvNet on Jacquard-format grasp datasets (or in-memory ``GraspData``).

Loss: the original's — smooth-L1 on each of the four maps (quality, cos 2θ, sin 2θ, width),
each averaged over every pixel, summed (``maps_loss``). Known weakness, measured: with grasp
pixels a few per cent of the image and our CPU budget (the model shipped until 2026-12-15:
1500 + 2000 steps of batch 8), the angle maps learn to be nearly zero: |(cos 2θ, sin 2θ)| at grasp pixels 0.07
instead of 1, the angle there 45° off in the median (random; −66° almost everywhere). The
rectangle metric on our synthetic scenes, where most objects take grasps at many angles, does
not show it; the pipeline does not read GR-ConvNet's angle (GAdaNext chooses θ), but the PM
baseline and GR-ConvNet's own rectangle metric do. ``masked_loss=True`` (``--masked-loss``)
scores the angle and width maps on the grasp pixels only. Fine-tuned from the shipped model
for 500 steps (lr 1e-3, 2026-12-15): with weight 1 the angle maps learn (|Δθ| 20° median at
grasp pixels, magnitude 0.46) but the quality map degrades (validation rectangle accuracy
75.4 → 19.5 %: its term becomes a small share of the loss); with ``angle_weight=0.1``
(``--angle-weight 0.1``) the angles learn as well (0.56, 20.9°) and every GR-ConvNet figure
improves: validation 82.4 %, the Jacquard-look test split 72.2 → 79.0 %, the plain-look one
97.0 → 99.0 %, the 8 real Jacquard samples 0 → 3 of 8. In the pipeline, in physics on the
dev objects (``experiments/tune_pipeline_dev.py --trials 60``), its points first cost
collisions on bowls (household-dev 92.7 → 88.7 % mean SR, 0 → 16 collisions), which the
pipeline's window table plane (``HybGrasp.table = "local"``) removed (94.0 %, none); it is the
shipped model since 2026-12-16 (a retrain of the same recipe: Jacquard-look test 81.5 %,
plain-look 98.0 %; its card). The original's loss stays this trainer's default.

Targets are built inside the jitted step from the rectangles
(``hybgrax.models.grconvnet.grasp_targets``). Augmentation, exact on the pixel grid and applied
to image and target maps together: quarter turns (θ → θ + 90°: cos 2θ and sin 2θ change sign)
and a horizontal mirror (θ → −θ: sin 2θ changes sign; a parallel gripper is mirror symmetric).
Images must be square for the turns. Optimizer: Adam, lr 1e-3 (the original's), batch 8;
``lr_schedule="cosine"`` (``--lr-schedule cosine``) decays the rate to zero over the run
(``lr_factor``), for fine-tunes whose last checkpoint is the one shipped, so that it is not
one taken mid-stride at full rate (the model shipped on 2026-12-22 at a constant rate read
85–91 % in validation at checkpoints 250 steps apart). The model shipped after it was
trained so (its card); its validation still read 89–92 % at those checkpoints, which is
about the noise of 203 validation images, and no constant-rate run on the same data was made
to compare. The factor multiplies Adam's update inside the step (Adam's update is linear in
its rate), so the optimiser state is the same for both schedules and a run resumes
whichever it was started with.
Validation: the rectangle metric (``hybgrax.rectangles.rectangle_match``, exact IoU > 0.25 and
|Δθ| < 30°) of the top-1 grasp.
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

from hybgrax.models.grconvnet import GRConvNet, GRConvNetConfig, grasp_targets
from hybgrax.train import common

__all__ = ["GRConvNetTrainConfig", "LR_SCHEDULES", "lr_factor", "GraspData", "load_jacquard",
           "augment_maps", "maps_loss", "make_train_step", "init_state", "train_grconvnet",
           "load_grconvnet", "evaluate_grasp_data"]

MAPS = ("quality", "cos", "sin", "width")


@dataclasses.dataclass(frozen=True)
class GRConvNetTrainConfig(common.NestedModelConfig):
    """GR-ConvNet's training run (static; saved with the checkpoints).

    Attributes:
      model: the architecture. lr: Adam learning rate. batch_size: images per step (global).
      num_steps: optimiser steps. augment: random quarter turns and mirrors.
      masked_loss, angle_weight: ``maps_loss``'s ``masked`` and ``weight`` (module docstring).
      lr_schedule: "constant" or "cosine" (``lr_factor``).
      val_fraction: share of images held out. val_max: at most this many validation images.
      seed: split, initialisation and batch order. ckpt_every, log_every, eval_every: steps.
    """

    model: GRConvNetConfig = GRConvNetConfig()
    lr: float = 1e-3
    batch_size: int = 8
    num_steps: int = 5000
    augment: bool = True
    masked_loss: bool = False
    angle_weight: float = 1.0
    lr_schedule: str = "constant"
    val_fraction: float = 0.1
    val_max: int = 256
    seed: int = 0
    ckpt_every: int = 500
    log_every: int = 50
    eval_every: int = 500

    def __post_init__(self):
        lr_factor(self.lr_schedule, self.num_steps)  # a ValueError naming an unknown schedule


LR_SCHEDULES = ("constant", "cosine")


def lr_factor(schedule: str, num_steps: int):
    """The learning rate's multiplier at a step (a traced int32 scalar is fine): None for
    "constant"; for "cosine" optax's ``cosine_decay_schedule`` from 1, ½(1 + cos(π·step /
    num_steps)), 1 at the first step and 0 after the last
    (``GRConvNetTrainConfig.lr_schedule``).
    A multiplier rather than ``optax.adam(schedule)``: that would add a schedule count to the
    optimiser state, which the constant rate's state (and every saved checkpoint) lacks."""
    if schedule == "constant":
        return None
    if schedule == "cosine":
        return optax.cosine_decay_schedule(init_value=1.0, decay_steps=num_steps)
    raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {schedule!r}")


@dataclasses.dataclass
class GraspData:
    """Images with grasp rectangles, in memory.

    Attributes:
      rgb: (N, H, W, 3) uint8. depth: (N, H, W) float32 metres.
      rects: (N, R, 5) float32 (x, y, θ, opening, jaw), image px / radians (DESIGN.md), padded.
      valid: (N, R) bool.
    """

    rgb: np.ndarray
    depth: np.ndarray
    rects: np.ndarray
    valid: np.ndarray

    def __post_init__(self):
        n, h, w = self.rgb.shape[:3]
        if self.depth.shape != (n, h, w) or self.rects.shape[::2] != (n, 5) or \
                self.valid.shape != self.rects.shape[:2]:
            raise ValueError(f"GraspData shapes disagree: rgb {self.rgb.shape}, depth "
                             f"{self.depth.shape}, rects {self.rects.shape}, valid "
                             f"{self.valid.shape}")

    def __len__(self) -> int:
        return int(self.rgb.shape[0])

    def take(self, idx) -> dict:
        """Images ``idx`` ((B,) int): rgb (B, H, W, 3) uint8, depth (B, H, W) float32, rects
        (B, R, 5) float32, valid (B, R) bool."""
        return {"rgb": self.rgb[idx], "depth": self.depth[idx], "rects": self.rects[idx],
                "valid": self.valid[idx]}

    @classmethod
    def concat(cls, parts) -> "GraspData":
        """One dataset of several of the same image size (rectangles re-padded to the largest
        count), in order: e.g. both looks of ``hybgrax synth``."""
        parts = list(parts)
        if not parts:
            raise ValueError("concat needs at least one GraspData")
        shapes = {p.rgb.shape[1:] for p in parts}
        if len(shapes) > 1:
            raise ValueError(f"datasets of different image sizes: {sorted(shapes)}")
        r = max(p.rects.shape[1] for p in parts)
        pad = lambda a, v: np.pad(a, [(0, 0), (0, r - a.shape[1])] + [(0, 0)] * (a.ndim - 2),
                                  constant_values=v)  # noqa: E731
        return cls(rgb=np.concatenate([p.rgb for p in parts]),
                   depth=np.concatenate([p.depth for p in parts]),
                   rects=np.concatenate([pad(p.rects, 0) for p in parts]),
                   valid=np.concatenate([pad(p.valid, False) for p in parts]))


def load_jacquard(root, *, size: int = 224, depth: str = "perfect",
                  max_rects: int | None = None, limit: int | None = None, crop: int | None = None,
                  min_grasps: int = 0, level: bool = True, strict: bool = False,
                  skipped: list | None = None) -> GraspData:
    """A Jacquard-format dataset resized to ``size``×``size`` (images must be square).

    Depth goes through the pipeline's own ``hybgrax.observe.prepare_depth`` (holes — NaN and
    the stereo depth's −1 — filled, spikes clamped) and, with ``level`` (default), has the
    table's plane levelled out (``hybgrax.depth.level_table``, on the whole image before any
    ``crop``), as ``HybGrasp.network_depth`` gives GR-ConvNet its depth: so training and
    prediction see the same depth, also from a tilted camera (the real Jacquard's table
    recedes 14.2 cm over the image; a top-down camera's is already level). Rectangles are scaled with the image; every one is kept (padded to the largest
    count, so batches have a static shape: real Jacquard images have up to 168, and the
    rectangle metric is scored against all of them), or at most ``max_rects`` evenly
    subsampled when it is given. ``crop``: then keep the central
    ``crop``×``crop`` pixels (same scale) and the rectangles centred inside it. GR-ConvNet is
    fully convolutional, so a model trained on crops runs on the whole image at the same
    scale; on our synthetic scenes (objects dropped within ±4 cm of the table centre, ≤ 9 cm)
    a 112 px crop of the 224 px image keeps every label and costs a quarter per step.
    ``min_grasps``: leave out images with fewer ground-truth rectangles (e.g. 1: the scenes of
    ``synth --look jacquard`` whose object no jaw could lift; every Jacquard image has some).

    A sample that lacks a file it needs (the RGB, the chosen depth, the grasps; the mask and
    the other depth are not read), or whose files do not parse (an unreadable image, a
    malformed grasps line, a depth of another size, an image that is not square), is skipped
    and named: ``(key, reason)`` appended to ``skipped`` when it is a list, else one warning
    naming them. ``strict``: raise on the first one instead (FileNotFoundError or
    ValueError). ``limit`` counts the samples read, not those skipped.
    """
    if crop is not None and not (0 < crop <= size and crop % 4 == 0):
        raise ValueError(f"crop must be a multiple of 4 in (0, {size}], got {crop}")
    if max_rects is not None and max_rects < 1:
        raise ValueError(f"max_rects must be >= 1 or None (keep all), got {max_rects}")
    import cv2

    from hybgrax.data import jacquard
    from hybgrax.observe import prepare_depth

    from hybgrax.depth import level_table

    prep = jax.jit(prepare_depth, static_argnums=1)
    flat = jax.jit(level_table) if level else (lambda d: d)

    part = {"perfect": "perfect_depth", "stereo": "stereo_depth"}[depth]
    need = ("RGB.png", f"{part}.tiff", "grasps.txt")
    problems = []
    rgbs, depths, rects = [], [], []
    read = 0
    for ref in jacquard.scan(root):
        if limit is not None and read >= limit:
            break
        try:
            miss = ref.lacking(need)
            if miss:
                raise FileNotFoundError(f"missing {', '.join(miss)}")
            s = jacquard.read_sample(root, ref, parts=("rgb", part))
            img, d = s.rgb, getattr(s, part)
            if img.shape[0] != img.shape[1]:
                raise jacquard.DatasetFormatError(
                    f"image {img.shape[1]}×{img.shape[0]} px is not square (GR-ConvNet "
                    f"trains on square images resized to {size} px)")
        except (FileNotFoundError, ValueError) as e:  # DatasetFormatError is a ValueError
            if strict:
                raise type(e)(f"{ref.key}: {e}") from None
            problems.append((ref.key, str(e)))
            continue
        read += 1
        k = size / img.shape[0]
        img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
        d = np.asarray(flat(prep(d, (size, size))))
        g = s.grasps.as_array().astype(np.float32)
        if len(g) < min_grasps:
            continue
        if max_rects is not None and len(g) > max_rects:
            g = g[np.linspace(0, len(g) - 1, max_rects).astype(int)]
        # pixel centres: image px i ↦ (i + 0.5)·k − 0.5
        g[:, :2] = (g[:, :2] + 0.5) * k - 0.5
        g[:, 3:] *= k
        if crop is not None:
            o = (size - crop) // 2
            img, d = img[o:o + crop, o:o + crop], d[o:o + crop, o:o + crop]
            g[:, :2] -= o
            g = g[np.all((g[:, :2] >= 0) & (g[:, :2] <= crop - 1), axis=1)]
        rgbs.append(img)
        depths.append(d)
        rects.append(g)
    if problems:
        if isinstance(skipped, list):
            skipped.extend(problems)
        else:
            import warnings
            warnings.warn(f"load_jacquard: skipped {len(problems)} samples under {root}: "
                          + "; ".join(f"{k}: {why}" for k, why in problems[:5])
                          + (" …" if len(problems) > 5 else ""), stacklevel=2)
    if not rects:
        why = (f" ({len(problems)} skipped; the first, {problems[0][0]}: {problems[0][1]})"
               if problems else "")
        if read:
            raise ValueError(f"no sample under {root} has ≥ {min_grasps} grasps{why}")
        raise ValueError(f"no readable Jacquard sample under {root}{why}")
    n = max([max_rects or 0] + [len(g) for g in rects])
    n = max(n, 1)
    pad = np.zeros((len(rects), n, 5), np.float32)
    for j, g in enumerate(rects):
        pad[j, :len(g)] = g
    valid = np.arange(n)[None, :] < np.array([len(g) for g in rects])[:, None]
    return GraspData(rgb=np.stack(rgbs), depth=np.stack(depths).astype(np.float32),
                     rects=pad, valid=valid)


def augment_maps(k, flip, rgb, depth, maps):
    """Quarter turns (k, CCW as seen) and a horizontal mirror of one image and its maps.

    Args:
      k: () int32 in [0, 4). flip: () bool. rgb: (S, S, 3). depth: (S, S). maps: dict of
        (S, S) (quality, cos, sin, width).
    """
    def turn(i):
        def f(args):
            r, d, m = args
            rot = lambda a: jnp.rot90(a, i, axes=(0, 1))
            sign = -1.0 if i % 2 else 1.0
            return rot(r), rot(d), {"quality": rot(m["quality"]), "cos": sign * rot(m["cos"]),
                                    "sin": sign * rot(m["sin"]), "width": rot(m["width"])}
        return f

    rgb, depth, maps = jax.lax.switch(k, [turn(i) for i in range(4)], (rgb, depth, maps))
    mirror = lambda a: jnp.where(flip, a[:, ::-1], a)
    maps = {n: mirror(v) for n, v in maps.items()}
    maps["sin"] = jnp.where(flip, -maps["sin"], maps["sin"])
    return mirror(rgb), mirror(depth), maps


def maps_loss(pred, target, masked: bool = False, weight: float = 1.0):
    """Smooth-L1 (Huber, δ = 1) summed over the four maps: quality averaged over every pixel;
    cos, sin and width averaged over every pixel (the original's loss), or with ``masked``
    over the grasp pixels only (target quality > 0; module docstring) and scaled by
    ``weight``. Maps: (B, H, W)."""
    if not masked:
        return sum(jnp.mean(optax.huber_loss(pred[n], target[n])) for n in MAPS)
    hit = target["quality"] > 0
    n_hit = jnp.maximum(jnp.sum(hit), 1)
    return jnp.mean(optax.huber_loss(pred["quality"], target["quality"])) + weight * sum(
        jnp.sum(jnp.where(hit, optax.huber_loss(pred[n], target[n]), 0.0)) / n_hit
        for n in MAPS[1:])


@functools.lru_cache(maxsize=8)
def _jitted_init(model):
    return jax.jit(model.init)


def init_state(model, tx, seed: int, size: int = 224) -> common.TrainState:
    """Step-0 TrainState of ``model`` (initialised on (1, size, size) inputs) and optax ``tx``."""
    key = jax.random.key(seed, impl="rbg")  # see common.INIT_PRNG_NOTE
    v = _jitted_init(model)(key, jnp.zeros((1, size, size, 3), jnp.uint8), jnp.zeros((1, size, size)))
    return common.TrainState(step=jnp.zeros((), jnp.int32), params=v["params"],
                             batch_stats=v["batch_stats"], opt_state=tx.init(v["params"]))


def _targets(batch, shape):
    return jax.vmap(lambda r, v: grasp_targets(r, v, shape))(
        batch["rects"], batch["valid"])


def make_train_step(model, tx, mesh, *, augment: bool, masked_loss: bool = False,
                    angle_weight: float = 1.0, lr_scale=None):
    """Jitted data-parallel step ``(state, batch, key) -> (state, metrics)``.

    BatchNorm statistics are those of the global batch (the step is one global computation).
    ``lr_scale``: None, or step → the factor applied to ``tx``'s update at that step (0-based;
    ``lr_factor``).
    """
    repl, data = NamedSharding(mesh, P()), NamedSharding(mesh, P("data"))

    def step(state, batch, key):
        rgb, depth = batch["rgb"], batch["depth"]
        maps = _targets(batch, rgb.shape[1:3])
        if augment:
            if rgb.shape[1] != rgb.shape[2]:
                raise ValueError(f"augmentation needs square images, got {rgb.shape[1:3]}")
            k_rot, k_flip = jax.random.split(key)
            ks = jax.random.randint(k_rot, (rgb.shape[0],), 0, 4)
            flips = jax.random.bernoulli(k_flip, 0.5, (rgb.shape[0],))
            rgb, depth, maps = jax.vmap(augment_maps)(ks, flips, rgb, depth, maps)

        def loss_fn(params):
            out, upd = model.apply({"params": params, "batch_stats": state.batch_stats}, rgb,
                                   depth, train=True, mutable=["batch_stats"])
            return maps_loss(out, maps, masked_loss, angle_weight), upd["batch_stats"]

        (loss, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        if lr_scale is not None:
            f = lr_scale(state.step)
            updates = jax.tree.map(lambda u: u * f, updates)
        new = state.replace(step=state.step + 1, params=optax.apply_updates(state.params,
                                                                            updates),
                            batch_stats=stats, opt_state=opt_state)
        return new, {"loss": loss}

    return jax.jit(step, in_shardings=(repl, data, repl), out_shardings=(repl, repl),
                   donate_argnums=0)


def _make_evaluate(data: GraspData, val_idx, chunk: int = 8):
    from hybgrax.models.inference import localize
    from hybgrax.rectangles import rectangle_match

    def evaluate(state) -> dict:
        if len(val_idx) == 0:
            return {}
        variables = {"params": jax.device_get(state.params),
                     "batch_stats": jax.device_get(state.batch_stats)}
        ok = []
        for i in range(0, len(val_idx), chunk):
            b = data.take(val_idx[i:i + chunk])
            g = jax.device_get(localize(variables, b["rgb"], b["depth"], n=1, threshold=0.0))
            for j in range(len(b["rgb"])):
                pred = (g.x[j, 0], g.y[j, 0], g.theta[j, 0], g.width[j, 0], g.height[j, 0])
                ok.append(bool(g.valid[j, 0]) and rectangle_match(
                    pred, b["rects"][j][b["valid"][j]]))
        return {"rect_accuracy": float(np.mean(ok))}

    return evaluate


def evaluate_grasp_data(variables, data: GraspData) -> dict:
    """{"rect_accuracy"}: rectangle-metric top-1 accuracy of GR-ConvNet ``variables``
    ({"params", "batch_stats"}) on every image of ``data`` (a test split, say)."""
    state = common.TrainState(step=0, params=variables["params"],
                              batch_stats=variables["batch_stats"], opt_state=None)
    return _make_evaluate(data, np.arange(len(data)))(state)


def train_grconvnet(cfg: GRConvNetTrainConfig, data: GraspData, workdir, *, mesh=None,
                    progress: bool = True, on_step=None, resume: bool = True,
                    init=None) -> dict:
    """Train (or resume) GR-ConvNet; checkpoints and ``metrics.jsonl`` go to ``workdir``.

    ``init``: a GR-ConvNet training workdir (a shipped checkpoint, say) whose weights and
    BatchNorm statistics start a fresh run (fine-tuning; Adam starts afresh). Its model config
    must equal ``cfg.model``. A workdir that already holds a checkpoint resumes from it
    instead, whatever ``init`` says.
    """
    mesh = mesh or common.make_data_mesh()
    train_idx, val_idx = common.split_groups(np.arange(len(data)), cfg.val_fraction, cfg.seed)
    val_idx = val_idx[:cfg.val_max]
    get_batch = common.batch_getter(mesh, data, train_idx, cfg.batch_size, cfg.seed)
    size = data.rgb.shape[1]
    model = GRConvNet(cfg.model)
    tx = optax.adam(cfg.lr)
    state = init_state(model, tx, cfg.seed, size)
    if init is not None:
        init_cfg, init_vars = load_grconvnet(init)
        if init_cfg != cfg.model:
            raise ValueError(f"{init}: its model {init_cfg.to_dict()} differs from the one to "
                             f"train {cfg.model.to_dict()} (match --channels)")
        state = state.replace(params=init_vars["params"], batch_stats=init_vars["batch_stats"])
    state = common.replicate(mesh, state)
    step = make_train_step(model, tx, mesh, augment=cfg.augment, masked_loss=cfg.masked_loss,
                           angle_weight=cfg.angle_weight,
                           lr_scale=lr_factor(cfg.lr_schedule, cfg.num_steps))
    config = {"kind": "grconvnet", "model": cfg.model.to_dict(), "train": cfg.to_dict(),
              "image_size": int(size), "init": None if init is None else str(init)}
    state, log = common.run_loop(
        workdir=workdir, state=state, config=config, num_steps=cfg.num_steps, train_step=step,
        get_batch=get_batch, seed=cfg.seed, ckpt_every=cfg.ckpt_every,
        log_every=cfg.log_every, eval_every=cfg.eval_every,
        evaluate=_make_evaluate(data, val_idx), on_step=on_step, progress=progress,
        resume=resume, read_model=cfg.read_model)
    return {"state": state, "log": log, "val_idx": val_idx}


def load_grconvnet(path) -> tuple[GRConvNetConfig, dict]:
    """(config, variables {"params", "batch_stats"}) from a training workdir's latest checkpoint."""
    def like(saved):
        cfg = GRConvNetTrainConfig.from_dict(saved["train"])
        return jax.eval_shape(functools.partial(init_state, GRConvNet(cfg.model),
                                                optax.adam(cfg.lr), 0, size=saved["image_size"]))

    saved, state = common.load_trained(path, "grconvnet", "GR-ConvNet", like)
    return (GRConvNetTrainConfig.from_dict(saved["train"]).model,
            {"params": state.params, "batch_stats": state.batch_stats})
