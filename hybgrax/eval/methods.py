"""Grasp-proposing methods for the physics trials, behind one small interface; the oracles.

The methods a user compares are the pipeline's, from the RGB-D image alone (``hybgrasp``,
``gadanext``, ``drlr``, ``rule``, ``pm``: ``hybgrax.eval.rgbd``, found by ``get_method``). This
module holds the interface and the **oracles**, which see what a robot would not: the rendered
segmentation (the true object mask) and its centroid. They are named as such: ``rule-oracle``,
``pm-oracle``, ``gadanext-oracle`` (and ``gadanext-cN``, ``gadanext-argmax``,
``gadanext-random``, ``rule-label``, ``pm-antipodal``, all at the true mask's centroid or at a
label verified in physics), and describe below under their former names.

A method is any object with

* ``name: str``;
* ``extra_grippers(spec) -> tuple[GripperSpec, ...]``: grippers besides ``spec`` that it needs
  in the scene (e.g. the parallel gripper that verifies PM's labels);
* ``propose(obs, spec, verify) -> Proposal``: given the scene's ``Observation`` and the gripper
  to plan for, return a world grasp. ``verify(spec, grasp) -> TrialResult`` runs a physics trial
  on the same settled scene (the scene is restored before every trial, so verification never
  disturbs the graded trial).

Methods must be picklable (they are sent to worker processes); build JAX state lazily.
``register_method(name, factory)`` adds one to ``get_method`` (the pipeline adds HybGrasp and its
ablations this way); ``factory(**options)`` returns the method.

Built in:

* ``rule`` — the paper's rule-based baseline: the exhaustive (1°, 20 px) grid scored with Q on
  the object mask of a 64×64 patch around the grasp point (``make_candidate_bank`` once per
  gripper, ``score_bank`` per patch); the best feasible candidate (or, when none is feasible, the
  best by Q). Grasp point: the target object's mask centroid (default: ``rule`` and ``pm`` then
  differ only in (θ, w)), or with ``point="label"`` (method ``rule-label``) the centre of the
  scene's best physics-verified parallel label (``verified_parallel_label``; the centroid when
  none verifies). The mask is the
  rendered segmentation of the objects (``mask_source="seg"``; ``"depth"`` uses heights > 5 mm),
  dilated by ``margin_px = 2`` pixels: Q prefers the smallest feasible width, so its choice puts
  the fingers right at the mask's edge, and pixel quantisation (up to a pixel on the object's
  edge and one on the finger's) then makes 57–67 % of undilated choices collide in 3D
  (random-test, 2f / 3f-v2 / 4f-v2); 1 px: 7 %, 2 px: 0 %.
* ``pm`` — the parallel-model baseline: parallel-gripper labels for the scene are the rule-based
  ``2f`` candidates at the same grasp point, in Q order; the first of the best ``verify_top``
  (default 3) that succeeds in a physics trial with the ``2f`` gripper is the physics-verified
  label (the best by Q when none succeeds; same mask dilation). It is applied to the gripper
  under test with its angle and opening unchanged (the width clipped to the gripper's range).
  Later, GR-ConvNet's rectangle will take the labels' place.
* ``gadanext`` — GAdaNext alone (paper Table I's "Only GAdaNext", in physics): the trained model
  (the shipped checkpoint unless ``checkpoint=`` names a workdir) picks (θ, w) coarse-to-fine
  from the RGB-D patch around the target's mask centroid (the same point as ``rule``),
  ``predict_pose`` with ``clearance`` (default ``DEFAULT_CLEARANCE``, 5, chosen with these
  trials on random-val); ``gadanext-cN`` (N = 0…8) sets it by name
  (``gadanext-c0`` = ``gadanext-argmax``: the paper's argmax). No mask and no dilation: the
  network sees the image. ``gadanext-random`` is the control: the same network with random
  weights (``random_weights=True``, the seed-0 initialisation ``experiments/eval_models.py
  --untrained`` uses), the default clearance. ``height="enclose"``: the fingers go as deep as
  the pipeline's enclosing rule sends them (``hybgrax.pipeline.rules.grasp_heights``; an
  enclosing pose, every open finger over bare table, down to the table, at most 4 cm below
  the top), instead of the trial's 3 cm (``"trial"``, the default).
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple, Protocol

import cv2
import numpy as np

from hybgrax.grippers import GripperSpec, get_gripper
from hybgrax.sim.camera import crop_world_patch
from hybgrax.sim.trials import Grasp, Observation, TrialResult

__all__ = ["Method", "Proposal", "RuleBased", "ParallelModel", "AntipodalParallelModel",
           "GAdaNextMethod", "get_method", "register_method", "METHODS", "patch_at",
           "verified_parallel_label"]

PATCH = 64


class Proposal(NamedTuple):
    """A method's answer: the world grasp and free-form info (JSON-able scalars); ``abstain``:
    the method finds no grasp it expects to be collision-free and declines to execute
    ``grasp`` (its best guess, which the runner still tries, for the record only); ``z``: the
    fingertip height above the table the method planned the grasp for, metres (the
    pipeline's ``RankedGrasps.height``), or None for the trial's own rule
    (``hybgrax.sim.trials``, which is the same rule)."""

    grasp: Grasp
    info: dict
    abstain: bool = False
    z: float | None = None


Verify = Callable[[GripperSpec, Grasp], TrialResult]


class Method(Protocol):
    """What the trial runner needs of a grasp-proposing method (see the module docstring).

    ``name`` identifies it in reports. Methods must be picklable (sent to worker processes).
    """

    name: str

    def extra_grippers(self, spec: GripperSpec) -> tuple:
        """Grippers besides ``spec`` that ``propose`` verifies with (loaded into the scene);
        ``()`` when it needs none."""
        ...

    def propose(self, obs: Observation, spec: GripperSpec, verify: Verify) -> Proposal:
        """A grasp for the target object of one settled scene.

        Args:
          obs: the scene's ``Observation``: ``obs.frame`` (an ``RGBD`` of (S, S) images, S =
            ``obs.camera.size``: rgb (S, S, 3) uint8, depth and height (S, S) float32 metres,
            seg (S, S) int32 body ids), ``obs.camera``, ``obs.object_ids`` and ``obs.target``.
          spec: the gripper to plan for (sizes in patch px, ``spec.px_per_m`` px per metre).
          verify: ``verify(gripper, grasp) -> TrialResult``, a physics trial on the same scene
            (restored before every trial) with ``spec`` or one of ``extra_grippers(spec)``.

        Returns:
          A ``Proposal``: ``grasp`` a world ``Grasp`` (x, y metres, theta radians yaw, width
          metres opening), ``info`` a dict of JSON-able scalars, ``abstain`` True when the
          method expects no collision-free grasp.
        """
        ...


def patch_at(obs: Observation, x: float, y: float, spec: GripperSpec, source: str = "seg",
             size: int = PATCH, margin_px: int = 0) -> np.ndarray:
    """(size, size) bool object mask around world (x, y) at the gripper's patch scale,
    dilated by ``margin_px`` pixels (a (2m+1)² square)."""
    patch = crop_world_patch(obs.object_mask(source), obs.camera, x, y, float(spec.px_per_m),
                             size)
    if margin_px > 0:
        k = np.ones((2 * margin_px + 1,) * 2, np.uint8)
        patch = cv2.dilate(patch.astype(np.uint8), k).astype(bool)
    return patch


class _Scorer:
    """Exhaustive-grid Q scorer, one candidate bank per gripper (built lazily, not pickled)."""

    def __init__(self):
        self._banks = {}

    def __getstate__(self):
        return {}

    def __setstate__(self, state):
        self._banks = {}

    def rank(self, patch: np.ndarray, spec: GripperSpec):
        """Candidates best first: thetas (K,) rad, widths (K,) px, q (K,), feasible (K,)."""
        import jax

        from hybgrax.grids import exhaustive_grid
        from hybgrax.quality import make_candidate_bank, score_bank

        key = spec.name
        if key not in self._banks:
            grid = exhaustive_grid(spec)
            bank = make_candidate_bank(spec, grid, PATCH)
            self._banks[key] = (bank, jax.jit(score_bank))
        bank, score = self._banks[key]
        terms = score(patch, bank)
        q = np.asarray(terms.q).reshape(-1)
        feas = np.asarray(terms.feasible).reshape(-1)
        order = np.lexsort((np.arange(q.size), -q, ~feas))
        return (np.asarray(bank.thetas)[order], np.asarray(bank.widths)[order], q[order],
                feas[order])


class RuleBased:
    """Exhaustive Q on the rendered object mask (see module docstring)."""

    name = "rule"

    def __init__(self, mask_source: str = "seg", margin_px: int = 2, point: str = "centroid"):
        if point not in ("centroid", "label"):
            raise ValueError(f"point must be 'centroid' or 'label', got {point!r}")
        self.mask_source = mask_source
        self.margin_px = int(margin_px)
        self.point = point
        self.name = "rule-oracle" if point == "centroid" else "rule-label"
        self._scorer = _Scorer()

    def extra_grippers(self, spec):
        """``()`` at the centroid; with ``point="label"`` the 2 cm-jaw labelling gripper."""
        if self.point == "centroid":
            return ()
        from hybgrax.data.synth import jaw_gripper
        return (jaw_gripper(0.02, float(spec.px_per_m)),)

    def propose(self, obs, spec, verify):
        """The best exhaustive-grid candidate by Q on the dilated mask, at the grasp point."""
        x, y = obs.target_centroid()
        if self.point == "label":
            g, verified, _ = verified_parallel_label(obs, verify, px_per_m=float(spec.px_per_m))
            if g is not None and verified:
                x, y = g.x, g.y
        patch = patch_at(obs, x, y, spec, self.mask_source, margin_px=self.margin_px)
        th, w, q, feas = self._scorer.rank(patch, spec)
        ppm = float(spec.px_per_m)
        info = dict(theta_deg=float(np.degrees(th[0])), width_px=float(w[0]), q=float(q[0]),
                    feasible=bool(feas[0]))
        return Proposal(Grasp(x, y, float(th[0]), float(w[0]) / ppm), info)


class ParallelModel:
    """A physics-verified parallel-gripper grasp applied unchanged (see module docstring)."""

    name = "pm-oracle"

    def __init__(self, parallel: str = "2f", verify_top: int = 3, mask_source: str = "seg",
                 margin_px: int = 2):
        self.margin_px = int(margin_px)
        self.parallel = parallel
        self.verify_top = int(verify_top)
        self.mask_source = mask_source
        self._scorer = _Scorer()

    def extra_grippers(self, spec):
        """The parallel gripper that verifies the labels, unless ``spec`` is it."""
        return () if spec.name == self.parallel else (get_gripper(self.parallel),)

    def propose(self, obs, spec, verify):
        """The first physics-verified parallel label at the target's centroid, unchanged."""
        par = get_gripper(self.parallel)
        x, y = obs.target_centroid()
        patch = patch_at(obs, x, y, par, self.mask_source, margin_px=self.margin_px)
        th, w, q, feas = self._scorer.rank(patch, par)
        ppm = float(par.px_per_m)
        chosen, verified = 0, False
        for k in range(min(self.verify_top, th.size)):
            if not feas[k] and k > 0:
                break
            if verify(par, Grasp(x, y, float(th[k]), float(w[k]) / ppm)).success:
                chosen, verified = k, True
                break
        info = dict(theta_deg=float(np.degrees(th[chosen])), width_px=float(w[chosen]),
                    verified=verified, label_rank=chosen)
        return Proposal(Grasp(x, y, float(th[chosen]), float(w[chosen]) / ppm), info)


def verified_parallel_label(obs: Observation, verify: Verify, *, px_per_m: float = 500.0,
                            candidates: int = 24, verify_top: int = 8, jaw: float = 0.02):
    """The scene's best physics-verified parallel label, Jacquard-style.

    Antipodal candidates of the target's mask (``hybgrax.data.synth.antipodal_candidates``,
    seeded from the mask so the result is deterministic for a scene), nearest to the mask
    centroid first, each tried with the ``jaw``-metre parallel gripper until one succeeds.

    Args:
      obs: the scene (its target's mask is ``obs.frame.seg == obs.target``, (S, S) bool).
      verify: the scene's trial function. px_per_m: the labelling gripper's px per metre.
      candidates: antipodal candidates drawn. verify_top: at most this many tried.
      jaw: the parallel gripper's jaw size, metres.

    Returns:
      (grasp, verified, n_candidates): the first verified world ``Grasp`` (x, y metres, theta
      radians, width metres: opening = chord + 2 cm), or the nearest candidate with
      ``verified=False``, or ``(None, False, 0)`` when there is no candidate.
    """
    import zlib

    from hybgrax.data.synth import antipodal_candidates, jaw_gripper

    par = jaw_gripper(jaw, px_per_m)
    cam = obs.camera
    mask = obs.frame.seg == obs.target
    rng = np.random.default_rng(zlib.crc32(np.packbits(mask).tobytes()))
    cands = antipodal_candidates(mask, candidates, rng, max_chord_px=0.10 * cam.px_per_m)
    if len(cands) == 0:
        return None, False, 0
    col0, row0 = cam.world_to_pixel(*obs.target_centroid())
    order = np.argsort(np.hypot(cands[:, 0] - col0, cands[:, 1] - row0), kind="stable")
    grasps = []
    for k in order:
        col, row, th, chord = cands[k]
        x, y = cam.pixel_to_world(col, row)
        grasps.append(Grasp(float(x), float(y), float(th), chord / cam.px_per_m + 0.02))
    for g in grasps[:verify_top]:
        if verify(par, g).success:
            return g, True, len(cands)
    return grasps[0], False, len(cands)


class AntipodalParallelModel:
    """PM with Jacquard-style labels: antipodal candidates verified by a parallel-jaw trial.

    The candidates are ``hybgrax.data.synth.antipodal_candidates`` of the target's mask (the
    labels our synthetic Jacquard data carry: opening = chord + 2 cm), tried nearest to the mask
    centroid first with the 2 cm-jaw gripper of the data generator; the first success (or the
    nearest candidate when none succeeds within ``verify_top``) is applied to the gripper under
    test unchanged: its centre, angle and opening. The candidates' random draws are seeded from
    the mask itself, so the method is deterministic for a scene.
    """

    name = "pm-antipodal"

    def __init__(self, candidates: int = 24, verify_top: int = 8, jaw: float = 0.02):
        self.candidates, self.verify_top, self.jaw = int(candidates), int(verify_top), jaw

    def extra_grippers(self, spec):
        """The ``jaw``-metre parallel gripper that verifies the candidates."""
        from hybgrax.data.synth import jaw_gripper
        return (jaw_gripper(self.jaw, float(spec.px_per_m)),)

    def propose(self, obs, spec, verify):
        """The verified antipodal label (``verified_parallel_label``), unchanged."""
        g, verified, n = verified_parallel_label(obs, verify, px_per_m=float(spec.px_per_m),
                                                 candidates=self.candidates,
                                                 verify_top=self.verify_top, jaw=self.jaw)
        if g is None:
            x0, y0 = obs.target_centroid()
            g = Grasp(x0, y0, 0.0, float(spec.width_max) / float(spec.px_per_m))
        return Proposal(g, dict(verified=verified, candidates=n,
                                theta_deg=float(np.degrees(g.theta)), width_m=float(g.width)))


class GAdaNextMethod:
    """GAdaNext's coarse-to-fine pose at the target's centroid (see module docstring)."""

    def __init__(self, checkpoint: str | None = None, clearance: int | None = None,
                 random_weights: bool = False, height: str = "trial"):
        from hybgrax.models.inference import DEFAULT_CLEARANCE

        if height not in ("trial", "enclose"):
            raise ValueError(f"height must be 'trial' or 'enclose', got {height!r}")
        self.checkpoint = checkpoint
        self.clearance = DEFAULT_CLEARANCE if clearance is None else int(clearance)
        self.random_weights = bool(random_weights)
        self.height = height
        self.name = ("gadanext-oracle" if clearance is None else f"gadanext-c{self.clearance}") + (
            "-random" if random_weights else "") + ("-enclose" if height == "enclose" else "")
        self._model = None

    def __getstate__(self):
        return dict(self.__dict__, _model=None)  # workers load the model themselves

    def extra_grippers(self, spec):
        """``()``: GAdaNext verifies nothing."""
        return ()

    def _load(self):
        if self._model is None:
            from importlib import resources

            from hybgrax.train.gadanext import load_gadanext
            path = self.checkpoint or str(resources.files("hybgrax") / "checkpoints" / "gadanext")
            config, params = load_gadanext(path)
            if self.random_weights:
                from hybgrax.models.gadanext import random_params
                params = random_params(config)
            self._model = (config, params)
        return self._model

    def propose(self, obs, spec, verify):
        """GAdaNext's coarse-to-fine (θ, w) on the RGB-D patch at the target's centroid."""
        from hybgrax.data.patches import level_image
        from hybgrax.models.inference import predict_pose

        config, params = self._load()
        x, y = obs.target_centroid()
        ppm, f = float(spec.px_per_m), obs.frame
        rgb = crop_world_patch(f.rgb, obs.camera, x, y, ppm, config.size, nearest=False)
        level = level_image(f.depth)  # as the pipeline's crop (a tilted look's table)
        depth = crop_world_patch(level, obs.camera, x, y, ppm, config.size, nearest=False,
                                 fill=float(np.max(level)))  # off-image: the table's depth
        pose = predict_pose(params, rgb, depth.astype(np.float32), spec, config=config,
                            clearance=self.clearance)
        th, w = float(pose.theta), float(pose.width)
        info = dict(theta_deg=float(np.degrees(th)), width_px=w, score=float(pose.score))
        z = None
        if self.height == "enclose":
            z = _enclosing_height(obs, spec, x, y, th, w, config.size)
            info["z"] = z
        return Proposal(Grasp(x, y, th, w / ppm), info, z=z)


def _enclosing_height(obs, spec, x, y, theta, width, size):
    """The pipeline's enclosing rule (``hybgrax.pipeline.rules.grasp_heights``, with its
    ``max_grasp_depth``, ``tip_clearance`` and ``enclose_margin`` defaults) on the frame's
    rendered heights at world (x, y): ``max(h − max_depth, tip)`` when every open finger
    (dilated ``enclose_margin`` px) is over bare table (< ``tip`` high; rendered heights have
    no noise, so the pipeline's 3σ term is 0), else None (the trial's own 3 cm rule). The
    pipeline's widening of such grasps (``rules.enclose_widths``) is not mirrored: an
    oracle's opening is its own."""
    import dataclasses

    from hybgrax.pipeline import HybGrasp
    from hybgrax.render import render_fingers

    defaults = {f.name: f.default for f in dataclasses.fields(HybGrasp)}
    max_depth, tip = defaults["max_grasp_depth"], defaults["tip_clearance"]
    margin = float(defaults["enclose_margin"])
    ppm, f, cam = float(spec.px_per_m), obs.frame, obs.camera
    heights = crop_world_patch(f.height, cam, x, y, ppm, size, nearest=True, fill=0.0)
    fingers = np.asarray(render_fingers(spec, theta, width, size, margin))
    if heights[fingers].max() >= tip:
        return None
    col, row = cam.world_to_pixel(x, y)
    r, c = int(round(float(row))), int(round(float(col)))
    h = float(f.height[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2].max())
    return max(h - max_depth, tip)


METHODS: dict[str, Callable[..., Method]] = {
    "rule-oracle": RuleBased, "pm-oracle": ParallelModel, "pm-antipodal": AntipodalParallelModel,
    "rule-label": lambda **kw: RuleBased(point="label", **kw),
    "gadanext-oracle": GAdaNextMethod,
    "gadanext-argmax": functools.partial(GAdaNextMethod, clearance=0),
    **{f"gadanext-c{c}": functools.partial(GAdaNextMethod, clearance=c) for c in range(9)},
    "gadanext-random": functools.partial(GAdaNextMethod, random_weights=True),
}


def register_method(name: str, factory: Callable[..., Method]) -> None:
    """Make ``get_method(name)`` return ``factory(**options)``."""
    METHODS[name] = factory


def get_method(name: str, **options) -> Method:
    """A method by name: the pipeline's (``hybgrasp``, ``gadanext``, ``drlr``, ``rule``,
    ``pm``: RGB-D only, ``hybgrax.eval.rgbd``), an oracle of this module or a registered one."""
    if name not in METHODS:
        from hybgrax.eval.rgbd import PIPELINE_METHODS
        for k, v in PIPELINE_METHODS.items():
            METHODS.setdefault(k, v)
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(sorted(METHODS))}")
    return METHODS[name](**options)
