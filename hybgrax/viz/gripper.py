"""Pictures of a gripper and of scored candidates (OpenCV; never imported by the core modules)."""

from __future__ import annotations

import math

import cv2
import jax
import numpy as np

from hybgrax.grippers import GripperSpec
from hybgrax.render import render_pose

__all__ = ["draw_gripper_sheet", "draw_candidates", "canvas_size_for"]

_SWEEP = np.array([236, 214, 160], np.uint8)   # light blue (BGR)
_OPEN = np.array([130, 60, 20], np.uint8)      # dark blue
_OBJECT = np.array([170, 170, 170], np.uint8)  # grey
_CLASH = np.array([40, 40, 220], np.uint8)     # red: footprint on the object
_TOUCH = np.array([60, 180, 60], np.uint8)     # green: sweep on the object


def canvas_size_for(spec: GripperSpec, minimum: int = 64) -> int:
    """The smallest even patch size that holds the gripper fully open (plus a margin)."""
    reach = float(spec.width_max) / 2 + float(np.max(spec.finger_length))
    reach = max(reach, float(np.max(np.abs(spec.finger_offset) + spec.finger_thickness / 2)))
    if spec.has_palm:
        reach = max(reach, float(np.linalg.norm(np.abs(spec.palm_center) + spec.palm_size / 2)))
    return max(minimum, 2 * int(math.ceil(reach + 4)))


def _panel(open_mask, sweep, obj, scale: int, label: str) -> np.ndarray:
    s = open_mask.shape[0]
    img = np.full((s, s, 3), 255, np.uint8)
    if obj is not None:
        img[obj] = _OBJECT
    img[sweep] = _SWEEP
    img[open_mask] = _OPEN
    if obj is not None:
        img[sweep & obj & ~open_mask] = _TOUCH
        img[open_mask & obj] = _CLASH
    img = cv2.resize(img, (s * scale, s * scale), interpolation=cv2.INTER_NEAREST)
    c = (s * scale) // 2
    cv2.line(img, (c - 6, c), (c + 6, c), (0, 0, 0), 1)
    cv2.line(img, (c, c - 6), (c, c + 6), (0, 0, 0), 1)
    cv2.rectangle(img, (0, 0), (s * scale - 1, s * scale - 1), (0, 0, 0), 1)
    cv2.putText(img, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _tile(panels: list[np.ndarray], cols: int) -> np.ndarray:
    h, w = panels[0].shape[:2]
    rows = (len(panels) + cols - 1) // cols
    sheet = np.full((rows * h, cols * w, 3), 255, np.uint8)
    for k, p in enumerate(panels):
        r, c = divmod(k, cols)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = p
    return sheet


def draw_gripper_sheet(spec: GripperSpec, thetas_deg=(0.0, 30.0, 90.0), widths=None,
                       panel_px: int = 256) -> np.ndarray:
    """Open footprint (dark) and closing sweep (light) at a few poses.

    Args:
      spec: the gripper. thetas_deg: angles. widths: px (default: min, middle, max of the range).
      panel_px: approximate panel size in output pixels.

    Returns:
      (H, W, 3) uint8 BGR image: one row per width, one column per angle.
    """
    if widths is None:
        lo, hi = float(spec.width_min), float(spec.width_max)
        widths = (lo, (lo + hi) / 2, hi)
    size = canvas_size_for(spec)
    scale = max(1, panel_px // size)
    render = jax.jit(render_pose, static_argnums=3)
    panels = []
    for w in widths:
        for t in thetas_deg:
            o, c = (np.asarray(v) for v in render(spec, math.radians(t), float(w), size))
            panels.append(_panel(o, c, None, scale, f"theta={t:g} w={w:g}px"))
    sheet = _tile(panels, len(thetas_deg))
    title = np.full((28, sheet.shape[1], 3), 255, np.uint8)
    cv2.putText(title, f"{spec.name}: {spec.num_fingers} fingers, width {float(spec.width_min):g}"
                f"-{float(spec.width_max):g} px (dark: open footprint, light: closing sweep)",
                (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([title, sheet], axis=0)


def draw_candidates(mask: np.ndarray, spec: GripperSpec, poses, scores=None,
                    panel_px: int = 256, cols: int = 5) -> np.ndarray:
    """The object mask with the gripper at each of ``poses`` [(θ rad, w px), ...].

    Grey: object; dark: open footprint; red: footprint on the object (collision); green: sweep
    on the object.
    """
    mask = np.asarray(mask, bool)
    size = mask.shape[0]
    scale = max(1, panel_px // size)
    render = jax.jit(render_pose, static_argnums=3)
    panels = []
    for k, (t, w) in enumerate(poses):
        o, c = (np.asarray(v) for v in render(spec, float(t), float(w), size))
        label = f"{math.degrees(t):.0f}deg w={w:g}"
        if scores is not None:
            label += f" Q={float(scores[k]):.2f}"
        panels.append(_panel(o, c, mask, scale, label))
    if not panels:
        panels = [_panel(np.zeros_like(mask), np.zeros_like(mask), mask, scale, "no candidates")]
    return _tile(panels, min(cols, len(panels)))
