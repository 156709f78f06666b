"""HybGrasp as one system: localize (GR-ConvNet) → adapt (GAdaNext) → refine (DRLR) → choose.

``HybGrasp`` is a frozen pytree holding everything the three stages need: the gripper, the
GR-ConvNet, GAdaNext and DRLR parameters, GAdaNext's coarse candidates (rendered once), the
clearance and the scale rules. ``HybGrasp.shipped(gripper)`` builds it from the packaged
checkpoints; ``model(rgb, depth)`` returns the ``k`` candidate grasps ranked best first
(``RankedGrasps``, image pixels of the input); ``model.timed(rgb, depth)`` also returns the
milliseconds of each stage. A batch of images (``rgb (B, H, W, 3)``) runs through one
``jax.vmap`` of the single-image function, so ``model(batch)[i] == model(batch[i])``.

Stages, for one image (all inside one ``jax.jit``):

1. **Scale.** GR-ConvNet runs at the scale it was trained at, whatever the input's resolution:
   our synthetic data's 2 mm per table pixel (``TRAIN_PX_PER_M`` = 500), which is also the
   scale of Jacquard's 1024 px images resized to 224 px. With ``input_px_per_m`` (image pixels
   per metre on the table, known for a calibrated camera such as the simulator's) the image is
   resized by ``TRAIN_PX_PER_M / input_px_per_m``; without it, by ``TRAIN_SIDE / min(H, W)``
   (Jacquard's rule: the shorter side becomes 224 px). Depth holes (NaN, ±inf, ≤ 0: Jacquard's
   stereo depth marks them −1) and readings implausibly far above or below the table plane
   are filled by neighbour averaging (``fill_depth_holes``) and what remains by the farthest
   valid depth (the table), and isolated spikes are clamped to their neighbours
   (``SPECKLE_M``), before anything sees them (``hybgrax.observe``).
2. **Localize.** GR-ConvNet's quality map, ``postprocess``: the ``k`` best local maxima at
   least ``min_distance`` apart, none within ``min_distance`` of the image border (the
   original's ``peak_local_max`` excludes them too; on real Jacquard images border peaks are
   off the object). Before them (``centroid_first``) goes the centroid of the object pixels
   around the first peak (``centroid_point``; not for PM, which is GR-ConvNet's own grasp):
   GR-ConvNet's peaks sit 1–2 cm off the middle of small objects, where a two-finger grasp
   lifts with a torque and slips off wedge-like sides (on random-val with 2f, even the
   exhaustive rule at the pipeline's points slipped 11 times in 59); measured on the dev
   objects (``--set cf:centroid_first=true`` before it was
   the default): random-val 91.9 → 92.9 % (2f 88.1 → 93.2 %), household-dev 83.0 → 86.3 %.
   After them come ``extra_points`` (16) fallback points: object pixels on
   an ``extra_stride`` (6 px) grid, best GR-ConvNet quality first (``object_points``), tried
   only when no peak gives a feasible pose (a bowl wider than the opening, a cup whose floor
   the fingers would hit: the graspable rim is not where GR-ConvNet's peaks are).
3. **Crop.** A ``S × S`` RGB-D patch at each point, at the scale the weak labels were made at:
   one patch pixel is ``1 / spec.px_per_m`` metres, i.e. ``TRAIN_PX_PER_M / spec.px_per_m``
   training-scale pixels (1 for the paper's grippers). ``crop_patch_jax`` follows the label
   cropper's index rule (``hybgrax.data.patches.box_indices``), so it returns the same pixels.
   The observed mask, made only where the cascade evaluates a point, is what the fingers
   would hit (``obstacles="reach"``, ``depth.reach_mask``): the open fingers are lowered ``grasp_depth`` (3 cm) below the
   surface at the point, never closer than ``tip_clearance`` (3 mm) to the table (the
   simulator's protocol), and everything above that height is an obstacle; dilated by
   ``margin_px`` (below). The labeller's object mask (1 cm above the table,
   ``obstacles="object"``) misses a cup's 5 mm floor, under a grasp centred over it.
   Measured on the dev objects (``python experiments/tune_pipeline_dev.py --trials 60 --set
   obj:obstacles=object,extra_points=0 --set noextra:extra_points=0``; five grippers, mean
   SR): household-dev 75.0 % (object mask, no extra points) → 78.7 % (reach) → 83.0 %
   (reach + extra points); random-val 91.5 → 91.5 → 91.9 %.
4. **Adapt.** GAdaNext coarse-to-fine with the clearance rule (``hybgrax.models.inference``).
5. **Refine.** The gripper's DRLR policy, greedy, from GAdaNext's pose, on the observed mask
   (``hybgrax.rl.refine``: the best pose visited by Q on that mask). When that pose is still
   infeasible on the mask, DRLR runs once more from the uniform start the ``drlr`` variant
   uses at that point (``restart=True``, ours) and its pose is taken if feasible, so HybGrasp
   is never infeasible on the mask where only DRLR is feasible; it costs a second refinement
   (≈ 5 ms) only then. It does not close Table I's 4f-v1 gap (HybGrasp 94.3 vs only DRLR
   97.9 %): 27 of HybGrasp's 29 failures there are poses *feasible* on the observed (dilated
   depth) mask that fail the patch check on the true mask, and only DRLR succeeds on all 27.
6. **Choose.** Candidates are ranked by (a) a valid point: a GR-ConvNet peak above the
   threshold whose patch holds object pixels (``has_object``, on the whole image's object
   mask; GR-ConvNet also fires on an empty table;
   with no valid point the answer is "no grasp found"), (b) the final pose being
   *feasible on the observed mask* (no footprint collision, a non-empty sweep: the paper's own
   success check, on what the camera sees), (c) the point lying within ``centre_tolerance``
   (12) training-scale pixels (2.4 cm) of the centroid of the object pixels around it
   (``centre_distance``, a ``centre_window`` = 96 px square), then (d) GR-ConvNet's quality,
   i.e. the paper's "best suitable location" among those where the adapted gripper fits.
   (c) is ours (``point_order="centre"``; ``"quality"`` drops it): GR-ConvNet, trained on
   small objects, puts its best peaks at the ends of long tools, where a lift far from the
   centre of mass swings the tool out of the fingers; on the household *dev* objects (60
   trials per gripper, ``python experiments/tune_pipeline_dev.py --set
   c12:point_order=centre,centre_tolerance=12 --set c24:…``) the mean SR over the five
   grippers went from 64.0 % (quality order) to 75.0 % with 12 px (66.7 % with 24 px; 70.7 %
   ordering by distance alone, which also cost random-val 3 points); on random-val it stayed
   91.5 % (small objects: every peak is within 12 px of the centre). Why not GAdaNext's
   score first: it judges a pose *given* the point, is uncalibrated across points, and refers
   to the pose before refinement; why not Q: Q's terms (overlap area, centroid distance) are
   relative to each patch, not comparable across points.
   Since that ranking puts the first valid, feasible point in the (c, d) order on top, the
   pipeline by default evaluates the points one at a time in that order and stops there
   (``cascade=True``): the same best grasp as evaluating all k, at the cost of one point when
   the best-quality point works (``cascade=False`` evaluates all k in one batch, for a full
   ranking).

**Margin** (``margin_px``, default 2): DRLR maximises Q on the observed mask, and Q prefers the
narrowest feasible opening, so the refined fingers sit on the mask's edge and a pixel of
depth noise collides; the physics baseline of ``hybgrax.eval.methods`` dilates its mask 2 px
for the same reason, and a quick check of GAdaNext → DRLR at the centroid (random-test, 100
trials) went from 70 % / 90 % SR (4f-v1 / 3f-v2) to 87 % / 96 % with a 2 px dilation.

Variants behind the same interface (paper Table I, and the PM baseline of Table III), each at
the same GR-ConvNet points so that they differ only in (θ, w):

* ``hybgrasp`` — GAdaNext + DRLR (the paper's system);
* ``gadanext`` — only GAdaNext;
* ``drlr`` — only DRLR, from a uniform random start (seeded by ``seed``);
* ``rule`` — the rule-based search: exhaustive (1°, 20 px) Q on the observed mask, the best
  feasible candidate (the best by Q when none is);
* ``pm`` — the parallel model: GR-ConvNet's own angle and opening applied to the gripper as-is
  (width converted to the gripper's pixels and clipped to its range), at the first valid point
  in ``localize``'s order: PM has no feasibility check, so none chooses its point (the
  ``feasible`` flag is still reported).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from importlib import resources
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hybgrax.depth import object_mask_from_depth, reach_mask, table_plane
from hybgrax.grids import coarse_grid, exhaustive_grid
from hybgrax.grippers import GripperSpec, resolve_gripper
from hybgrax.models.gadanext import GAdaNextConfig
from hybgrax.models.grconvnet import WIDTH_SCALE, GRConvNet, GraspPeaks, postprocess
from hybgrax.models.grconvnet import config_from_params as grconvnet_config
from hybgrax.models.inference import DEFAULT_CLEARANCE, candidate_masks, coarse_to_fine
from hybgrax.observe import TRAIN_PX_PER_M, TRAIN_SIDE, crop_patch_jax, dilate, prepare_image
from hybgrax.quality import CandidateBank, QParams, make_candidate_bank, score_bank, score_pose
from hybgrax.rl.refine import refine

__all__ = ["HybGrasp", "RankedGrasps", "VARIANTS", "TRAIN_PX_PER_M", "TRAIN_SIDE",
           "crop_patch_jax", "prepare_image"]

VARIANTS = ("hybgrasp", "gadanext", "drlr", "rule", "pm")


@struct.dataclass
class RankedGrasps:
    """The ``k`` candidates of one image, best first (arrays (k,), or (B, k) for a batch).

    x, y: grasp centre, column / row in the *input* image's pixels; theta: radians (DESIGN.md:
    the gripper's closing axis, counter-clockwise in the image), in [0, 2π); width: opening in
    input-image pixels; width_px: opening in the gripper's patch pixels (metres =
    width_px / spec.px_per_m); quality: GR-ConvNet's smoothed quality at the point; score: the
    pose's own score (GAdaNext's sigmoid for ``hybgrasp`` / ``gadanext``, feasibility-gated
    sigmoid of Q/100 for ``rule`` / ``drlr``, GR-ConvNet's quality for ``pm``); feasible: the
    pose passes the footprint/sweep check on the observed (dilated) mask; valid: the point is a
    GR-ConvNet peak above the threshold *and* its patch holds object pixels (False: no
    grasp there; an image where no slot is valid is "no grasp found"); evaluated: the
    variant's pose was computed there (``HybGrasp.cascade`` stops at the first feasible one;
    an unevaluated slot holds GR-ConvNet's rectangle, score 0, feasible False).
    """

    x: jnp.ndarray
    y: jnp.ndarray
    theta: jnp.ndarray
    width: jnp.ndarray
    width_px: jnp.ndarray
    quality: jnp.ndarray
    score: jnp.ndarray
    feasible: jnp.ndarray
    valid: jnp.ndarray
    evaluated: jnp.ndarray

    def to_list(self) -> list[dict]:
        """The valid, evaluated candidates of one image as JSON-able dicts (θ in degrees),
        best first."""
        a = jax.tree.map(np.asarray, self)
        if a.x.ndim != 1:
            raise ValueError("to_list takes one image's grasps; index the batch first")
        return [dict(x=float(a.x[i]), y=float(a.y[i]),
                     theta_deg=round(math.degrees(float(a.theta[i])), 4),
                     width=float(a.width[i]), width_px=float(a.width_px[i]),
                     quality=float(a.quality[i]), score=float(a.score[i]),
                     feasible=bool(a.feasible[i])) for i in range(a.x.size)
                if a.valid[i] and a.evaluated[i]]


@struct.dataclass
class HybGrasp:
    """The whole system for one gripper (module docstring). Build with ``shipped`` or ``load``.

    Pytree fields (traced): spec, grconvnet (GR-ConvNet variables), gadanext (GAdaNext
    variables), policy (DRLR parameters), coarse (GAdaNext's coarse thetas (K,), widths (K,),
    masks (K, S, S)), bank (the exhaustive grid's ``CandidateBank`` for ``rule``, else None),
    q_params. Static fields: the rest (changing one recompiles).
    """

    spec: GripperSpec
    grconvnet: Any
    gadanext: Any
    policy: Any
    coarse: tuple
    bank: CandidateBank | None
    q_params: QParams
    gadanext_config: GAdaNextConfig = struct.field(pytree_node=False)
    network: Any = struct.field(pytree_node=False)
    variant: str = struct.field(pytree_node=False, default="hybgrasp")
    k: int = struct.field(pytree_node=False, default=5)
    clearance: int = struct.field(pytree_node=False, default=DEFAULT_CLEARANCE)
    n_centres: int = struct.field(pytree_node=False, default=2)
    margin_px: int = struct.field(pytree_node=False, default=2)
    min_height: float = struct.field(pytree_node=False, default=0.01)
    min_distance: int = struct.field(pytree_node=False, default=5)
    threshold: float = struct.field(pytree_node=False, default=0.2)
    dtheta: float = struct.field(pytree_node=False, default=math.radians(5.0))
    dw: float = struct.field(pytree_node=False, default=2.0)
    steps: int = struct.field(pytree_node=False, default=100)
    input_px_per_m: float | None = struct.field(pytree_node=False, default=None)
    seed: int = struct.field(pytree_node=False, default=0)
    cascade: bool = struct.field(pytree_node=False, default=True)
    point_order: str = struct.field(pytree_node=False, default="centre")
    table: str = struct.field(pytree_node=False, default="patch")
    centre_window: int = struct.field(pytree_node=False, default=96)
    centre_tolerance: float = struct.field(pytree_node=False, default=12.0)
    # training-scale pixels per patch pixel, TRAIN_PX_PER_M / spec.px_per_m (1 for the paper's
    # grippers); static because it sets the crop's shape, kept in step with spec by configured()
    patch_scale: float = struct.field(pytree_node=False, default=1.0)
    obstacles: str = struct.field(pytree_node=False, default="reach")
    grasp_depth: float = struct.field(pytree_node=False, default=0.03)
    tip_clearance: float = struct.field(pytree_node=False, default=0.003)
    extra_points: int = struct.field(pytree_node=False, default=16)
    centroid_first: bool = struct.field(pytree_node=False, default=True)
    extra_stride: int = struct.field(pytree_node=False, default=6)
    restart: bool = struct.field(pytree_node=False, default=True)

    # ---------------------------------------------------------------- construction

    @classmethod
    def load(cls, gripper: str | GripperSpec, *, grconvnet: str, gadanext: str, drlr: str,
             variant: str = "hybgrasp", **options) -> "HybGrasp":
        """From checkpoint directories (training workdirs or the shipped ones).

        Args:
          gripper: a preset name, a ``.toml`` path or a GripperSpec.
          grconvnet, gadanext: training workdirs. drlr: a policy directory (``policy.json``).
          variant: one of ``VARIANTS``. options: any static field (k, clearance, margin_px,
            threshold, input_px_per_m, seed, …), as ``configured`` takes them.
        """
        from hybgrax.rl.checkpointing import load_policy
        from hybgrax.train.gadanext import load_gadanext
        from hybgrax.train.grconvnet import load_grconvnet

        spec = resolve_gripper(gripper) if isinstance(gripper, str) else gripper
        _, gr = load_grconvnet(grconvnet)
        ga_cfg, ga = load_gadanext(gadanext)
        pol = load_policy(drlr)
        size = ga_cfg.size
        th, wd = coarse_grid(spec).flat()
        coarse = (th, wd, jax.jit(candidate_masks, static_argnums=3)(spec, th, wd, size))
        ga = ga if "params" in ga else {"params": ga}
        model = cls(spec=spec, grconvnet=gr, gadanext=ga, policy=pol.params, coarse=coarse,
                    bank=None, q_params=pol.q_params, gadanext_config=ga_cfg,
                    network=pol.network, variant=variant, dtheta=pol.dtheta, dw=pol.dw,
                    steps=pol.steps)
        return model.configured(**options)  # checks the options, builds the rule's bank

    @classmethod
    def shipped(cls, gripper: str | GripperSpec, variant: str = "hybgrasp", *,
                drlr_gripper: str | None = None, **options) -> "HybGrasp":
        """From the packaged checkpoints. The DRLR policy is the one shipped for the gripper's
        name (``drlr_gripper`` names another, e.g. for a custom gripper)."""
        root = resources.files("hybgrax") / "checkpoints"
        spec = resolve_gripper(gripper) if isinstance(gripper, str) else gripper
        name = drlr_gripper or spec.name
        pol = root / "drlr" / name
        if not (pol / "policy.json").is_file():
            shipped = sorted(p.name for p in (root / "drlr").iterdir() if p.is_dir())
            raise ValueError(f"no shipped DRLR policy for gripper {name!r} (shipped: "
                             f"{', '.join(shipped)}); pass drlr_gripper= or use HybGrasp.load")
        return cls.load(spec, grconvnet=str(root / "grconvnet"), gadanext=str(root / "gadanext"),
                        drlr=str(pol), variant=variant, **options)

    def configured(self, **changes) -> "HybGrasp":
        """A copy with fields changed, checked (variant, k, clearance, margin_px,
        input_px_per_m), ``patch_scale`` kept in step with ``spec`` and the rule's candidate
        bank built when needed. (flax's plain ``replace`` does none of this.)"""
        new = dataclasses.replace(self, **changes)
        new = dataclasses.replace(new, patch_scale=TRAIN_PX_PER_M / float(new.spec.px_per_m))
        new._check()
        if new.variant == "rule" and new.bank is None:
            size = new.gadanext_config.size
            new = dataclasses.replace(new, bank=jax.jit(make_candidate_bank, static_argnums=2)(
                new.spec, exhaustive_grid(new.spec), size, new.q_params.margin))
        return new

    def _check(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, got "
                             f"{self.variant!r}")
        if not (isinstance(self.k, (int, np.integer)) and 1 <= self.k <= 64):
            raise ValueError(f"k must be an integer in [1, 64], got {self.k!r}")
        if not (isinstance(self.clearance, (int, np.integer)) and 0 <= self.clearance <= 8):
            raise ValueError(f"clearance must be an integer in [0, 8], got {self.clearance!r}")
        if self.table not in ("patch", "image"):
            raise ValueError(f"table must be 'patch' or 'image', got {self.table!r}")
        for name, lo in (("extra_points", 0), ("extra_stride", 1)):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and lo <= v <= 256):
                raise ValueError(f"{name} must be an integer in [{lo}, 256], got {v!r}")
        if self.obstacles not in ("reach", "object"):
            raise ValueError(f"obstacles must be 'reach' or 'object', got {self.obstacles!r}")
        for name in ("grasp_depth", "tip_clearance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 0.5):
                raise ValueError(f"{name} must be metres in [0, 0.5], got {v!r}")
        if self.point_order not in ("quality", "centre"):
            raise ValueError(f"point_order must be 'quality' or 'centre', got "
                             f"{self.point_order!r}")
        if not 0 <= self.margin_px <= 8:
            raise ValueError(f"margin_px must be in [0, 8], got {self.margin_px!r}")
        if self.input_px_per_m is not None and not (math.isfinite(self.input_px_per_m)
                                                    and self.input_px_per_m > 0):
            raise ValueError(f"input_px_per_m must be positive, got {self.input_px_per_m!r}")

    # ---------------------------------------------------------------- scales

    def image_scale(self, shape) -> float:
        """Training-scale pixels per input pixel for an input of ``shape`` (H, W, ...)."""
        if self.input_px_per_m is not None:
            return TRAIN_PX_PER_M / float(self.input_px_per_m)
        return TRAIN_SIDE / float(min(shape[0], shape[1]))

    def working_shape(self, shape) -> tuple[int, int]:
        """The (h, w) GR-ConvNet sees for an input of ``shape``: scaled, rounded to multiples
        of 4 (the network's stride)."""
        s = self.image_scale(shape)
        h, w = (max(4, int(round(v * s / 4)) * 4) for v in shape[:2])
        return h, w


    # ---------------------------------------------------------------- stages (one image)

    def localize(self, rgb, depth) -> GraspPeaks:
        """Stage A on a prepared image: the ``k`` best GR-ConvNet peaks (training scale), in
        the order the cascade tries them (``point_order``, module docstring step 6), then the
        ``extra_points`` fallback points (``object_points``); valid slots first."""
        maps = GRConvNet(grconvnet_config(self.grconvnet)).apply(
            self.grconvnet, rgb[None], depth[None], train=False)
        maps = jax.tree.map(lambda v: v[0], maps)
        peaks = postprocess(maps, n=self.k, min_distance=self.min_distance,
                            threshold=self.threshold)  # border peaks excluded by default
        obj = object_mask_from_depth(depth, min_height=self.min_height)  # whole-image plane
        if self.point_order == "centre":
            far = self.centre_distance(obj, peaks) > self.centre_tolerance
            order = jnp.argsort(2 * (~peaks.valid) + far, stable=True)  # then quality order
            peaks = jax.tree.map(lambda v: v[order], peaks)
        if self.centroid_first and self.variant != "pm":  # PM: GR-ConvNet's own grasp
            first = self.centroid_point(maps, obj, peaks)
            peaks = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), first, peaks)
        if self.extra_points:
            extra = self.object_points(maps, obj)
            peaks = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), peaks, extra)
        peaks = peaks.replace(valid=peaks.valid & self.has_object(obj, peaks))
        order = jnp.argsort(~peaks.valid, stable=True)  # the cascade walks the valid prefix
        return jax.tree.map(lambda v: v[order], peaks)

    def has_object(self, obj, points: GraspPeaks):
        """(n,) whether the patch at each point (``gadanext_config.size × patch_scale``
        training-scale px) holds object pixels of ``obj`` (the whole-image object mask):
        GR-ConvNet also fires on an empty table, and there is no grasp there."""
        rows, cols = jnp.indices(obj.shape, dtype=jnp.float32)
        half = self.gadanext_config.size * self.patch_scale / 2
        return jax.vmap(lambda x, y: jnp.any(obj & (jnp.abs(cols - x) < half)
                                             & (jnp.abs(rows - y) < half)))(points.x, points.y)

    def object_points(self, maps, obj) -> GraspPeaks:
        """The fallback points (``extra_points`` of them, tried when none of GR-ConvNet's ``k``
        peaks gives a feasible pose): pixels of the whole-image object mask ``obj`` on a grid of
        ``extra_stride`` px, by GR-ConvNet's raw quality there, best first, with its angle and
        width (the PM pose); border pixels (``min_distance``) excluded. GR-ConvNet's peaks sit
        where its training objects were grasped (their middles); on a bowl wider than the
        opening, a box longer than it or a cup whose floor the fingers would hit, the graspable
        places (a rim, an end) are elsewhere on the object, and only the object says where."""
        h, w = obj.shape
        st, b = self.extra_stride, self.min_distance
        rows, cols = jnp.indices((h, w))
        grid = ((rows - b) % st == 0) & ((cols - b) % st == 0)
        grid &= (rows >= b) & (rows < h - b) & (cols >= b) & (cols < w - b)
        q = maps["quality"]
        score, flat = jax.lax.top_k(jnp.where(grid & obj, q, -jnp.inf).reshape(-1),
                                    self.extra_points)
        return _map_grasps(maps, flat, q.reshape(-1)[flat], jnp.isfinite(score))

    def centroids(self, obj, points: GraspPeaks):
        """(cx, cy, n), each (k,): the centroid (training-scale px) of the object pixels
        ``obj`` (``object_mask_from_depth`` of the whole image) within a ``centre_window`` px
        square around each point, and their number."""
        rows, cols = jnp.indices(obj.shape, dtype=jnp.float32)
        half = self.centre_window / 2

        def one(x, y):
            near = obj & (jnp.abs(cols - x) <= half) & (jnp.abs(rows - y) <= half)
            n = jnp.sum(near)
            cx, cy = (jnp.sum(jnp.where(near, v, 0.0)) / jnp.maximum(n, 1) for v in (cols, rows))
            return cx, cy, n

        return jax.vmap(one)(points.x, points.y)

    def centre_distance(self, obj, points: GraspPeaks):
        """(k,) distance (training-scale px) from each point to its ``centroids``: how far the
        grasp is from the middle of the object it is on (∞ with none)."""
        cx, cy, n = self.centroids(obj, points)
        return jnp.where(n > 0, jnp.hypot(cx - points.x, cy - points.y), jnp.inf)

    def centroid_point(self, maps, obj, peaks: GraspPeaks) -> GraspPeaks:
        """One point: the ``centroids`` pixel of the first peak (GR-ConvNet's angle and width
        there, the peak's quality), valid when the peak is and object pixels are near it."""
        cx, cy, n = self.centroids(obj, jax.tree.map(lambda v: v[:1], peaks))
        h, w = obj.shape
        x, y = jnp.clip(jnp.round(cx), 0, w - 1), jnp.clip(jnp.round(cy), 0, h - 1)
        return _map_grasps(maps, (y * w + x).astype(jnp.int32), peaks.quality[:1],
                           peaks.valid[:1] & (n > 0))

    def crop(self, rgb, depth, points: GraspPeaks):
        """Patches at the points: rgb (n, S, S, 3) float32, depth (n, S, S) and the table's
        depth under them, (n, S, S) with ``table="image"`` (the plane fitted on the whole
        image) or None (``"patch"``, the default: each patch fits its own). The trade-off,
        measured: a large object leaves a patch little table, so its own plane sits a few mm
        high and its noise estimate takes in a bowl's floor as table noise, freeing the floor
        for the fingers; on the dev objects (``python experiments/tune_pipeline_dev.py
        --trials 60 --set img:table=image``) the whole-image plane took household-dev from
        92.0 % mean SR and 5 collisions in 300 trials (all on bowls) to 93.7 % and none,
        random-val unchanged (92.9 %). But on real Jacquard stereo depth (the 8 shared
        development samples, 2f) it moved 2 of 8 best grasps 1–2 cm off the object, where
        the table is not one plane to within the noise; on-object grasps on real images
        weigh more than bowls in our simulator, so the default stays ``"patch"``. The
        observed masks are made from them (``observe``) only at the points the cascade
        evaluates."""
        size, s = self.gadanext_config.size, self.patch_scale
        cut = jax.vmap(lambda im, x, y: crop_patch_jax(im, x, y, s, size), in_axes=(None, 0, 0))
        prgb, pdep = cut(rgb, points.x, points.y), cut(depth, points.x, points.y)
        table = None
        if self.table == "image":
            table = cut(table_plane(depth, min_height=self.min_height), points.x, points.y)
        return prgb, pdep, table

    def observe(self, pdep, table=None):
        """Observed obstacle masks of depth patches: (n, S, S) metres → (n, S, S) bool, dilated
        by ``margin_px``; ``table`` (n, S, S): the table's depth under each patch (fitted on the
        whole image), else each patch fits its own. ``obstacles="reach"`` (default):
        ``depth.reach_mask``, what the fingers hit when lowered ``grasp_depth`` below the
        surface at the point (never below ``tip_clearance``); ``"object"``: everything
        ``min_height`` above the table (``object_mask_from_depth``, the labeller's mask)."""
        if self.obstacles == "reach":
            mask = functools.partial(reach_mask, grasp_depth=self.grasp_depth,
                                     tip_clearance=self.tip_clearance,
                                     min_height=self.min_height)
        else:
            mask = functools.partial(object_mask_from_depth, min_height=self.min_height)
        masks = (jax.vmap(mask)(pdep) if table is None else
                 jax.vmap(lambda d, t: mask(d, table_depth=t))(pdep, table))
        return jax.vmap(dilate, in_axes=(0, None))(masks, self.margin_px)

    def adapt(self, prgb, pdep):
        """Stage B: GAdaNext coarse-to-fine → theta0 (k,), w0 (k,), score (k,)."""
        out = coarse_to_fine(self.gadanext, prgb, pdep, self.spec, *self.coarse,
                             config=self.gadanext_config, n_centres=self.n_centres,
                             clearance=self.clearance)
        return out.theta, out.width, out.score

    def refine(self, masks, theta0, w0):
        """Stage C: the DRLR policy from (theta0, w0) on the observed masks → theta, width."""
        res = refine(self.policy, masks, self.spec, theta0, w0, network=self.network,
                     q_params=self.q_params, dtheta=self.dtheta, dw=self.dw, steps=self.steps)
        return res.theta, res.width, res.q, res.feasible

    def rule(self, masks):
        """The rule-based search on the observed masks → theta (k,), width (k,), q (k,)."""
        terms = jax.vmap(score_bank, in_axes=(0, None, None))(masks, self.bank, self.q_params)
        q = terms.q.reshape(masks.shape[0], -1)
        feas = terms.feasible.reshape(masks.shape[0], -1)
        best = jnp.argmax(jnp.where(feas, q, q - 1e6), axis=-1)
        return self.bank.thetas[best], self.bank.widths[best], jnp.take_along_axis(
            q, best[:, None], axis=-1)[:, 0]

    def poses(self, prgb, pdep, masks, points: GraspPeaks, index):
        """(θ, w, score) of this variant at n points: (n,) each; ``index`` (n,) int32 is each
        point's rank (it seeds ``drlr``'s uniform start, so a point's pose does not depend on
        which other points are evaluated with it)."""
        if self.variant == "pm":
            return (*self._pm_pose(points), points.quality)
        if self.variant == "rule":
            th, w, q = self.rule(masks)
            return th, w, jax.nn.sigmoid(q / 100.0)
        if self.variant == "drlr":
            th, w, q, _ = self.refine(masks, *self._uniform_start(index))
            return th, w, jax.nn.sigmoid(q / 100.0)
        th, w, score = self.adapt(prgb, pdep)
        if self.variant == "hybgrasp":
            th, w, _, feas = self.refine(masks, th, w)
            if self.restart:  # module docstring, step 5
                def again(_):
                    th2, w2, _, f2 = self.refine(masks, *self._uniform_start(index))
                    take = ~feas & f2
                    return jnp.where(take, th2, th), jnp.where(take, w2, w)

                th, w = jax.lax.cond(jnp.all(feas), lambda _: (th, w), again, None)
        return th, w, score

    def _uniform_start(self, index):
        """The ``drlr`` variant's start at points of rank ``index`` (n,): θ0, w0, each (n,)."""
        wmin, wmax = self.spec.width_min, self.spec.width_max

        def start(i):
            kt, kw = jax.random.split(jax.random.fold_in(jax.random.key(self.seed), i))
            return (jax.random.uniform(kt, (), maxval=2 * jnp.pi),
                    jax.random.uniform(kw, (), minval=wmin, maxval=wmax))

        return jax.vmap(start)(index)

    def _pm_pose(self, points: GraspPeaks):
        """GR-ConvNet's rectangle as the gripper's pose: θ (k,) in [0, 2π), w (k,) patch px."""
        w = jnp.clip(points.width / self.patch_scale, self.spec.width_min, self.spec.width_max)
        return jnp.mod(points.theta, 2 * jnp.pi), w

    def _feasible(self, masks, theta, width):
        return jax.vmap(lambda m, t, w: score_pose(m, self.spec, t, w, self.q_params).feasible
                        )(masks, theta, width)

    def evaluate_points(self, prgb, pdep, ptable, points: GraspPeaks):
        """Poses at the k points → theta, width, score, feasible, evaluated, each (k,).

        ``cascade=False``: every point, as one batch. ``cascade=True``: one point at a time in
        ``localize``'s order (a ``lax.while_loop``), stopping at the first valid point whose pose
        is feasible on the observed mask — the candidate the ranking puts first anyway, so
        the best grasp is the same (up to float rounding of batched vs single network calls)
        while the usual cost is one point's, not k. Points after it are not evaluated
        (``evaluated`` False, pose = GR-ConvNet's rectangle, score 0, feasible False).
        """
        k = points.x.shape[0]
        valid = points.valid
        if not self.cascade:
            masks = self.observe(pdep, ptable)
            th, w, sc = self.poses(prgb, pdep, masks, points, jnp.arange(k))
            return th, w, sc, self._feasible(masks, th, w), jnp.ones(k, bool)
        init = (jnp.int32(0), jnp.bool_(False), *self._pm_pose(points), jnp.zeros(k),
                jnp.zeros(k, bool), jnp.zeros(k, bool))

        def body(c):
            i, _, th, w, sc, feas, ev = c
            one = lambda a: jax.lax.dynamic_slice_in_dim(a, i, 1)  # noqa: E731
            mask = self.observe(one(pdep), None if ptable is None else one(ptable))
            t, ww, ss = self.poses(one(prgb), one(pdep), mask, jax.tree.map(one, points),
                                   i[None])
            f = self._feasible(mask, t, ww)[0]
            put = lambda a, v: a.at[i].set(v.astype(a.dtype))  # noqa: E731
            done = valid[i] & (f | (self.variant == "pm"))  # PM: GR-ConvNet's first point
            return (i + 1, done, put(th, t[0]), put(w, ww[0]), put(sc, ss[0]),
                    put(feas, f), put(ev, jnp.bool_(True)))

        n = jnp.sum(points.valid)  # valid slots come first (localize's order)
        out = jax.lax.while_loop(lambda c: (c[0] < n) & ~c[1], body, init)
        return out[2:]

    def choose(self, points: GraspPeaks, theta, width, score, feasible, evaluated,
               scale) -> RankedGrasps:
        """Rank the candidates (module docstring, step 6) and map them to input pixels."""
        valid = points.valid
        fits = (feasible & evaluated) if self.variant != "pm" else jnp.zeros_like(feasible)
        key = 2 * valid.astype(jnp.int32) + fits.astype(jnp.int32)
        order = jnp.argsort(-key, stable=True)  # points arrive in localize's order
        px = width * self.patch_scale / scale
        g = RankedGrasps(x=points.x / scale, y=points.y / scale,
                         theta=jnp.mod(theta, 2 * jnp.pi), width=px, width_px=width,
                         quality=points.quality, score=score, feasible=feasible & evaluated,
                         valid=valid, evaluated=evaluated)
        return jax.tree.map(lambda v: v[order][:self.k], g)  # the k best of k + extra_points

    def run_one(self, rgb, depth) -> RankedGrasps:
        """The whole pipeline on one input image (traceable; ``__call__`` jits and vmaps it)."""
        shape = self.working_shape(rgb.shape)
        scale = shape[1] / rgb.shape[1]
        rgb_t, depth_t = prepare_image(rgb, depth, shape)
        points = self.localize(rgb_t, depth_t)
        prgb, pdep, ptable = self.crop(rgb_t, depth_t, points)
        return self.choose(points, *self.evaluate_points(prgb, pdep, ptable, points),
                           scale)

    # ---------------------------------------------------------------- entry points

    def __call__(self, rgb, depth) -> RankedGrasps:
        """Ranked grasps for one image ((H, W, 3) uint8 or float [0, 1], (H, W) metres) or a
        batch ((B, H, W, 3), (B, H, W)): RankedGrasps of (k,) or (B, k) arrays.

        Raises:
          ValueError: for mismatched or malformed shapes, or an image smaller than 16 px.
        """
        rgb, depth, single = _check_images(rgb, depth)
        if single:  # unbatched: the cascade's and the restart's branches stay branches (under
            return _run_single(self, rgb[0], depth[0])  # vmap a cond computes both sides)
        return _run_batch(self, rgb, depth)

    def timed(self, rgb, depth, repeats: int = 1) -> tuple[RankedGrasps, dict]:
        """One image through the stages one at a time, each jitted and timed (after a warm-up
        call): (RankedGrasps, {stage: median ms}) with stages prepare, localize, crop, pose
        (adapt / refine / rule for the variant, at each evaluated point) and choose, their
        total, and ``points_evaluated``. The stage split costs a few host round trips;
        ``__call__`` runs them fused."""
        rgb, depth, single = _check_images(rgb, depth)
        if not single:
            raise ValueError("timed takes one image")
        rgb, depth = rgb[0], depth[0]
        shape = self.working_shape(rgb.shape)
        scale = shape[1] / rgb.shape[1]
        stages = _stage_fns(shape)
        times: dict[str, list] = {k: [] for k in ("prepare", "localize", "crop", "pose",
                                                   "choose")}
        for rep in range(repeats + 1):
            t = {}
            t0 = time.perf_counter()
            rgb_t, depth_t = jax.block_until_ready(stages["prepare"](rgb, depth))
            t["prepare"] = time.perf_counter()
            points = jax.block_until_ready(stages["localize"](self, rgb_t, depth_t))
            t["localize"] = time.perf_counter()
            prgb, pdep, ptab = jax.block_until_ready(stages["crop"](self, rgb_t, depth_t, points))
            t["crop"] = time.perf_counter()
            pose = jax.block_until_ready(stages["pose"](self, prgb, pdep, ptab, points))
            t["pose"] = time.perf_counter()
            out = jax.block_until_ready(stages["choose"](self, points, *pose, scale))
            evaluated = int(np.sum(np.asarray(pose[4])))  # before choose keeps k
            t["choose"] = time.perf_counter()
            if rep:  # the first pass compiles
                prev = t0
                for k in times:
                    times[k].append(1e3 * (t[k] - prev))
                    prev = t[k]
        ms = {k: float(np.median(v)) for k, v in times.items()}
        ms["total"] = float(sum(ms.values()))
        ms["points_evaluated"] = evaluated
        return out, ms


def _map_grasps(maps, flat, quality, valid) -> GraspPeaks:
    """GR-ConvNet's own grasps at the flat pixel indices ``flat`` (n,) of its (H, W) maps, as
    ``postprocess`` reads them at its peaks (raw maps, not smoothed), with the given quality
    and validity."""
    w = maps["quality"].shape[1]
    pick = lambda m: m.reshape(-1)[flat]  # noqa: E731
    width = pick(maps["width"]) * WIDTH_SCALE
    return GraspPeaks(x=(flat % w).astype(jnp.float32), y=(flat // w).astype(jnp.float32),
                      theta=0.5 * jnp.arctan2(pick(maps["sin"]), pick(maps["cos"])),
                      width=width, height=width / 2, quality=quality, valid=valid)


def _check_images(rgb, depth):
    rgb, depth = np.asarray(rgb), np.asarray(depth)
    single = rgb.ndim == 3
    if single:
        rgb, depth = rgb[None], depth[None]
    if rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ValueError(f"rgb must be (H, W, 3) or (B, H, W, 3), got {rgb.shape} {rgb.dtype}")
    if depth.shape != rgb.shape[:3]:
        raise ValueError(f"depth must be {rgb.shape[1:3]} like the rgb (per image), got "
                         f"{depth.shape[1:] if depth.ndim == 3 else depth.shape}")
    if min(rgb.shape[1:3]) < 16:
        raise ValueError(f"image too small: {rgb.shape[1]}×{rgb.shape[2]} px (need ≥ 16)")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be float metres, got {depth.dtype} (convert integer "
                         f"millimetres with depth / 1000)")
    return rgb, depth.astype(np.float32), single


@jax.jit
def _run_batch(model: HybGrasp, rgb, depth) -> RankedGrasps:
    return jax.vmap(model.run_one)(rgb, depth)


@jax.jit
def _run_single(model: HybGrasp, rgb, depth) -> RankedGrasps:
    return model.run_one(rgb, depth)


@functools.lru_cache(maxsize=8)
def _stage_fns(shape):
    return dict(
        prepare=jax.jit(lambda rgb, depth: prepare_image(rgb, depth, shape)),
        localize=jax.jit(lambda m, rgb, depth: m.localize(rgb, depth)),
        crop=jax.jit(lambda m, rgb, depth, pts: m.crop(rgb, depth, pts)),
        pose=jax.jit(lambda m, prgb, pdep, ptab, pts: m.evaluate_points(prgb, pdep, ptab, pts)),
        choose=jax.jit(lambda m, pts, th, w, s, f, e, scale: m.choose(
            pts, th, w, s, f, e, scale), static_argnums=7),
    )
