"""The ranges of ``HybGrasp``'s static fields, checked by ``HybGrasp.configured``."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["VARIANTS", "check_fields"]

VARIANTS = ("hybgrasp", "gadanext", "drlr", "rule", "pm")


def check_fields(m) -> None:
    """ValueError naming the first field of the ``HybGrasp`` ``m`` that is out of its range."""
    if m.variant not in VARIANTS:
        raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, got "
                         f"{m.variant!r}")
    if not (isinstance(m.k, (int, np.integer)) and 1 <= m.k <= 64):
        raise ValueError(f"k must be an integer in [1, 64], got {m.k!r}")
    if not (isinstance(m.clearance, (int, np.integer)) and 0 <= m.clearance <= 8):
        raise ValueError(f"clearance must be an integer in [0, 8], got {m.clearance!r}")
    if m.table not in ("patch", "image", "local"):
        raise ValueError(f"table must be 'patch', 'image' or 'local', got {m.table!r}")
    if not (isinstance(m.table_window, (int, np.integer)) and 1 <= m.table_window <= 8):
        raise ValueError(f"table_window must be an integer in [1, 8], got "
                         f"{m.table_window!r}")
    for name, lo in (("extra_points", 0), ("extra_stride", 1)):
        v = getattr(m, name)
        if not (isinstance(v, (int, np.integer)) and lo <= v <= 256):
            raise ValueError(f"{name} must be an integer in [{lo}, 256], got {v!r}")
    if m.obstacles not in ("reach", "object"):
        raise ValueError(f"obstacles must be 'reach' or 'object', got {m.obstacles!r}")
    if m.descend not in ("surface", "enclose"):
        raise ValueError(f"descend must be 'surface' or 'enclose', got {m.descend!r}")
    for name in ("grasp_depth", "tip_clearance", "max_grasp_depth", "finger_height"):
        v = getattr(m, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 0.5):
            raise ValueError(f"{name} must be metres in [0, 0.5], got {v!r}")
    if not (isinstance(m.bare_sigmas, (int, float)) and math.isfinite(m.bare_sigmas)
            and 0 <= m.bare_sigmas <= 10):
        raise ValueError(f"bare_sigmas must be in [0, 10], got {m.bare_sigmas!r}")
    if m.bare_centroid not in ("skip", "snap"):
        raise ValueError(f"bare_centroid must be 'skip' or 'snap', got {m.bare_centroid!r}")
    if not (isinstance(m.snap_inward, (int, float)) and math.isfinite(m.snap_inward)
            and 0 <= m.snap_inward <= 16):
        raise ValueError(f"snap_inward must be in [0, 16] px, got {m.snap_inward!r}")
    if not (isinstance(m.tighten_slack, (int, float)) and math.isfinite(m.tighten_slack)
            and 0 <= m.tighten_slack <= 16):
        raise ValueError(f"tighten_slack must be in [0, 16] px, got {m.tighten_slack!r}")
    if not (isinstance(m.enclose_margin, (int, float)) and math.isfinite(m.enclose_margin)
            and 0 <= m.enclose_margin <= 8):
        raise ValueError(f"enclose_margin must be in [0, 8] px, got {m.enclose_margin!r}")
    if not (isinstance(m.enclose_widen, (int, np.integer)) and 0 <= m.enclose_widen <= 4):
        raise ValueError(f"enclose_widen must be an integer in [0, 4] px (twice the "
                         f"clearance: rules.enclose_widths), got {m.enclose_widen!r}")
    if not (isinstance(m.pm_opening_offset, (int, float)) and math.isfinite(m.pm_opening_offset)
            and -0.1 <= m.pm_opening_offset <= 0.1):
        raise ValueError(f"pm_opening_offset must be metres in [-0.1, 0.1], got "
                         f"{m.pm_opening_offset!r}")
    if m.centroid_weight not in ("area", "height"):
        raise ValueError(f"centroid_weight must be 'area' or 'height', got "
                         f"{m.centroid_weight!r}")
    if m.point_order not in ("quality", "centre", "nearest"):
        raise ValueError(f"point_order must be 'quality', 'centre' or 'nearest', got "
                         f"{m.point_order!r}")
    if not 0 <= m.margin_px <= 8:
        raise ValueError(f"margin_px must be in [0, 8], got {m.margin_px!r}")
    if m.input_px_per_m is not None and not (math.isfinite(m.input_px_per_m)
                                                and m.input_px_per_m > 0):
        raise ValueError(f"input_px_per_m must be positive, got {m.input_px_per_m!r}")
