"""Gripper specs as TOML files (DESIGN.md's custom-gripper format): read, check, write.

Split out of ``hybgrax.grippers``, which re-exports every name here (import them from there).
This module imports ``grippers`` only inside ``gripper_from_dict``, so the two never import
each other at load time. Every check names the file and the field: unknown keys (a typo must
not pass), missing widths, non-numbers, non-finite values, widths under 1 px or over
``MAX_WIDTH_PX``.
"""

from __future__ import annotations

import math
import os
import tomllib

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: grippers imports this module
    from hybgrax.grippers import GripperSpec

__all__ = ["gripper_to_dict", "gripper_from_dict", "save_gripper", "load_gripper",
           "MAX_WIDTH_PX"]


def gripper_to_dict(spec: GripperSpec) -> dict:
    """Plain dict (degrees, pixels) of a concrete spec, the TOML layout."""
    d = {
        "name": spec.name,
        "width_min": float(spec.width_min),
        "width_max": float(spec.width_max),
        "close_distance": float(spec.close_distance),
        "px_per_m": float(spec.px_per_m),
        "fingers": [
            {"angle_deg": round(f.angle_deg, 4), "offset": f.offset, "length": f.length,
             "thickness": f.thickness}
            for f in spec.fingers()
        ],
    }
    if spec.has_palm:
        d["palm"] = {"center": [float(v) for v in np.asarray(spec.palm_center)],
                     "size": [float(v) for v in np.asarray(spec.palm_size)]}
    return d


_TOP_KEYS = {"name", "width_min", "width_max", "close_distance", "px_per_m", "fingers", "palm"}
_FINGER_KEYS = {"angle_deg", "offset", "length", "thickness"}


FLOAT32_TINY, FLOAT32_MAX = float(np.finfo(np.float32).tiny), float(np.finfo(np.float32).max)
MAX_WIDTH_PX = 1000.0  # 2 m at the paper's 500 px/m: a larger opening is a units mistake


def _number(v, where: str, source: str, *, positive: bool = False) -> float:
    """``v`` as a finite float, else a ValueError naming the file and the field."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{source}: {where} must be a number, got {v!r}")
    if not math.isfinite(v):
        raise ValueError(f"{source}: {where} must be finite, got {v!r}")
    if positive and v <= 0:
        raise ValueError(f"{source}: {where} must be positive, got {v!r}")
    if v != 0 and not FLOAT32_TINY <= abs(v) <= FLOAT32_MAX:  # sizes are float32 arrays
        raise ValueError(f"{source}: {where} = {v!r} is outside float32's range (|v| within "
                         f"[{FLOAT32_TINY:.3g}, {FLOAT32_MAX:.3g}], or 0)")
    return float(v)


def gripper_from_dict(d: dict, *, source: str = "gripper") -> GripperSpec:
    """Inverse of ``gripper_to_dict``; unknown keys are an error (a typo must not pass), and so
    are missing widths, non-numbers, non-finite values, widths under 1 px or over
    ``MAX_WIDTH_PX``."""
    from hybgrax.grippers import DEFAULT_PX_PER_M, Finger, make_gripper

    unknown = set(d) - _TOP_KEYS
    if unknown:
        raise ValueError(f"{source}: unknown keys {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
    missing = [k for k in ("width_min", "width_max") if k not in d]
    if missing:
        raise ValueError(f"{source}: needs {' and '.join(missing)} (the opening range, gripper "
                         f"px)")
    wmin, wmax = (_number(d[k], k, source, positive=True) for k in ("width_min", "width_max"))
    if wmin < 1.0 or wmax > MAX_WIDTH_PX:
        raise ValueError(f"{source}: widths must be within [1, {MAX_WIDTH_PX:g}] px, got "
                         f"width_min = {wmin:g}, width_max = {wmax:g}")
    fingers = d.get("fingers")
    if not isinstance(fingers, list) or not fingers:
        raise ValueError(f"{source}: needs at least one [[fingers]] table")
    rows = []
    for i, f in enumerate(fingers):
        if not isinstance(f, dict):
            raise ValueError(f"{source}: fingers[{i}] must be a table, got {f!r}")
        bad = set(f) - _FINGER_KEYS
        if bad or "angle_deg" not in f or "length" not in f or "thickness" not in f:
            raise ValueError(
                f"{source}: fingers[{i}] needs angle_deg, length, thickness (offset optional); "
                f"got keys {sorted(f)}"
            )
        num = lambda k, pos=False: _number(f[k], f"fingers[{i}].{k}", source,  # noqa: E731
                                           positive=pos)
        row = Finger(num("angle_deg"), num("offset") if "offset" in f else 0.0,
                     num("length", True), num("thickness", True))
        if max(abs(row.offset), row.length, row.thickness) > MAX_WIDTH_PX:
            raise ValueError(f"{source}: fingers[{i}] sizes must be at most {MAX_WIDTH_PX:g} px")
        rows.append(row)
    palm = None
    if "palm" in d:
        p = d["palm"]
        if not isinstance(p, dict) or set(p) != {"center", "size"}:
            raise ValueError(f"{source}: [palm] needs exactly 'center' and 'size', got {p!r}")
        pair = {}
        for k in ("center", "size"):
            v = p[k]
            if not isinstance(v, list) or len(v) != 2:
                raise ValueError(f"{source}: palm.{k} must be two numbers [x, y] (px), got {v!r}")
            pair[k] = [_number(x, f"palm.{k}[{j}]", source, positive=k == "size")
                       for j, x in enumerate(v)]
        if max(max(abs(x) for x in pair["center"]), *pair["size"]) > MAX_WIDTH_PX:
            raise ValueError(f"{source}: palm sizes must be at most {MAX_WIDTH_PX:g} px")
        palm = (pair["center"], pair["size"])
    if not isinstance(d.get("name", "custom"), str):
        raise ValueError(f"{source}: name must be a string, got {d['name']!r}")
    try:
        return make_gripper(
            rows,
            width_range=(wmin, wmax),
            palm=palm,
            close_distance=_number(d.get("close_distance", 0.0), "close_distance", source),
            px_per_m=_number(d.get("px_per_m", DEFAULT_PX_PER_M), "px_per_m", source,
                             positive=True),
            name=str(d.get("name", "custom")),
        )
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def save_gripper(spec: GripperSpec, path: str | os.PathLike) -> None:
    """Write a concrete spec as TOML (atomically)."""
    d = gripper_to_dict(spec)
    lines = [f"{k} = {_toml_value(d[k])}" for k in
             ("name", "width_min", "width_max", "close_distance", "px_per_m")]
    for f in d["fingers"]:
        lines += ["", "[[fingers]]"] + [f"{k} = {_toml_value(v)}" for k, v in f.items()]
    if "palm" in d:
        lines += ["", "[palm]"] + [f"{k} = {_toml_value(v)}" for k, v in d["palm"].items()]
    tmp = f"{os.fspath(path)}.tmp"
    with open(tmp, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    os.replace(tmp, path)


def load_gripper(path: str | os.PathLike) -> GripperSpec:
    """Read a gripper TOML file. Raises ValueError (with the path) on any problem."""
    from hybgrax.images import file_problem

    path = os.fspath(path)
    if (why := file_problem(path)) is not None:
        raise ValueError(f"gripper {why}" if why.startswith("file not found") else why)
    try:
        with open(path, "rb") as fh:  # a UTF-8 byte-order mark (some Windows editors) is read
            d = tomllib.loads(fh.read().decode("utf-8-sig"))  # past, as TOML 1.0 allows
    except FileNotFoundError:
        raise ValueError(f"gripper file not found: {path}") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a directory, not a gripper TOML file") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text (TOML must be UTF-8)") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read it ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not valid TOML ({e})") from None
    return gripper_from_dict(d, source=path)
