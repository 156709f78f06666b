"""Two rules the pipeline derives from its inputs: the scale an image is brought to, and the
collision margin a policy's poses get.

**Scale.** GR-ConvNet runs at the scale it was trained at (``TRAIN_PX_PER_M`` = 500 px per metre of
table), whatever the input's resolution: with a calibrated camera's ``input_px_per_m`` the
image is resized by ``TRAIN_PX_PER_M / input_px_per_m``; without it, by ``TRAIN_SIDE /
min(H, W)`` (Jacquard's rule: the shorter side becomes 224 px). ``HybGrasp.image_scale`` and
``HybGrasp.working_shape`` are these functions with the pipeline's ``input_px_per_m``.

**Margin.** ``default_margin_px``: the observed mask's dilation that gives every pose a 2 px
clearance in all (the ``hybgrax.pipeline`` docstring, "Margin").
"""

from __future__ import annotations

import math

import numpy as np

from hybgrax.images import MIN_IMAGE_SIDE
from hybgrax.observe import TRAIN_PX_PER_M, TRAIN_SIDE
from hybgrax.quality import QParams

__all__ = ["MAX_WORKING_SIDE", "CLEARANCE_PX", "image_scale", "working_shape",
           "default_margin_px"]

MAX_WORKING_SIDE = 1024  # px a side at the training scale (2 m of table): ``working_shape``


def image_scale(shape, input_px_per_m: float | None = None) -> float:
    """Training-scale pixels per input pixel for an input of ``shape`` (H, W, ...)."""
    if input_px_per_m is not None:
        return TRAIN_PX_PER_M / float(input_px_per_m)
    return TRAIN_SIDE / float(min(shape[0], shape[1]))


def working_shape(shape, input_px_per_m: float | None = None) -> tuple[int, int]:
    """The (h, w) GR-ConvNet sees for an input of ``shape``: scaled, rounded to multiples of 4
    (the network's stride). A ValueError where that is under ``MIN_IMAGE_SIDE`` or over
    ``MAX_WORKING_SIDE`` px a side (an ``input_px_per_m`` that cannot be the camera's: at the
    training scale's 2 mm per pixel 1024 px are 2 m of table)."""
    s = image_scale(shape, input_px_per_m)
    if not math.isfinite(s * max(shape[:2])):
        raise ValueError(f"input_px_per_m={input_px_per_m!r} makes the {shape[1]}×"
                         f"{shape[0]} px image infinitely large at the training scale")
    h, w = (max(4, int(round(v * s / 4)) * 4) for v in shape[:2])
    if max(h, w) > MAX_WORKING_SIDE or min(shape[0] * s, shape[1] * s) < MIN_IMAGE_SIDE:
        raise ValueError(
            f"the {shape[1]}×{shape[0]} px image at {TRAIN_PX_PER_M / s:g} px/m would be "
            f"{_px(shape[1] * s)}×{_px(shape[0] * s)} px at the training scale "
            f"({TRAIN_PX_PER_M:g} px/m), outside [{MIN_IMAGE_SIDE}, {MAX_WORKING_SIDE}] px a "
            f"side: is the image's px per metre (--px-per-m) right?")
    return h, w


def _px(v: float) -> str:
    return f"{v:.0f}" if v < 1e7 else f"{v:.3g}"


CLEARANCE_PX = 2  # the collision clearance every pose gets, px (``default_margin_px``)


def default_margin_px(q_params: QParams) -> int:
    """The mask dilation that gives a policy's Q a 2 px collision clearance in all: 2 px when
    its Q has no margin (the paper's), none when its Q carries it (``QParams.margin = 2``, the
    labels' Q the shipped policies were trained on since 2026-12-15's fifth session). A
    dilation on top of Q's own margin counted the margin twice; on the dev objects (``python
    experiments/tune_pipeline_dev.py --trials 60 --set m1:margin_px=1 --set m0:margin_px=0``
    with the margin-Q policies) household-dev mean SR was 83.7 % at 2 px, 90.0 % at 1 and
    92.7 % at 0 (random-val 92.9 / 93.2 / 93.2 %, no collisions in any)."""
    margin = float(np.asarray(q_params.margin))
    return int(max(0, round(CLEARANCE_PX - margin)))
