"""Physics methods that see only the rendered RGB-D image: the pipeline and its variants.

``PipelineMethod(variant)`` runs ``hybgrax.pipeline.HybGrasp`` (the shipped checkpoints) on the
trial's top-down RGB and depth — no segmentation, no centroid — takes its best-ranked grasp
and maps it to the world with the camera: the image point back-projected to the table plane
(the simulator's camera is practically orthographic, ``hybgrax.sim.camera``), the image angle as
the world yaw, the opening ``width_px / spec.px_per_m`` metres, and the fingertips lowered to
the height the pipeline planned (``RankedGrasps.height``; the trial's own rule reads the same
3 × 3 pixels of its untilted heights: the same height to within 2 µm, plain or tilted, on 20
household-dev scenes). The camera's ``px_per_m`` is
given to the pipeline, so GR-ConvNet sees the image at its training scale. ``grconvnet=WORKDIR``
puts a GR-ConvNet training workdir (``hybgrax train grconvnet --workdir``) in place of the
shipped one, to judge a candidate checkpoint in physics before it ships; its files' digest
enters ``config()``, so a cached run is never reused for another checkpoint.

Registered as ``hybgrasp``, ``gadanext``, ``drlr``, ``rule`` and ``pm`` (the pipeline's
variants; all at GR-ConvNet's points, so that they differ only in θ and w). GR-ConvNet's
threshold is 0 here, so a trial always gets a grasp where the quality map has any peak; when
it has none (a flat map) the method's guess is the image centre at full opening
(``info["no_grasp"]``).

**Abstaining** (``abstain=True``, the default): when the pipeline's best grasp is not feasible
on its own observed mask (no evaluated point has a collision-free pose), or there is no grasp
at all, the method declines (``Proposal.abstain``; the runner counts a failure ``abstained``
and still tries the guess for the record, ``hybgrax.eval.runner``). A robot that knows its
gripper fits nowhere should not drive it into the object: on the household test objects the
four-finger ``4f-v2`` meets boxes and lying cans longer than its widest opening, where every
pose collides. PM never abstains on feasibility: it is the baseline that knows nothing of the
gripper, so it executes GR-ConvNet's rectangle as it is. ``abstain=False`` executes every
guess (what ``EvalReport.executed`` reports anyway).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from hybgrax.cache import tree_digest
from hybgrax.eval.methods import Proposal
from hybgrax.sim.trials import Grasp

__all__ = ["PipelineMethod", "PIPELINE_METHODS"]


class PipelineMethod:
    """A ``hybgrax.pipeline`` variant as a physics method (module docstring)."""

    DEFAULTS = {"threshold": 0.0}  # a trial always gets a grasp where the map has a peak

    def __init__(self, variant: str = "hybgrasp", k: int = 5, abstain: bool = True,
                 grconvnet: str | None = None, **options):
        from hybgrax.pipeline import VARIANTS

        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
        if grconvnet is not None and not os.path.isdir(grconvnet):
            raise ValueError(f"grconvnet must be a GR-ConvNet workdir, got {grconvnet!r}")
        self.name = variant
        self.variant, self.k, self.options = variant, int(k), dict(options)
        self.abstain = bool(abstain)
        self.grconvnet = grconvnet  # a workdir to use instead of the shipped GR-ConvNet
        self._models: dict = {}

    def __getstate__(self):
        return dict(self.__dict__, _models={})  # workers build their own models

    def extra_grippers(self, spec):
        """``()``: the pipeline verifies nothing in physics."""
        return ()

    def config(self) -> dict:
        """Every static setting of the pipeline this method builds (its defaults overlaid
        with the options): what a cached result depends on besides the checkpoints."""
        from hybgrax.pipeline import HybGrasp

        skip = {"spec", "grconvnet", "gadanext", "policy", "coarse", "bank", "q_params",
                "gadanext_config", "network", "patch_scale"}
        d = {f.name: f.default for f in dataclasses.fields(HybGrasp) if f.name not in skip}
        d.update(self.DEFAULTS, variant=self.variant, k=self.k, **self.options)
        d["abstain"] = self.abstain
        if self.grconvnet is not None:  # its files' digest: a retrained one is a new run
            d["grconvnet"] = tree_digest(self.grconvnet)[:16]
        return d

    def model(self, spec, px_per_m: float):
        """The pipeline for ``spec`` and a camera scale (built once, then cached)."""
        from hybgrax.pipeline import HybGrasp

        key = (spec.name, float(px_per_m))
        if key not in self._models:
            opts = dict(self.DEFAULTS, **self.options)
            model = HybGrasp.shipped(spec, self.variant, k=self.k,
                                     input_px_per_m=float(px_per_m), **opts)
            if self.grconvnet is not None:
                from hybgrax.train.grconvnet import load_grconvnet
                model = model.configured(grconvnet=load_grconvnet(self.grconvnet)[1])
            self._models[key] = model
        return self._models[key]

    def propose(self, obs, spec, verify):
        """The variant's best-ranked grasp on the frame's RGB-D, mapped to the world."""
        cam, f = obs.camera, obs.frame
        g = self.model(spec, cam.px_per_m)(f.rgb, f.depth)
        g = {k: np.asarray(v) for k, v in vars(g).items()}
        if not g["valid"][0]:
            x, y = cam.pixel_to_world((cam.size - 1) / 2, (cam.size - 1) / 2)
            w = float(spec.width_max)
            return Proposal(Grasp(float(x), float(y), 0.0, w / float(spec.px_per_m)),
                            dict(no_grasp=True), abstain=self.abstain)
        x, y = cam.pixel_to_world(float(g["x"][0]), float(g["y"][0]))
        th, w = float(g["theta"][0]), float(g["width_px"][0])
        info = dict(col=float(g["x"][0]), row=float(g["y"][0]),
                    theta_deg=float(np.degrees(th)), width_px=w,
                    quality=float(g["quality"][0]), score=float(g["score"][0]),
                    feasible=bool(g["feasible"][0]), candidates=int(g["valid"].sum()))
        declines = self.abstain and self.variant != "pm" and not info["feasible"]
        return Proposal(Grasp(float(x), float(y), th, w / float(spec.px_per_m)), info,
                        abstain=bool(declines), z=float(g["height"][0]))


PIPELINE_METHODS = {v: (lambda v: lambda **kw: PipelineMethod(v, **kw))(v)
                    for v in ("hybgrasp", "gadanext", "drlr", "rule", "pm")}
