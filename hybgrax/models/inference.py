"""Inference with the trained models: GAdaNext coarse-to-fine poses, GR-ConvNet localisation.

The models layer's inference (``train/`` and ``hybgrax.pipeline`` build on it; it imports
nothing above ``models/``).

``predict_pose`` (paper §IV-D "Prediction"): score every candidate of the coarse grid
(20°, 8 px; 18 × 6 = 108 on [9, 49]), take the ``n_centres`` best coarse cells, score the fine
grid (5°, 2 px, ±10°, ±4 px: 25 candidates) around each, and return the best fine candidate.
The RGB-D trunk runs once per patch; the coarse masks are rendered once per gripper and cached.

**Clearance** (ours, not the paper's): the paper returns the fine candidate with the highest
logit. Trained on Q's weak labels — the narrowest feasible opening, fingers at the object's
edge — that argmax puts the fingers *on* the edge, so a pixel of error collides: on the val
split 16–31 % of the 3- and 4-finger grippers' argmax picks hit the object (4f-v1: 31 %; 6 %
with c = 5, the mean opening 3.5 px wider). ``clearance=c`` instead scores each fine
candidate (θ, w) by the *smallest* logit among (θ, w), (θ, w − 2), …, (θ, w − 2c): a pose is
chosen only if the network also accepts the fingers 2c px further in — a margin the network
judges on the image, not a fixed offset (the physics baseline of ``hybgrax.eval.methods``
dilates its mask 2 px for the same reason). The fine grid is extended c widths downwards so
that every candidate's narrower neighbours are scored (25 + 5c candidates per centre).
``clearance=0`` is the paper's argmax. ``score`` stays the chosen candidate's own sigmoid.

The default c = ``DEFAULT_CLEARANCE`` = 5 was chosen in physics on the *val* objects: mean
pybullet success over the five paper grippers, 100 single-object trials each on random-val,
``python experiments/eval_gadanext_sim.py --objects random-val --methods gadanext-c0 …
gadanext-c8``: c = 0 / 1 / 2 / 3 / 4 / 5 / 6 / 8 → 33.6 / 60.4 / 74.4 / 78.2 / 80.2 / **81.4** /
74.4 / 73.2 % (c = 4 is within noise of c = 5). Physics, unlike DESIGN.md's patch check, charges
for opening too wide (success falls beyond c = 5); under the patch check a larger c always
scores higher, so it cannot choose c.

Those figures are the model trained on the paper's labels. The GAdaNext shipped since
2026-12-15 learns from labels that carry a 2 px collision margin (``hybgrax.quality.LABEL_Q``),
so its argmax no longer grazes the edge: on random-test (``eval_gadanext_sim.py --trials 100``)
c = 0 / 2 / 5 give 89–99 / 89–99 / 87–100 % over the five grippers (the card has the table).
c = 5 stays the default, within 2 points of the best everywhere; it has not been re-chosen on
val for this model.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hybgrax.grids import coarse_grid, fine_grid
from hybgrax.grippers import GripperSpec
from hybgrax.models.gadanext import GAdaNext, GAdaNextConfig, gripper_mask_channel
from hybgrax.models.gadanext import config_from_params as gadanext_config
from hybgrax.models.grconvnet import GRConvNet, GraspPeaks, postprocess
from hybgrax.models.grconvnet import config_from_params as grconvnet_config
from hybgrax.render import render_pose

__all__ = ["PosePrediction", "predict_pose", "coarse_to_fine", "clearance_scores",
           "DEFAULT_CLEARANCE", "candidate_masks", "localize"]


@struct.dataclass
class PosePrediction:
    """Arrays are (N,) (or () for one patch).

    theta: radians in [0, 2π); width: px; score: sigmoid of the best logit;
    coarse_theta / coarse_width: the best coarse candidate.
    """

    theta: jnp.ndarray
    width: jnp.ndarray
    score: jnp.ndarray
    coarse_theta: jnp.ndarray
    coarse_width: jnp.ndarray


def candidate_masks(spec: GripperSpec, thetas, widths, size: int = 64):
    """Gripper-mask channels of candidates: (..., ) thetas/widths → (..., S, S) float32."""
    thetas, widths = jnp.asarray(thetas, jnp.float32), jnp.asarray(widths, jnp.float32)
    shape = thetas.shape
    o, s = jax.vmap(render_pose, in_axes=(None, 0, 0, None))(
        spec, thetas.reshape(-1), widths.reshape(-1), size)
    return gripper_mask_channel(o, s).reshape(*shape, size, size)


DEFAULT_CLEARANCE = 5  # chosen in physics on the val objects (module docstring)

_COARSE_CACHE: dict = {}


def _coarse(spec: GripperSpec, size: int):
    """Coarse grid candidates and masks for a gripper, rendered once (cached by value)."""
    key = (spec.name, size) + tuple(np.asarray(l).tobytes() for l in jax.tree.leaves(spec))
    if key not in _COARSE_CACHE:
        th, wd = coarse_grid(spec).flat()
        _COARSE_CACHE[key] = (th, wd, jax.jit(candidate_masks, static_argnums=3)(spec, th, wd,
                                                                                 size))
    return _COARSE_CACHE[key]


def _variables(params):
    return params if "params" in params else {"params": params}


def _fine_candidates(theta_c, width_c, clearance: int):
    """Fine grid around (B, n) centres, widths extended ``clearance`` steps downwards.

    Returns (B, n, A, W + clearance) thetas and unclipped widths (row-major (A, W)).
    """
    with jax.ensure_compile_time_eval():  # offsets: ±10° at 5°, ±4 px at 2 px
        base = fine_grid(0.0, 0.0, (-np.inf, np.inf))
        dt, dw = np.asarray(base.thetas), np.asarray(base.widths)
    dt = np.where(dt > np.pi, dt - 2 * np.pi, dt)
    dw = np.concatenate([dw[0] - (dw[1] - dw[0]) * np.arange(clearance, 0, -1), dw])
    a, w = dt.shape[0], dw.shape[0]
    th = jnp.mod(theta_c[..., None, None] + dt[:, None], 2 * jnp.pi)
    wd = width_c[..., None, None] + dw
    return jnp.broadcast_to(th, th.shape[:-1] + (w,)), jnp.broadcast_to(wd, wd.shape[:-2] + (a, w))


def clearance_scores(logits, clearance: int):
    """(..., W + c) logits along width → (..., W): min over each candidate and its c narrower
    neighbours (the first c positions only serve as neighbours)."""
    w = logits.shape[-1] - clearance
    return functools.reduce(jnp.minimum, [logits[..., i:i + w] for i in range(clearance + 1)])


@functools.partial(jax.jit, static_argnames=("config", "n_centres", "clearance"))
def coarse_to_fine(variables, rgb, depth, spec, coarse_th, coarse_wd, coarse_masks, *, config,
                   n_centres: int = 2, clearance: int = 0) -> PosePrediction:
    """``predict_pose``'s computation, traceable (no input checks, no cache): the pipeline's
    stage B.

    Args:
      variables: ``{"params": ...}``. rgb: (N, S, S, 3) uint8 / float [0, 1]. depth: (N, S, S)
        float32 m. spec: the gripper (may be traced). coarse_th, coarse_wd: (K,) the coarse
        grid; coarse_masks: (K, S, S) their mask channels (``candidate_masks``). config,
        n_centres, clearance: static, as in ``predict_pose``.

    Returns:
      PosePrediction of (N,) arrays.
    """
    model = GAdaNext(config)
    b = rgb.shape[0]
    feats = model.apply(variables, rgb, depth, method="encode")
    k0 = coarse_th.shape[0]
    logits0 = model.apply(variables, feats, jnp.broadcast_to(coarse_masks, (b, k0) +
                                                             coarse_masks.shape[1:]),
                          method="score")  # (B, K0)
    _, top = jax.lax.top_k(logits0, n_centres)  # (B, n)
    th, wd = _fine_candidates(coarse_th[top], coarse_wd[top], clearance)  # (B, n, A, W + c)
    wd = jnp.clip(wd, spec.width_min, spec.width_max)  # the spec is traced: clip here
    shape = th.shape
    logits1 = model.apply(variables, feats, candidate_masks(
        spec, th.reshape(b, -1), wd.reshape(b, -1), config.size), method="score").reshape(shape)
    sel = lambda v: v[..., clearance:].reshape(b, -1)  # the fine grid proper, (B, n*A*W)
    best = jnp.argmax(clearance_scores(logits1, clearance).reshape(b, -1), axis=-1)
    pick = lambda v: jnp.take_along_axis(sel(v), best[:, None], axis=-1)[:, 0]
    return PosePrediction(theta=pick(th), width=pick(wd), score=jax.nn.sigmoid(pick(logits1)),
                          coarse_theta=coarse_th[top[:, 0]], coarse_width=coarse_wd[top[:, 0]])


def _check_patches(rgb, depth, size):
    rgb, depth = jnp.asarray(rgb), jnp.asarray(depth)
    single = rgb.ndim == 3
    if single:
        rgb, depth = rgb[None], depth[None]
    if rgb.shape[1:] != (size, size, 3) or depth.shape != rgb.shape[:3]:
        raise ValueError(f"patches must be rgb (N, {size}, {size}, 3) and depth (N, {size}, "
                         f"{size}) (or unbatched), got {rgb.shape} {rgb.dtype} and {depth.shape} "
                         f"{depth.dtype}")
    return rgb, depth.astype(jnp.float32), single


def predict_pose(params, rgb_patch, depth_patch, spec: GripperSpec, *,
                 config: GAdaNextConfig | None = None, n_centres: int = 2,
                 clearance: int = DEFAULT_CLEARANCE) -> PosePrediction:
    """GAdaNext coarse-to-fine (θ, w) for each patch.

    Args:
      params: GAdaNext parameters (or a ``{"params": ...}`` variable dict).
      rgb_patch: (N, S, S, 3) uint8 (or float [0, 1]), or one (S, S, 3) patch.
      depth_patch: (N, S, S) float32 metres, or one (S, S).
      spec: the gripper.
      config: the architecture; inferred from ``params`` when None.
      n_centres: best coarse cells refined on the fine grid.
      clearance: narrower fine widths (2 px each) the network must also accept for a candidate
        to be chosen (module docstring); 0 = the paper's argmax over the fine grid.

    Returns:
      PosePrediction with (N,) arrays (() for an unbatched patch). θ is on the fine grid
      around a coarse cell, θ ∈ [0, 2π); w within the gripper's width range.
    """
    variables = _variables(params)
    config = config or gadanext_config(variables)
    rgb, depth, single = _check_patches(rgb_patch, depth_patch, config.size)
    th, wd, masks = _coarse(spec, config.size)
    if not 1 <= n_centres <= th.shape[0]:
        raise ValueError(f"n_centres must be in [1, {th.shape[0]}], got {n_centres}")
    if not (isinstance(clearance, (int, np.integer)) and 0 <= clearance <= 8):
        raise ValueError(f"clearance must be an integer in [0, 8], got {clearance!r}")
    out = coarse_to_fine(variables, rgb, depth, spec, th, wd, masks, config=config,
                         n_centres=n_centres, clearance=int(clearance))
    return jax.tree.map(lambda v: v[0], out) if single else out


@functools.partial(jax.jit, static_argnames=("n", "min_distance"))
def _localize(variables, rgb, depth, n, min_distance, threshold):
    maps = GRConvNet(grconvnet_config(variables)).apply(variables, rgb, depth, train=False)
    return jax.vmap(lambda m: postprocess(m, n=n, min_distance=min_distance,
                                          threshold=threshold))(maps)


def localize(params, rgb, depth, *, n: int = 1, min_distance: int = 5,
             threshold: float = 0.2) -> GraspPeaks:
    """GR-ConvNet grasps, best first.

    Args:
      params: GR-ConvNet variables ``{"params", "batch_stats"}``.
      rgb: (H, W, 3) or (B, H, W, 3) uint8 / float [0, 1]; H, W multiples of 4.
      depth: (H, W) or (B, H, W) float32 metres.
      n: grasps per image. min_distance: peak separation px. threshold: min quality.

    Returns:
      GraspPeaks with (n,) arrays, or (B, n) for a batch; x, y, width in image pixels.
    """
    rgb, depth = jnp.asarray(rgb), jnp.asarray(depth, jnp.float32)
    single = rgb.ndim == 3
    if single:
        rgb, depth = rgb[None], depth[None]
    if rgb.ndim != 4 or rgb.shape[-1] != 3 or depth.shape != rgb.shape[:3]:
        raise ValueError(f"rgb must be (H, W, 3) and depth (H, W) (optionally batched), got "
                         f"{rgb.shape} and {depth.shape}")
    if "batch_stats" not in params:
        raise ValueError("GR-ConvNet variables need 'params' and 'batch_stats'")
    out = _localize(params, rgb, depth, n, min_distance, jnp.float32(threshold))
    return jax.tree.map(lambda v: v[0], out) if single else out
