"""A chosen grasp drawn over its image: the gripper's open footprint and closing sweep."""

from __future__ import annotations

import cv2
import numpy as np

from hybgrax.grippers import GripperSpec
from hybgrax.render import render_pose

__all__ = ["draw_grasp"]


def draw_grasp(rgb: np.ndarray, spec: GripperSpec, x: float, y: float, theta: float,
               width_px: float, px_per_patch_px: float = 1.0, size: int = 64) -> np.ndarray:
    """The image with the gripper drawn at a grasp.

    Args:
      rgb: (H, W, 3) uint8 RGB. spec: the gripper. x, y: centre, image column / row.
      theta: radians. width_px: opening in the gripper's patch pixels.
      px_per_patch_px: image pixels per patch pixel (the pipeline's ``width / width_px``).
      size: the patch side the footprint is rendered on.

    Returns:
      (H, W, 3) uint8 **BGR** (for ``cv2``-style writers): sweep in orange, open footprint in
      blue, a red cross at the centre.
    """
    o, s = (np.asarray(m) for m in render_pose(spec, theta, width_px, size))
    img = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR).copy()
    n = max(1, int(round(size * px_per_patch_px)))
    o, s = (cv2.resize(m.astype(np.uint8), (n, n), interpolation=cv2.INTER_NEAREST) > 0
            for m in (o, s))
    h, w = img.shape[:2]
    x0, y0 = int(np.floor(x - (n - 1) / 2 + 0.5)), int(np.floor(y - (n - 1) / 2 + 0.5))
    for mask, colour in ((s & ~o, (0, 200, 255)), (o, (255, 60, 0))):
        rr, cc = np.nonzero(mask)
        rr, cc = rr + y0, cc + x0
        ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        img[rr[ok], cc[ok]] = (0.4 * img[rr[ok], cc[ok]] + 0.6 * np.array(colour)).astype(
            np.uint8)
    cv2.drawMarker(img, (int(round(x)), int(round(y))), (0, 0, 255), cv2.MARKER_CROSS,
                   max(8, h // 28), 1)
    return img
