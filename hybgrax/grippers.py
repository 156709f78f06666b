"""Gripper specifications: the "simple 2D knowledge of the gripper" of HybGrasp §IV-B.

A gripper is a set of rectangular fingers in its own frame (x along θ = 0, y counter-clockwise,
both in patch pixels). Finger ``i`` sits on the ray at angle ``finger_angle[i]`` and closes
towards the centre along that ray; ``finger_offset[i]`` shifts it sideways (towards +90° of its
ray), ``finger_length[i]`` is its extent along the closing axis and ``finger_thickness[i]`` its
extent across it. At opening width ``w`` the inner face of every finger is ``w / 2`` from the
centre; closing moves it to ``close_distance`` (0 by default). An optional palm rectangle
(centre and size in the gripper frame) is part of the open footprint only.

``px_per_m`` is the scale between patch pixels and metres that the simulator uses to build the
gripper at its physical size.

Presets
-------
The five paper grippers (Fig. 5 of the paper gives pictures, not dimensions) are sized for a
64×64 patch at 2 mm per pixel (``px_per_m = 500``, a patch spans 12.8 cm) with the paper's width
range [9, 49] px (18–98 mm):

=========  ==============================================================================
``2f``     two opposed fingers (0°, 180°), 8 px long, 10 px thick
``3f-v1``  Barrett-like: one 10 px finger at 0° against two 7 px fingers at 180°, offsets ±8
``3f-v2``  one wide (16 px) finger at 0° against two narrow (4 px) fingers at 150° and 210°
``4f-v1``  two fingers at 0° and two at 180°, offsets ±8, 7 px thick
``4f-v2``  four radial fingers at 0°, 90°, 180°, 270°, 6 px thick
=========  ==============================================================================

The simulation grippers of paper Table II use the same scale and approximate public
dimensions (vendor datasheets as recalled, not measured here; users can refine them in TOML):

* ``robotiq-2f-85``: Robotiq 2F-85, 85 mm stroke (width range 9–42.5 px), fingertip pads
  22 mm wide (11 px) and about 14 mm deep along the closing axis (7 px).
* ``barrett``: BarrettHand BH8-282 in its standard grasp: finger 3 at 0° against fingers 1 and
  2 at 180°, whose base joints sit 25 mm either side of the palm axis (offsets ±12.5 px);
  fingers about 25 mm wide (12 px) and 20 mm deep (10 px); opening up to ~100 mm (49 px).
* ``barrett-2f``: the BarrettHand used as a two-finger gripper (fingers 1 and 3 opposed).
* ``barrett-b``: the BarrettHand with the spread joint turned 30°, so fingers 1 and 2 close
  from 150° and 210° against finger 3. The paper does not define "Barrett Hand-B"; this is our
  reading, stated so that it can be changed.

The authors' public labeller (GitHub NamJunHee/Robot_Grasping, ``configs/gripper_info.yml``)
defines its grippers on a 64 px patch; ``2f-authors`` and ``3f-authors`` are those fingers
(4 px along the closing axis, 6 px across; the 3-finger's pair at ±10 px), with their
labelling grid's openings as the width range (16.7–106.7 px: their width is a scale parameter
w_a = 31…166 with inner gap 2 w_a/3 − 4). With ``Q_PRESETS["authors"]`` and the ``authors``
grid they reproduce that labeller (``hybgrax.quality``).

TOML
----
``save_gripper`` / ``load_gripper`` use this layout (angles in degrees, sizes in pixels)::

    name = "my-gripper"
    width_min = 9.0
    width_max = 49.0
    close_distance = 0.0
    px_per_m = 500.0

    [[fingers]]
    angle_deg = 0.0
    offset = 0.0
    length = 8.0
    thickness = 10.0

    [palm]            # optional
    center = [0.0, 0.0]
    size = [12.0, 30.0]
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from flax import struct

from hybgrax.gripper_toml import (MAX_WIDTH_PX, gripper_from_dict,  # noqa: F401 (re-exported)
                                  gripper_to_dict, load_gripper, save_gripper)

__all__ = [
    "Finger",
    "GripperSpec",
    "make_gripper",
    "gripper_from_dict",
    "gripper_to_dict",
    "load_gripper",
    "save_gripper",
    "get_gripper",
    "resolve_gripper",
    "PAPER_GRIPPERS",
    "SIM_GRIPPERS",
    "PRESETS",
]

DEFAULT_PX_PER_M = 500.0  # 2 mm per patch pixel


@struct.dataclass
class GripperSpec:
    """A planar multi-finger gripper. All leaves are float32 arrays (pytree, vmap-able).

    Attributes:
      finger_angle: (F,) float32, radians; the ray each finger sits on (it closes towards 0).
      finger_offset: (F,) float32, px; lateral offset, towards +90° of the finger's ray.
      finger_length: (F,) float32, px; extent along the closing axis.
      finger_thickness: (F,) float32, px; extent across the closing axis.
      palm_center: (2,) float32, px; palm centre in the gripper frame (x along θ = 0, y CCW).
      palm_size: (2,) float32, px; palm extent along x and y; zeros when there is no palm.
      width_min, width_max: () float32, px; the opening-width range.
      close_distance: () float32, px; inner-face distance from the centre when closed.
      px_per_m: () float32; patch pixels per metre (the simulator's scale).
      name: static str.
    """

    finger_angle: Any
    finger_offset: Any
    finger_length: Any
    finger_thickness: Any
    palm_center: Any
    palm_size: Any
    width_min: Any
    width_max: Any
    close_distance: Any
    px_per_m: Any
    name: str = struct.field(pytree_node=False, default="custom")

    @property
    def num_fingers(self) -> int:
        """Number of fingers F."""
        return int(np.shape(self.finger_angle)[0])

    @property
    def has_palm(self) -> bool:
        """Whether the gripper has a palm (both palm sizes > 0)."""
        return bool(np.all(np.asarray(self.palm_size) > 0))

    def fingers(self) -> list["Finger"]:
        """The fingers as plain Python records (concrete specs only)."""
        return [
            Finger(math.degrees(float(a)), float(o), float(ln), float(t))
            for a, o, ln, t in zip(
                np.asarray(self.finger_angle),
                np.asarray(self.finger_offset),
                np.asarray(self.finger_length),
                np.asarray(self.finger_thickness),
            )
        ]

    def validate(self) -> "GripperSpec":
        """Raise ``ValueError`` naming the problem; return ``self`` when the spec is valid."""
        _validate(self)
        return self


class Finger(NamedTuple):
    """One finger as the user writes it: angle in degrees, sizes in pixels."""

    angle_deg: float
    offset: float = 0.0
    length: float = 8.0
    thickness: float = 8.0


def make_gripper(
    fingers: Sequence[Finger | Sequence[float]],
    *,
    width_range: tuple[float, float] = (9.0, 49.0),
    palm: tuple[Sequence[float], Sequence[float]] | None = None,
    close_distance: float = 0.0,
    px_per_m: float = DEFAULT_PX_PER_M,
    name: str = "custom",
) -> GripperSpec:
    """Build and validate a GripperSpec.

    Args:
      fingers: ``Finger`` records or tuples ``(angle_deg, offset, length, thickness)``.
      width_range: (min, max) opening width in pixels.
      palm: optional ``(center_xy, size_xy)`` in pixels, gripper frame.
      close_distance: inner-face distance from the centre when closed, pixels.
      px_per_m: pixels per metre for the simulator.
      name: a label (static; part of the compiled signature).

    Raises:
      ValueError: if the spec is invalid (see ``GripperSpec.validate``).
    """
    rows = []
    for i, f in enumerate(fingers):
        if isinstance(f, Finger):
            rows.append((f.angle_deg, f.offset, f.length, f.thickness))
        else:
            f = tuple(f)
            if len(f) != 4:
                raise ValueError(
                    f"finger {i}: expected (angle_deg, offset, length, thickness), got {f!r}"
                )
            rows.append(tuple(float(v) for v in f))
    if not rows:
        raise ValueError("a gripper needs at least one finger, got none")
    arr = np.asarray(rows, dtype=np.float64)
    if palm is None:
        palm_center, palm_size = np.zeros(2), np.zeros(2)
    else:
        palm_center, palm_size = (np.asarray(v, dtype=np.float64) for v in palm)
        if palm_center.shape != (2,) or palm_size.shape != (2,):
            raise ValueError(f"palm must be ((cx, cy), (sx, sy)), got {palm!r}")
        if np.any(palm_size <= 0):
            raise ValueError(f"palm size must be positive, got {tuple(palm_size)}")
    f32 = lambda v: np.asarray(v, dtype=np.float32)  # noqa: E731
    spec = GripperSpec(
        finger_angle=f32(np.deg2rad(arr[:, 0])),
        finger_offset=f32(arr[:, 1]),
        finger_length=f32(arr[:, 2]),
        finger_thickness=f32(arr[:, 3]),
        palm_center=f32(palm_center),
        palm_size=f32(palm_size),
        width_min=f32(width_range[0]),
        width_max=f32(width_range[1]),
        close_distance=f32(close_distance),
        px_per_m=f32(px_per_m),
        name=str(name),
    )
    return spec.validate()


def _finger_corners(angle, offset, length, thickness, dist) -> np.ndarray:
    """(4, 2) corners of a finger rectangle whose inner face is at ``dist``."""
    u = np.array([math.cos(angle), math.sin(angle)])
    v = np.array([-u[1], u[0]])
    c = [(dist, offset - thickness / 2), (dist + length, offset - thickness / 2),
         (dist + length, offset + thickness / 2), (dist, offset + thickness / 2)]
    return np.array([s * u + l * v for s, l in c])


def _rectangles_overlap(a: np.ndarray, b: np.ndarray, tol: float = 1e-6) -> bool:
    """Separating-axis test for two convex quadrilaterals; touching edges do not overlap."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() <= pb.min() + tol or pb.max() <= pa.min() + tol:
                return False
    return True


def _validate(spec: GripperSpec) -> None:
    try:
        angle = np.asarray(spec.finger_angle, dtype=np.float64)
    except Exception as e:  # a tracer: validation needs concrete values
        raise ValueError(f"validate() needs a concrete spec, got {type(spec.finger_angle)}") from e
    fields = {
        "finger_offset": spec.finger_offset,
        "finger_length": spec.finger_length,
        "finger_thickness": spec.finger_thickness,
    }
    if angle.ndim != 1 or angle.shape[0] == 0:
        raise ValueError(f"a gripper needs at least one finger, got finger_angle of shape {angle.shape}")
    for k, v in fields.items():
        if np.shape(v) != angle.shape:
            raise ValueError(f"{k} must have shape {angle.shape} like finger_angle, got {np.shape(v)}")
    vals = {k: np.asarray(spec.__dict__[k], dtype=np.float64) for k in
            ("finger_length", "finger_thickness")}
    for k, v in vals.items():
        bad = np.flatnonzero(~(v > 0))
        if bad.size:
            raise ValueError(f"{k} must be positive; finger {bad[0]} has {v[bad[0]]:g}")
    arrays = [angle, np.asarray(spec.finger_offset), np.asarray(spec.px_per_m)]
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise ValueError("finger angles, offsets and px_per_m must be finite")
    wmin, wmax = float(spec.width_min), float(spec.width_max)
    if not (wmin > 0):
        raise ValueError(f"width_min must be positive, got {wmin:g}")
    if not (wmax > wmin):
        raise ValueError(f"empty width range: width_max ({wmax:g}) must exceed width_min ({wmin:g})")
    close = float(spec.close_distance)
    if not (0 <= close < wmin / 2):
        raise ValueError(f"close_distance must be in [0, width_min/2 = {wmin / 2:g}), got {close:g}")
    if not float(spec.px_per_m) > 0:
        raise ValueError(f"px_per_m must be positive, got {float(spec.px_per_m):g}")
    psize = np.asarray(spec.palm_size, dtype=np.float64)
    if psize.shape != (2,) or np.any(psize < 0) or (np.any(psize > 0) and np.any(psize == 0)):
        raise ValueError(f"palm_size must be two positive sizes (or both 0: no palm), got {psize}")
    rects = [
        _finger_corners(a, o, ln, t, wmin / 2)
        for a, o, ln, t in zip(angle, np.asarray(spec.finger_offset, np.float64),
                               vals["finger_length"], vals["finger_thickness"])
    ]
    for i in range(len(rects)):
        for j in range(i + 1, len(rects)):
            if _rectangles_overlap(rects[i], rects[j]):
                raise ValueError(
                    f"fingers {i} and {j} overlap each other at the minimum width {wmin:g} px"
                )


# ----------------------------------------------------------------------------- presets

def _preset_table() -> dict[str, dict]:
    paper = {
        "2f": [(0, 0, 8, 10), (180, 0, 8, 10)],
        "3f-v1": [(0, 0, 8, 10), (180, 8, 8, 7), (180, -8, 8, 7)],
        "3f-v2": [(0, 0, 8, 16), (150, 0, 8, 4), (210, 0, 8, 4)],
        "4f-v1": [(0, 8, 8, 7), (0, -8, 8, 7), (180, 8, 8, 7), (180, -8, 8, 7)],
        "4f-v2": [(0, 0, 8, 6), (90, 0, 8, 6), (180, 0, 8, 6), (270, 0, 8, 6)],
    }
    table = {k: dict(fingers=v, width_range=(9.0, 49.0)) for k, v in paper.items()}
    table["robotiq-2f-85"] = dict(fingers=[(0, 0, 7, 11), (180, 0, 7, 11)], width_range=(9.0, 42.5))
    table["barrett"] = dict(
        fingers=[(0, 0, 10, 12), (180, 12.5, 10, 12), (180, -12.5, 10, 12)],
        width_range=(9.0, 49.0),
    )
    table["barrett-2f"] = dict(fingers=[(0, 0, 10, 12), (180, 0, 10, 12)], width_range=(9.0, 49.0))
    table["barrett-b"] = dict(
        fingers=[(0, 0, 10, 12), (150, 0, 10, 12), (210, 0, 10, 12)],
        width_range=(30.0, 49.0),  # at 30° spread fingers 1 and 2 touch below ~30 px
    )
    # The authors' labeller (configs/gripper_info.yml, 2f_64 / 3f_64): 4 × 6 px fingers whose
    # centres sit at ±15·w_a/45 for the scale parameter w_a, so the inner gap is 2 w_a/3 − 4;
    # their labelling grid w_a = 31, 36, …, 166 is the width range below.
    authors_range = (2 * 31 / 3 - 4, 2 * 166 / 3 - 4)
    table["2f-authors"] = dict(fingers=[(0, 0, 4, 6), (180, 0, 4, 6)], width_range=authors_range)
    table["3f-authors"] = dict(fingers=[(0, 0, 4, 6), (180, 10, 4, 6), (180, -10, 4, 6)],
                               width_range=authors_range)
    return table


PAPER_GRIPPERS = ("2f", "3f-v1", "3f-v2", "4f-v1", "4f-v2")
SIM_GRIPPERS = ("barrett-2f", "robotiq-2f-85", "barrett", "barrett-b")
AUTHOR_GRIPPERS = ("2f-authors", "3f-authors")
PRESETS = PAPER_GRIPPERS + SIM_GRIPPERS + AUTHOR_GRIPPERS
_TABLE = _preset_table()


def get_gripper(name: str) -> GripperSpec:
    """A preset by name (see module docstring). Raises ValueError for an unknown name."""
    if name not in _TABLE:
        raise ValueError(f"unknown gripper {name!r}; presets are: {', '.join(PRESETS)}")
    t = _TABLE[name]
    return make_gripper(t["fingers"], width_range=t["width_range"], name=name)


def resolve_gripper(name_or_path: str) -> GripperSpec:
    """A preset name or a path to a ``.toml`` file (what the CLI's ``--gripper`` takes)."""
    if name_or_path in _TABLE:
        return get_gripper(name_or_path)
    if name_or_path.lower().endswith(".toml") or os.path.sep in name_or_path:
        return load_gripper(name_or_path)
    raise ValueError(
        f"unknown gripper {name_or_path!r}: not a preset ({', '.join(PRESETS)}) nor a .toml file"
    )
