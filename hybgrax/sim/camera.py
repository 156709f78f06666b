"""The top-down RGB-D camera of the trials, with known intrinsics, and patch cropping.

The camera looks straight down from height ``height`` (m) above the table point ``(cx, cy)``,
its image up vector along world +y, so image columns run along world +x and image rows along
world −y: the image's math frame (x right, y up) is the world's xy frame and an image angle θ
(counter-clockwise in the image, DESIGN.md) is the same world yaw.

Intrinsics: a pinhole with focal length ``f = px_per_m · height`` pixels and the principal point
at column S/2, row S/2 − 1 in pixel-centre coordinates (not the geometric centre (S−1)/2:
pybullet's TinyRenderer samples pixels at their corners and flips rows, which shifts the image by
half a pixel right and up; measured with a centred box in ``tests/test_sim.py``), so one image
pixel covers exactly
``1 / px_per_m`` metres *on the table plane* (default 500 px/m = 2 mm, the presets' patch scale).
A 64×64 crop around the grasp point therefore covers 64 / px_per_m metres (12.8 cm) and, for a
gripper with the same ``px_per_m``, image pixels and patch pixels are 1:1; for another scale the
crop is resampled by ``camera.px_per_m / spec.px_per_m``. Points above the table appear larger
by ``height / (height − z)``; the default camera is 10 m up (f = 5000 px), which makes it
practically orthographic: 0.5 % magnification at z = 5 cm, i.e. under 0.5 mm of parallax
anywhere in the 32 cm field of view, so the image/patch ratio holds at every height. (A true
orthographic matrix renders, but pybullet's depth buffer then does not follow the OpenGL
formula, so depth would be wrong.) The depth buffer's float32 resolution at this range is
about 1e-7 m.

Depth is planar (distance along the optical axis), recovered from the OpenGL depth buffer.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np
from hybgrax.sim.bullet import p

__all__ = ["Camera", "RGBD", "render", "crop_world_patch"]


class Camera(NamedTuple):
    """A top-down pinhole camera.

    Attributes:
      size: image side, pixels (square image).
      px_per_m: image pixels per metre on the table plane.
      height: camera height above the table, metres.
      cx, cy: world point on the table under the camera, metres.
      near, far: clipping planes, metres.
    """

    size: int = 160
    px_per_m: float = 500.0
    height: float = 10.0
    cx: float = 0.0
    cy: float = 0.0
    near: float = 9.5
    far: float = 10.1

    @property
    def focal(self) -> float:
        """Focal length in pixels."""
        return self.px_per_m * self.height

    @property
    def principal_point(self) -> tuple[float, float]:
        """(col, row) of the optical axis in pixel-centre coordinates (see module docstring)."""
        return self.size / 2, self.size / 2 - 1

    @property
    def intrinsics(self) -> np.ndarray:
        """(3, 3) float64 K in pixel-centre coordinates."""
        u, v = self.principal_point
        return np.array([[self.focal, 0, u], [0, self.focal, v], [0, 0, 1.0]])

    def view_matrix(self):
        """pybullet view matrix of the camera (16 floats, column-major 4 × 4)."""
        return p.computeViewMatrix([self.cx, self.cy, self.height], [self.cx, self.cy, 0.0],
                                   [0, 1, 0])

    def projection_matrix(self):
        """pybullet projection matrix (16 floats, column-major 4 × 4; square, near/far clip)."""
        fov = math.degrees(2 * math.atan(self.size / (2 * self.focal)))
        return p.computeProjectionMatrixFOV(fov, 1.0, self.near, self.far)

    def world_to_pixel(self, x, y, z=0.0):
        """World point → (col, row) float pixel-centre coordinates."""
        u, v = self.principal_point
        s = self.focal / (self.height - np.asarray(z))
        return u + (np.asarray(x) - self.cx) * s, v - (np.asarray(y) - self.cy) * s

    def pixel_to_world(self, col, row, z=0.0):
        """(col, row) → world (x, y) of the ray's point at height ``z`` (table plane default)."""
        u, v = self.principal_point
        s = (self.height - np.asarray(z)) / self.focal
        return self.cx + (np.asarray(col) - u) * s, self.cy - (np.asarray(row) - v) * s


class RGBD(NamedTuple):
    """One rendered frame. rgb: (S, S, 3) uint8; depth: (S, S) float32 m (planar);
    height: (S, S) float32 m above the table; seg: (S, S) int32 body ids (−1: none)."""

    rgb: np.ndarray
    depth: np.ndarray
    height: np.ndarray
    seg: np.ndarray


def render(camera: Camera, client: int) -> RGBD:
    """Render the scene of ``client`` with the tiny (CPU) renderer."""
    _, _, rgba, zbuf, seg = p.getCameraImage(
        camera.size, camera.size, camera.view_matrix(), camera.projection_matrix(),
        renderer=p.ER_TINY_RENDERER, physicsClientId=client)
    rgba = np.asarray(rgba, np.uint8).reshape(camera.size, camera.size, 4)
    zbuf = np.asarray(zbuf, np.float64).reshape(camera.size, camera.size)
    n, f = camera.near, camera.far
    depth = (f * n / (f - (f - n) * zbuf)).astype(np.float32)
    seg = np.asarray(seg, np.int32).reshape(camera.size, camera.size)
    return RGBD(rgb=rgba[..., :3].copy(), depth=depth,
                height=(camera.height - depth).astype(np.float32), seg=seg)


def crop_world_patch(image: np.ndarray, camera: Camera, x: float, y: float, px_per_m: float,
                     size: int = 64, *, nearest: bool = True, fill=0) -> np.ndarray:
    """Crop a ``size``×``size`` patch centred on world point (x, y), resampled to ``px_per_m``.

    The oracle methods' crop (``hybgrax.eval.methods``: they know the object's world position).
    The pipeline and the labeller crop in image pixels with ``hybgrax.data.patches``.

    Patch pixel (r, c) samples the image at the table-plane point of patch offset
    ((c − (S−1)/2), −(r − (S−1)/2)) / px_per_m metres from (x, y). Out-of-image pixels get
    ``fill``.

    Args:
      image: (H, W) or (H, W, C) array from ``render``.
      camera: the camera that took it.
      x, y: patch centre, world metres.
      px_per_m: the patch's pixels per metre (the gripper spec's).
      size: patch side S.
      nearest: nearest-neighbour sampling (masks, ids) instead of bilinear.

    Returns:
      (S, S[, C]) array of the image's dtype.
    """
    col0, row0 = camera.world_to_pixel(x, y)
    ratio = camera.px_per_m / float(px_per_m)  # image pixels per patch pixel
    c = (size - 1) / 2
    # image = ratio * (patch - c) + centre
    mat = np.array([[ratio, 0, col0 - ratio * c], [0, ratio, row0 - ratio * c]], np.float64)
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    src = image.astype(np.float32) if image.dtype == bool else image
    out = cv2.warpAffine(src, mat, (size, size), flags=interp | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=fill)
    return out.astype(image.dtype)
