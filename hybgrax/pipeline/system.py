"""``HybGrasp``: the system object and its stages (see ``hybgrax.pipeline``)."""

from __future__ import annotations

import dataclasses
import math
from importlib import resources
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from hybgrax.depth import REACH_TOLERANCE, level_table, object_mask_from_depth, table_plane
from hybgrax.grids import coarse_grid, exhaustive_grid
from hybgrax.grippers import GripperSpec, resolve_gripper
from hybgrax.models.gadanext import GAdaNextConfig
from hybgrax.models.grconvnet import GRConvNet, GraspPeaks
from hybgrax.models.grconvnet import config_from_params as grconvnet_config
from hybgrax.models.inference import DEFAULT_CLEARANCE, candidate_masks, coarse_to_fine
from hybgrax.observe import (TRAIN_PX_PER_M, TableWindows, crop_patch_jax,
                             crop_window_jax, obstacle_masks, prepare_image, table_from_window,
                             window_table)
from hybgrax.pipeline import cascade, rules
from hybgrax.pipeline.rules import CLEARANCE_PX, default_margin_px
from hybgrax.pipeline.checks import VARIANTS, check_fields
from hybgrax.pipeline.grasps import RankedGrasps, check_images
from hybgrax.points import grasp_points
from hybgrax.quality import CandidateBank, QParams, make_candidate_bank
from hybgrax.rl.refine import refine

__all__ = ["HybGrasp", "VARIANTS", "default_margin_px"]

@struct.dataclass
class HybGrasp:
    """The whole system for one gripper (``hybgrax.pipeline``'s docstring). Build with ``shipped`` or ``load``.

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
    margin_px: int = struct.field(pytree_node=False, default=CLEARANCE_PX)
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
    table: str = struct.field(pytree_node=False, default="local")
    table_window: int = struct.field(pytree_node=False, default=2)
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
    tighten: bool = struct.field(pytree_node=False, default=True)  # cascade.tighten
    tighten_slack: float = struct.field(pytree_node=False, default=2.0)  # cascade.tighten
    level_depth: bool = struct.field(pytree_node=False, default=True)
    snap_points: bool = struct.field(pytree_node=False, default=True)
    skip_bare: bool = struct.field(pytree_node=False, default=True)
    bare_sigmas: float = struct.field(pytree_node=False, default=3.0)  # rules.bare_table
    bare_centroid: str = struct.field(pytree_node=False, default="snap")  # points, item 6
    snap_inward: float = struct.field(pytree_node=False, default=2.0)  # points, item 4
    descend: str = struct.field(pytree_node=False, default="enclose")
    max_grasp_depth: float = struct.field(pytree_node=False, default=0.04)
    enclose_margin: float = struct.field(pytree_node=False, default=1.0)  # rules.grasp_heights
    enclose_widen: int = struct.field(pytree_node=False, default=4)  # rules.enclose_widths
    finger_height: float = struct.field(pytree_node=False, default=0.05)  # the simulator's
    pm_opening_offset: float = struct.field(pytree_node=False, default=0.0)  # cascade.pm_pose
    centroid_weight: str = struct.field(pytree_node=False, default="area")  # points, item 1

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
        from hybgrax.rl.io import load_policy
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
        options.setdefault("margin_px", default_margin_px(pol.q_params))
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
        check_fields(self)

    # ---------------------------------------------------------------- scales

    def image_scale(self, shape) -> float:
        """``hybgrax.pipeline.rules.image_scale`` with this pipeline's ``input_px_per_m``."""
        return rules.image_scale(shape, self.input_px_per_m)

    def working_shape(self, shape) -> tuple[int, int]:
        """``hybgrax.pipeline.rules.working_shape`` with this pipeline's ``input_px_per_m``."""
        return rules.working_shape(shape, self.input_px_per_m)

    def prepared_scale(self, shape) -> tuple[float, float]:
        """(rows, columns) of the prepared image per input pixel, for an input of ``shape``
        ((H, W, …)): what ``choose`` maps the grasps back with."""
        h, w = self.working_shape(shape)
        return h / shape[0], w / shape[1]

    # ---------------------------------------------------------------- stages (one image)

    def image_plane(self, depth):
        """The table's plane under a prepared image (``hybgrax.depth.table_plane``), (h, w)
        metres. ``prepare_image`` has filled every hole, so the fit skips the hole filling
        (``fill_iters=0``: the same result, 3 ms less). ``run_one`` fits it once, for
        ``localize`` and ``crop``."""
        return table_plane(depth, min_height=self.min_height, fill_iters=0)

    def localize(self, rgb, depth, plane=None) -> GraspPeaks:
        """Stage A on a prepared image: every point the pipeline may try, valid first, in the
        cascade's order (``hybgrax.points.grasp_points``, training-scale px). GR-ConvNet sees
        ``network_depth``; the mask skips the hole filling, as ``image_plane`` does.

        Args:
          rgb: (h, w, 3) float32 [0, 1]. depth: (h, w) float32 metres (``prepare_image``).
          plane: its ``image_plane``, or None to fit it here.

        Returns:
          GraspPeaks of (n,) arrays, n slots as ``grasp_points`` counts them (x, y: column /
          row of the prepared image; width: its px).
        """
        plane = self.image_plane(depth) if plane is None else plane
        maps = GRConvNet(grconvnet_config(self.grconvnet)).apply(
            self.grconvnet, rgb[None], self.network_depth(depth, plane)[None], train=False)
        maps = jax.tree.map(lambda v: v[0], maps)
        obj = object_mask_from_depth(depth, min_height=self.min_height, table_depth=plane,
                                     fill_iters=0)  # the whole-image plane
        return grasp_points(
            maps, obj, k=self.k, min_distance=self.min_distance, threshold=self.threshold,
            point_order=self.point_order, centre_tolerance=self.centre_tolerance,
            centre_window=self.centre_window,
            centroid_first=self.centroid_first and self.variant != "pm",  # PM: GR-ConvNet's own
            extra_points=self.extra_points, extra_stride=self.extra_stride,
            patch_half=self.gadanext_config.size * self.patch_scale / 2,
            snap=self.snap_points and self.variant != "pm",
            bare=rules.bare_table(self, depth, plane) if self.skip_bare else None,
            bare_centroid=self.bare_centroid, snap_inward=self.snap_inward,
            centroid_weight=(jnp.clip(plane - depth, 0.0, 1.0)
                             if self.centroid_weight == "height" else None))

    def network_depth(self, depth, plane=None):
        """The depth GR-ConvNet is given, and the depth ``crop`` cuts GAdaNext's patches and the
        observed masks from: with ``level_depth`` (default) the table's plane (fitted on the
        whole image, ``hybgrax.depth.table_plane``, or ``plane``) levelled out, as every reader
        that trains them levels it (``load_jacquard``, ``extract_patches``). Both networks
        learnt a camera looking straight down at a flat table; Jacquard's is tilted, its table
        receding 14.2 cm over the image, 4 cm across a patch. Measured (experiments/README:
        the Jacquard look, real images): with that tilt GR-ConvNet's rectangle accuracy on our
        Jacquard-look test split falls from 81.5 to 13.0 %, levelled it is 81.5 %; in physics
        under a 0–25° tilt (``eval sim --look jacquard``) the dev objects' mean SR is 94.3 /
        94.2 % levelled and 88.5 / 91.2 % not; on the real phones GAdaNext, fed a 4 cm ramp,
        closed 45–60° off the labels' angle, levelled 4–18°. A top-down camera's table levels
        to itself, up to the fit's sub-millimetre noise.

        depth: (h, w) float32 metres; plane: None or (h, w) float32 metres. Returns (h, w)
        float32 metres.
        """
        if not self.level_depth:
            return depth
        return level_table(depth, plane, min_height=self.min_height)

    def crop(self, rgb, depth, points: GraspPeaks, plane=None):
        """Patches at the n points (GraspPeaks of (n,)) of the prepared image (rgb (h, w, 3)
        float32 [0, 1], depth (h, w) metres, levelled here by ``network_depth`` with ``plane``,
        its ``image_plane``, fitted when None): rgb (n, S, S, 3) float32, depth (n, S, S), and
        the table under them. ``table="local"`` (default): ``TableWindows``, depth windows
        ``table_window`` (2) patch sides wide, on which ``observe`` fits the table's plane and
        noise (``local_table``) only at the points the cascade evaluates (all 22 slots up
        front took 50 ms, ``experiments/bench_pipeline.py``); ``"image"``: the whole image's
        plane, (n, S, S); ``"patch"``: None, each patch fits its own. A bowl that fills its
        patch puts the patch's plane on its floor, which then reads as free for the fingers;
        a real table is not one plane to within the noise. Measured (``python
        experiments/tune_pipeline_dev.py --trials 60 --set local:table=local``, dev objects):
        household-dev mean SR 88.7 % with 16 collisions, all on bowls, at ``"patch"`` → 94.0 %
        with none at ``"local"``; random-val 93.2 % both. On the 8 real samples (2f, stereo; a
        development check) ``"image"`` moved 2 of 8 grasps off the object, ``"local"`` none."""
        size, s = self.gadanext_config.size, self.patch_scale
        plane = self.image_plane(depth) if plane is None else plane
        depth = self.network_depth(depth, plane)  # GAdaNext, like GR-ConvNet, learnt level
        cut = jax.vmap(lambda im, x, y: crop_patch_jax(im, x, y, s, size), in_axes=(None, 0, 0))
        prgb, pdep = cut(rgb, points.x, points.y), cut(depth, points.x, points.y)
        table = None
        if self.table == "image":
            table = cut(table_plane(depth, min_height=self.min_height), points.x, points.y)
        elif self.table == "local":  # windows only: the planes are fitted in ``observe``
            f = self.table_window * size
            table = TableWindows(jax.vmap(lambda x, y: crop_window_jax(depth, x, y, s, f))(
                points.x, points.y))
        return prgb, pdep, table

    def local_table(self, depth, x, y):
        """``hybgrax.observe.window_table`` at (x, y) with this pipeline's fields: the table's
        plane under the patch, (S, S), and its noise σ, (). depth: (h, w) float32 metres, the
        prepared image's; x, y: () column / row in its px."""
        return window_table(depth, x, y, self.patch_scale, self.gadanext_config.size,
                            self.table_window, band=self._plane_band,
                            min_height=self.min_height)

    @property
    def _plane_band(self) -> float:
        """The window plane fit's ``min_height``: ``reach_mask``'s own ± 2 mm band (4 mm) for
        the reach mask (the labeller's ± 5 mm takes in a bowl's 5 mm floor), else the
        labeller's ``min_height``."""
        return 2 * REACH_TOLERANCE if self.obstacles == "reach" else self.min_height

    def observe(self, pdep, table=None):
        """Observed obstacle masks of depth patches (``hybgrax.observe.obstacle_masks`` with
        this pipeline's fields): (n, S, S) metres → (n, S, S) bool. ``table``: as ``crop``
        returns it; ``TableWindows`` are fitted here, so only at the points evaluated."""
        if isinstance(table, TableWindows):
            table = jax.vmap(lambda w: table_from_window(
                w, pdep.shape[-1], band=self._plane_band, min_height=self.min_height))(
                table.windows)
        return obstacle_masks(pdep, table, obstacles=self.obstacles, min_height=self.min_height,
                              grasp_depth=self.grasp_depth, tip_clearance=self.tip_clearance,
                              margin_px=self.margin_px)

    def adapt(self, prgb, pdep):
        """Stage B: GAdaNext coarse-to-fine on n patches (prgb (n, S, S, 3) float32 [0, 1],
        pdep (n, S, S) metres) → theta0 (n,) radians, w0 (n,) patch px, score (n,) sigmoid."""
        out = coarse_to_fine(self.gadanext, prgb, pdep, self.spec, *self.coarse,
                             config=self.gadanext_config, n_centres=self.n_centres,
                             clearance=self.clearance)
        return out.theta, out.width, out.score

    def refine(self, masks, theta0, w0):
        """Stage C: the DRLR policy from (theta0, w0) on the observed masks.

        Args:
          masks: (n, S, S) bool observed masks. theta0: (n,) radians. w0: (n,) patch px.

        Returns:
          theta (n,) radians, width (n,) patch px, q (n,) float32, feasible (n,) bool: the best
          pose visited (by Q on ``masks``).
        """
        res = refine(self.policy, masks, self.spec, theta0, w0, network=self.network,
                     q_params=self.q_params, dtheta=self.dtheta, dw=self.dw, steps=self.steps)
        return res.theta, res.width, res.q, res.feasible

    def poses(self, prgb, pdep, masks, points: GraspPeaks, index):
        """(θ, w, score) of this variant at n points (``hybgrax.pipeline.cascade.poses``).

        Args:
          prgb: (n, S, S, 3) float32 [0, 1]. pdep: (n, S, S) metres. masks: (n, S, S) bool
            observed masks. points: GraspPeaks of (n,). index: (n,) int32, each point's rank.

        Returns:
          theta (n,) radians, width (n,) patch px, score (n,).
        """
        return cascade.poses(self, prgb, pdep, masks, points, index)

    def evaluate_points(self, prgb, pdep, ptable, points: GraspPeaks):
        """Poses at the n points → theta, width, score, feasible, evaluated, each (n,)
        (``hybgrax.pipeline.cascade.evaluate_points``); inputs as ``crop`` returns them."""
        return cascade.evaluate_points(self, prgb, pdep, ptable, points)

    def grasp_heights(self, depth, plane, points: GraspPeaks, theta=None, width=None):
        """How deep each grasp goes (``RankedGrasps.height``, ``tip_depth``):
        ``hybgrax.pipeline.rules.grasp_heights`` with this pipeline's fields."""
        return rules.grasp_heights(self, depth, plane, points, theta, width)

    def ranking(self, points: GraspPeaks, feasible, evaluated):
        """(n,) int32: the candidates' order, best first (``choose``; the ``hybgrax.pipeline``
        docstring, step 6): valid, then feasible, then ``localize``'s order."""
        fits = (feasible & evaluated) if self.variant != "pm" else jnp.zeros_like(feasible)
        key = 2 * points.valid.astype(jnp.int32) + fits.astype(jnp.int32)
        return jnp.argsort(-key, stable=True)  # points arrive in localize's order

    def choose(self, points: GraspPeaks, theta, width, score, feasible, evaluated,
               scale, heights=None) -> RankedGrasps:
        """Rank the candidates (the ``hybgrax.pipeline`` docstring, step 6) and map them to
        input pixels; ``scale`` = (rows, columns) of the prepared image per input pixel.

        Args:
          points: GraspPeaks of (n,), prepared-image px. theta: (n,) radians. width: (n,)
            patch px. score: (n,). feasible, evaluated: (n,) bool (``evaluate_points``).
          scale: (float, float). heights: (height, tip_depth) of ``grasp_heights``, or None
            (NaN: not asked for).

        Returns:
          RankedGrasps of (k,) arrays, best first.
        """
        valid = points.valid
        order = self.ranking(points, feasible, evaluated)
        sy, sx = scale
        px = width * self.patch_scale / sx
        # pixel centres, as the resize (``prepare_image``) maps them: u_in = (u + ½) / s − ½
        if heights is None:
            heights = (jnp.full_like(width, jnp.nan), jnp.full_like(width, jnp.nan))
        g = RankedGrasps(x=(points.x + 0.5) / sx - 0.5, y=(points.y + 0.5) / sy - 0.5,
                         theta=jnp.mod(theta, 2 * jnp.pi), width=px, width_px=width,
                         quality=points.quality, score=score, feasible=feasible & evaluated,
                         valid=valid, evaluated=evaluated, height=heights[0],
                         tip_depth=heights[1])
        return jax.tree.map(lambda v: v[order][:self.k], g)  # the k best of k + extra_points

    def run_one(self, rgb, depth) -> RankedGrasps:
        """The whole pipeline on one input image (traceable; ``__call__`` jits it, and for a
        batch vmaps its ``_front`` and maps its ``_back``: ``_run_batch``):
        rgb (H, W, 3) uint8 or float [0, 1], depth (H, W) float32 metres → RankedGrasps of
        (k,)."""
        return self._back(self.prepared_scale(rgb.shape), *self._front(rgb, depth))

    def _front(self, rgb, depth):
        """``run_one``'s straight-line part: prepare, localize, crop (no branches)."""
        rgb_t, depth_t = prepare_image(rgb, depth, self.working_shape(rgb.shape))
        plane = self.image_plane(depth_t)
        points = self.localize(rgb_t, depth_t, plane)
        return (depth_t, plane, points, *self.crop(rgb_t, depth_t, points, plane))

    def _back(self, scale, depth_t, plane, points, prgb, pdep, ptable):
        """``run_one``'s branching part: the cascade, the ranking and the heights."""
        pose = self.evaluate_points(prgb, pdep, ptable, points)
        return self.choose_top(depth_t, plane, points, pose, scale)

    def choose_top(self, depth, plane, points: GraspPeaks, pose, scale) -> RankedGrasps:
        """``choose`` on the ``k`` best candidates only, with their ``grasp_heights``: the
        heights of all ``(centroid_first + k)·2 + extra_points`` slots cost 9.5 ms, of the
        k = 5 best 2.8 ms (3f-v1, the sample scene). ``pose``: ``evaluate_points``' five
        (n,) outputs."""
        top = self.ranking(points, *pose[3:5])[:self.k]
        points = jax.tree.map(lambda v: v[top], points)
        pose = tuple(v[top] for v in pose)
        if self.enclose_widen and self.descend == "enclose" and self.variant != "pm":
            pose = (pose[0], rules.enclose_widths(self, depth, plane, points, *pose[:2]),
                    *pose[2:])
        return self.choose(points, *pose, scale,
                           self.grasp_heights(depth, plane, points, *pose[:2]))

    # ---------------------------------------------------------------- entry points

    def __call__(self, rgb, depth) -> RankedGrasps:
        """Ranked grasps for one image ((H, W, 3) uint8 or float [0, 1], (H, W) metres) or a
        batch ((B, H, W, 3), (B, H, W)): RankedGrasps of (k,) or (B, k) arrays.

        Raises:
          ValueError: for mismatched or malformed shapes, or an image smaller than 16 px.
        """
        rgb, depth, single = check_images(rgb, depth)
        self.working_shape(rgb.shape[1:])  # its range check, before anything is traced
        if single:  # unbatched: the cascade's and the restart's branches stay branches (under
            return _run_single(self, rgb[0], depth[0])  # vmap a cond computes both sides)
        return _run_batch(self, rgb, depth)

    def timed(self, rgb, depth, repeats: int = 1) -> tuple[RankedGrasps, dict]:
        """One image ((H, W, 3) rgb, (H, W) depth metres) through the stages one at a time,
        each jitted and timed: (RankedGrasps of (k,), {stage: median ms}); see
        ``hybgrax.pipeline.timing.timed``."""
        from hybgrax.pipeline.timing import timed

        return timed(self, rgb, depth, repeats)


@jax.jit
def _run_batch(model: HybGrasp, rgb, depth) -> RankedGrasps:
    """A batch: the straight-line front (GR-ConvNet, the points, the patches) vmapped, the
    cascade's back one image at a time (``lax.map``). Under ``vmap`` its ``while_loop`` runs
    until every image's cascade stops, and each ``cond`` computes both branches. Measured by
    ``experiments/bench_pipeline.py`` (batch 8, 3f-v1, ms per image): all of ``run_one``
    vmapped 53.0 against batch 1's 36.7; this path 35.4 against all vmapped 55.9, batch 1
    32.6, in one run."""
    scale = model.prepared_scale(rgb.shape[1:])
    front = jax.vmap(model._front)(rgb, depth)
    return jax.lax.map(lambda f: model._back(scale, *f), front)


@jax.jit
def _run_single(model: HybGrasp, rgb, depth) -> RankedGrasps:
    return model.run_one(rgb, depth)
