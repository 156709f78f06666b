"""Q's weights and options (``QParams``, a pytree to ``vmap`` over), its presets and records.

The terms are defined in ``hybgrax.quality`` (re-exported there: ``from hybgrax.quality
import QParams`` keeps working).

**The labels' Q** (``LABEL_Q`` = ``Q_PRESETS["labels"]``: ``QParams(margin=2.0)``, the default
of ``hybgrax label`` and ``hybgrax score`` since 2026-12-15) was chosen on val with
``python experiments/ablate_q.py --patches DATA/patches/val --trials 100``: 19 settings label
the val patch set in one compiled call, then each setting's best label at the target's
centroid is executed in pybullet on 100 random-val scenes per gripper. SR (%) of the best
label, 2f / 3f-v1 / 3f-v2 / 4f-v1 / 4f-v2:

==================================  =============================
margin 0 (the paper's rule)         12 / 17 / 15 / 27 / 14
margin 1                            77 / 82 / 74 / 84 / 85
margin 2 (chosen)                   88 / 93 / 93 / 93 / 96
margin 3                            88 / 93 / 94 / 94 / 97
margin 4                            87 / 92 / 94 / 95 / 97 (4f-v2: 1 % of patches unlabelled)
margin 2, through check at ±6 px    88 / 91 / 91 / 93 / 96 (2 % of patches unlabelled)
margin 2, λ2 = 0.01                 84 / 91 / 92 / 93 / 95
the authors' Q, margin 0 / 2        24 / 24 / 10 / 43 / 22  ·  80 / 90 / 92 / 93 / 96
==================================  =============================

At margin 0 the best label grazes the object (83 of the 87 2f failures are collisions). SR
plateaus from 2 px on (2–4 px are within the trials' noise, ±3 points); 2 px is the smallest
margin on the plateau, which keeps the most candidates feasible for wide objects. The through
check at the authors' ±2.9 px never changes a label at a centroid (identical SR), and at
±6 px it only removes labels; λ2 = 0.01 is no better. ``QParams()`` itself stays the paper's
Q (margin 0), which the shipped DRLR policies were trained with and the pipeline scores with.

``Q_PRESETS`` holds ``"labels"``, ``"paper"`` (= ``QParams()``) and ``"authors"``: the rules of
the authors' public labeller (GitHub NamJunHee/Robot_Grasping, ``gripper_labeling/auto_labeling_revised.py``,
run on 224 px crops), restated on our 64 px patch (lengths ÷ 3.5, pixel counts ÷ 12.25):

=================  ==================================  =====================================
term               authors (224 px, their units)       ``Q_PRESETS["authors"]`` (64 px)
=================  ==================================  =====================================
collision          ±30                                 r1 = 30, λ1 = 1
overlap            0.01 · pixels                       λ2 = 0.01 · 12.25 = 0.1225
centre             −0.5 · plain distance               λ3 = 0.5 · 3.5 = 1.75, p = 1
width              −0.5 · w_a, gap = 2 w_a/3 − 4       λ4 = 0.75 (w_a = 1.5 (w + 4))
overlap non-empty  ±10                                 overlap_bonus = 10
through check      ±10, lines at ±10 px, d = w_a/8     through = 10, o = 10/3.5, s = 1.5/28,
                                                       a = 4 (d = 1.5 (w + 4) / 28)
label if           score ≥ 0, grasped, free, through   min_q = 3 (the −0.75·4 of w_a moved)
=================  ==================================  =====================================

Where the preset differs from their code, on purpose: membership at pixel centres (theirs:
``cv2.drawContours`` of integer-rounded corners, which adds about 0.67 px of clearance; use
``margin`` for that), a continuous closing sweep (theirs: the union of the fingers every 5
width units), the centroid measured from the geometric patch centre (S−1)/2 (theirs: S/2), the
through points rounded to the nearest pixel and indexed (row, col) (theirs: truncated, and
indexed (x, y), i.e. transposed; their spacing int(w_a)/8 loses the int), and a binary
object mask (theirs: a depth threshold tried at four depths). Their fingers and grid are the
``2f-authors`` / ``3f-authors`` grippers and the ``authors`` grid (``hybgrax.grids``).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

__all__ = ["QParams", "Q_PRESETS", "LABEL_Q", "q_preset", "stack_q_params", "q_params_dict"]

_WEIGHTS = ("lam1", "lam2", "lam3", "lam4", "r1", "overlap_bonus", "through", "through_pad",
            "min_q")


def _concrete(v):
    """v as a NumPy array when it is a concrete number or array; None for tracers etc."""
    if isinstance(v, jax.core.Tracer):
        return None
    try:
        a = np.asarray(v)
    except Exception:  # noqa: BLE001 (jax rebuilds pytrees with placeholder leaves)
        return None
    return a if a.dtype.kind in "biuf" else None


@struct.dataclass
class QParams:
    """Weights and options of Q (pytree: vmap over them for an ablation). See the module
    docstring; the defaults are the paper's Q with our weights, every extra term off.

    Raises ValueError, naming the field, for a NaN weight, a negative ``margin``,
    ``through_offset`` or ``through_spread``, or a ``centre_power`` that is not positive
    (checked for concrete values; traced ones, as inside ``jit``, pass through).
    """

    lam1: float = 1.0
    lam2: float = 0.002
    lam3: float = 0.02
    lam4: float = 0.1
    r1: float = 50.0
    margin: float = 0.0
    centre_power: float = 2.0
    overlap_bonus: float = 0.0
    through: float = 0.0
    through_offset: float = 10.0 / 3.5
    through_spread: float = 1.5 / 28
    through_pad: float = 0.0
    min_q: float = -math.inf

    def __post_init__(self):
        for name in _WEIGHTS + ("margin", "centre_power", "through_offset", "through_spread"):
            if isinstance(getattr(self, name), (str, bytes)):
                raise ValueError(f"QParams.{name} must be a number, got "
                                 f"{getattr(self, name)!r}")
            a = _concrete(getattr(self, name))
            if a is None:
                continue
            if np.isnan(a).any():
                raise ValueError(f"QParams.{name} is NaN")
            if name != "min_q" and np.isinf(a).any():
                raise ValueError(f"QParams.{name} must be finite, got {getattr(self, name)!r}")
            if name in ("margin", "through_offset", "through_spread") and (a < 0).any():
                raise ValueError(f"QParams.{name} must be >= 0 px, got {getattr(self, name)!r}")
            if name == "centre_power" and (a <= 0).any():
                raise ValueError(f"QParams.centre_power must be > 0, got {self.centre_power!r}")


_BASE = ("lam1", "lam2", "lam3", "lam4", "r1")


def q_params_dict(params: QParams) -> dict:
    """The paper's five weights, plus every extra field that differs from its default, as
    floats (what manifests and policy cards record: a default Q keeps its old record, and
    ``QParams(**d)`` restores it)."""
    d = {k: float(getattr(params, k)) for k in _BASE}
    ref = QParams()
    for f in dataclasses.fields(QParams):
        if f.name not in d and float(getattr(params, f.name)) != float(getattr(ref, f.name)):
            d[f.name] = float(getattr(params, f.name))
    return d


Q_PRESETS = {
    "labels": QParams(margin=2.0),
    "paper": QParams(),
    "authors": QParams(lam1=1.0, lam2=0.01 * 3.5 ** 2, lam3=0.5 * 3.5, lam4=0.75, r1=30.0,
                       centre_power=1.0, overlap_bonus=10.0, through=10.0,
                       through_offset=10.0 / 3.5, through_spread=1.5 / 28, through_pad=4.0,
                       min_q=3.0),
}


def stack_q_params(settings) -> QParams:
    """Many QParams as one whose every field is a (N,) float32 array: ``jax.vmap`` over it
    (in_axes 0) scores all N settings in one call (``experiments/ablate_q.py``)."""
    settings = list(settings)
    if not settings:
        raise ValueError("stack_q_params needs at least one QParams")
    return jax.tree.map(lambda *v: jnp.asarray(np.asarray(v, np.float32)), *settings)


LABEL_Q = Q_PRESETS["labels"]


def q_preset(name: str) -> QParams:
    """``Q_PRESETS[name]``; a ValueError listing the presets for an unknown name."""
    if name not in Q_PRESETS:
        raise ValueError(f"unknown Q preset {name!r}; presets are: {', '.join(Q_PRESETS)}")
    return Q_PRESETS[name]
