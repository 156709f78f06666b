"""What the camera gives, brought to what the models take: scale, clean depth, patches, masks.

The pipeline's (``hybgrax.pipeline``) input side, pure JAX (jit/vmap):

* ``prepare_image``: an RGB-D image at GR-ConvNet's training scale (``TRAIN_PX_PER_M`` = 500
  px/m, our synthetic data's 2 mm per table pixel, which is also Jacquard's 1024 px images
  resized to ``TRAIN_SIDE`` = 224 px), with its depth cleaned (holes, implausible readings,
  speckles);
* ``crop_patch_jax``: the label cropper's patch (``hybgrax.data.patches.box_indices``);
* ``crop_window_jax``: the same crop of a 2-D map with the outside of the image marked, not
  repeated (the window the pipeline fits a local table plane on);
* ``window_table``: the table's plane and noise under a patch, measured on a wider window;
* ``obstacle_masks``: what the pipeline's fingers would hit in depth patches, dilated by a
  margin (``dilate``: a square dilation of a mask).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hybgrax.data.patches import box_indices
from hybgrax.depth import (fill_depth_holes, object_mask_from_depth, reach_mask, table_noise,
                           table_plane)

__all__ = ["TRAIN_PX_PER_M", "TRAIN_SIDE", "SPECKLE_M", "MAX_HEIGHT_M", "crop_patch_jax",
           "crop_window_jax", "prepare_depth", "prepare_image", "dilate", "window_table",
           "obstacle_masks", "TableWindows", "table_from_window"]

TRAIN_PX_PER_M = 500.0  # GR-ConvNet's training scale: our data, 2 mm per table pixel
TRAIN_SIDE = 224  # the same scale for Jacquard: its 1024 px images resized to 224 px


def crop_patch_jax(image, x, y, scale: float, size: int = 64):
    """The label cropper's patch at (x, y), in JAX (jit/vmap over x, y; ``scale`` static).

    Same index rule as ``hybgrax.data.patches.crop_patches`` (``box_indices``): a box of
    ``n = round(size · scale)`` image pixels whose centre is within half a pixel of (x, y),
    border pixels repeated outside the image, patch pixel j taking box pixel
    floor((j + 0.5) · n / size). That is the cropper's exact depth and mask sampling, and its
    exact RGB at ``scale = 1`` (the paper grippers' case); for ``n ≠ size`` the RGB box is
    resized with an antialiased linear filter instead of OpenCV's area average.

    Args:
      image: (H, W) or (H, W, C). x, y: () column / row (may be traced). scale: image pixels
        per patch pixel (static).

    Returns:
      (size, size[, C]) of the image's dtype.
    """
    h, w = image.shape[:2]
    n = max(1, int(round(size * scale)))
    rows, cols = box_indices(y, n, h, xp=jnp), box_indices(x, n, w, xp=jnp)
    if n == size:
        return image[rows[:, None], cols[None, :]]
    if image.ndim == 3:
        box = image[rows[:, None], cols[None, :]].astype(jnp.float32)
        out = jax.image.resize(box, (size, size, image.shape[2]), "linear", antialias=True)
        return jnp.clip(jnp.round(out), 0, 255).astype(image.dtype) if image.dtype == jnp.uint8 \
            else out.astype(image.dtype)
    pick = np.minimum(((np.arange(size) + 0.5) * n / size).astype(np.int64), n - 1)
    return image[rows[pick][:, None], cols[pick][None, :]]


def crop_window_jax(image, x, y, scale: float, size: int, fill: float = float("nan")):
    """``crop_patch_jax``'s crop of a 2-D map, with the pixels outside the image set to
    ``fill`` (default NaN: a hole to ``hybgrax.depth``) instead of repeating the border.

    A repeated border row is a ramp-free strip of constant depth, which would pull a plane
    fitted on the window towards flat; a hole is simply left out of the fit. Pixel for pixel
    the same sampling as ``crop_patch_jax`` (so the centre ``size/k`` of a window of side
    ``k·size`` is that patch exactly when ``scale = 1``).

    Args:
      image: (H, W). x, y: () column / row (may be traced). scale: image pixels per window
        pixel (static). size: window side (static).

    Returns:
      (size, size) float32.
    """
    h, w = image.shape
    n = max(1, int(round(size * scale)))
    pick = np.minimum(((np.arange(size) + 0.5) * n / size).astype(np.int64), n - 1)

    def axis(v, limit):
        idx = box_indices(v, n, limit, xp=jnp, clip=False)[pick]
        return jnp.clip(idx, 0, limit - 1), (idx >= 0) & (idx < limit)

    (rows, rin), (cols, cin) = axis(y, h), axis(x, w)
    vals = jnp.asarray(image, jnp.float32)[rows[:, None], cols[None, :]]
    return jnp.where(rin[:, None] & cin[None, :], vals, fill)


MAX_HEIGHT_M = 0.4  # nothing on a tabletop stands taller (the object loader's size limit)


def _coarse_table(depth, target: int = 64):
    """``table_plane`` fitted on every s-th pixel (the shorter side down to ~``target`` px)
    and resized back: a plane is linear, so this is the full-resolution fit to within the
    plane's own noise, at a small fraction of the cost on a 1024 px image."""
    s = max(1, min(depth.shape) // target)
    if s == 1:
        return table_plane(depth)
    small = table_plane(depth[::s, ::s])
    return jax.image.resize(small, depth.shape, "linear")


def _clean_depth(depth):
    """Depth readings more than ``MAX_HEIGHT_M`` above the table plane (fitted on the whole
    image) or 10 cm below it are made holes: real stereo depth has such blobs at the image
    border (Jacquard: 0.66–0.85 m readings beside its −1 holes on a 1.56 m table), and hole
    filling would spread them into an "object". Holes (NaN, ±inf, ≤ 0) are then filled by
    neighbour averaging, the rest by the farthest valid depth; an image without any valid
    depth becomes 1 m everywhere (no object)."""
    plane = _coarse_table(depth)
    ok = jnp.isfinite(depth) & (depth > 0)
    depth = jnp.where(ok & ((plane - depth > MAX_HEIGHT_M) | (depth - plane > 0.1)), 0.0, depth)
    d, valid = fill_depth_holes(depth)
    far = jnp.max(jnp.where(valid, d, -jnp.inf))
    far = jnp.where(jnp.isfinite(far), far, 1.0)
    return jnp.where(valid, d, far).astype(jnp.float32)


SPECKLE_M = 0.02  # a depth pixel this far beyond all its 8 neighbours is a stereo speckle


def _despeckle(depth):
    """Clamp isolated spikes: a pixel more than ``SPECKLE_M`` nearer than all 8 neighbours
    takes their nearest value, one more than ``SPECKLE_M`` farther than all of them their
    farthest. Real Jacquard stereo depth has such spikes (a 0.79 m pixel on a 1.56 m table),
    and one spike pixel is an "object" a grasp can be planned on; clean depth is unchanged
    except for structures one pixel wide."""
    p = jnp.pad(depth, 1, mode="edge")
    h, w = depth.shape
    nb = [p[i:i + h, j:j + w] for i in range(3) for j in range(3) if (i, j) != (1, 1)]
    lo, hi = functools.reduce(jnp.minimum, nb), functools.reduce(jnp.maximum, nb)
    return jnp.clip(depth, jnp.where(depth < lo - SPECKLE_M, lo, -jnp.inf),
                    jnp.where(depth > hi + SPECKLE_M, hi, jnp.inf))


def prepare_depth(depth, shape: tuple[int, int]):
    """One depth image (H, W) metres, holes (NaN, ±inf, ≤ 0: Jacquard's stereo −1) allowed →
    (h, w) float32 without holes or speckles at ``shape``: out-of-range readings made holes,
    holes filled, nearest-neighbour resize, spikes clamped. GR-ConvNet's training loader
    (``hybgrax.train.grconvnet.load_jacquard``) and the pipeline both call it, so the network
    sees the same depth in training and at prediction."""
    depth = _clean_depth(jnp.asarray(depth, jnp.float32))
    if depth.shape != tuple(shape):
        depth = jax.image.resize(depth, tuple(shape), "nearest")
    return _despeckle(depth)


def prepare_image(rgb, depth, shape: tuple[int, int]):
    """Bring one RGB-D image to GR-ConvNet's scale: (H, W, 3) uint8 / float [0, 1] and (H, W)
    metres (holes allowed) → rgb (h, w, 3) float32 [0, 1] and depth (h, w) float32 without
    holes or speckles (``prepare_depth``), ``shape = (h, w)`` (static; multiples of 4)."""
    rgb = jnp.asarray(rgb)
    rgb = rgb.astype(jnp.float32) / 255.0 if rgb.dtype == jnp.uint8 else rgb.astype(jnp.float32)
    if rgb.shape[:2] != tuple(shape):
        rgb = jax.image.resize(rgb, tuple(shape) + (3,), "linear", antialias=True)
    return rgb, prepare_depth(depth, shape)


def dilate(mask, m: int):
    """(H, W) bool mask dilated by a (2m+1)² square."""
    if m <= 0:
        return mask
    k = 2 * m + 1
    return jax.lax.reduce_window(mask.astype(jnp.float32), 0.0, jax.lax.max, (k, k), (1, 1),
                                 "SAME") > 0


@struct.dataclass
class TableWindows:
    """Depth windows around the patches, (n, k·S, k·S) metres with NaN outside the image
    (``crop_window_jax``): what the table under each patch is measured on. A pytree, so the
    pipeline's cascade slices it per point and fits only the points it evaluates."""

    windows: jnp.ndarray


def table_from_window(win, size: int, *, band: float, min_height: float = 0.01):
    """The table under the (size, size) patch at the centre of a (k·size, k·size) window.

    Args:
      win: the window, metres, NaN outside the image. size: the patch side (static). band:
        the plane fit's ``min_height`` (``hybgrax.depth.table_plane``; it refits on ± band / 2).
        min_height: the table band of the noise estimate (``hybgrax.depth.table_noise``).

    Returns:
      plane (size, size) float32 metres, the window's plane cut to the patch; noise () float32,
      the window's table noise σ.
    """
    plane = table_plane(win, min_height=band, fill_iters=0)
    valid = jnp.isfinite(win)
    noise = table_noise(jnp.where(valid, plane - win, 0.0), valid, min_height=min_height)
    lo = (win.shape[0] - size) // 2
    return plane[lo:lo + size, lo:lo + size], noise


def window_table(depth, x, y, scale: float, size: int, window: int, *, band: float,
                 min_height: float = 0.01):
    """``table_from_window`` of the window ``window`` patch sides wide around (x, y) in the
    (H, W) depth image (holes filled, ``prepare_depth``; x, y may be traced; scale: image px
    per patch px). Returns plane (size, size) and noise ()."""
    win = crop_window_jax(depth, x, y, scale, window * size)
    return table_from_window(win, size, band=band, min_height=min_height)


def obstacle_masks(pdep, table=None, *, obstacles: str = "reach", min_height: float = 0.01,
                   grasp_depth: float = 0.03, tip_clearance: float = 0.003, margin_px: int = 0):
    """Observed obstacle masks of depth patches, dilated by ``margin_px``.

    Args:
      pdep: (n, S, S) metres. table: None (each patch fits its own plane), (n, S, S) the
        table's depth under each patch, or a pair of it and (n,) noise σ (``window_table``).
      obstacles: ``"reach"``, ``hybgrax.depth.reach_mask`` (what the fingers hit when lowered
        ``grasp_depth`` below the surface at the point, never below ``tip_clearance``), or
        ``"object"``, everything ``min_height`` above the table (``object_mask_from_depth``,
        the labeller's mask).

    Returns:
      (n, S, S) bool.
    """
    if obstacles == "reach":
        mask = functools.partial(reach_mask, grasp_depth=grasp_depth,
                                 tip_clearance=tip_clearance, min_height=min_height)
    else:
        mask = functools.partial(object_mask_from_depth, min_height=min_height)
    if table is None:
        masks = jax.vmap(mask)(pdep)
    elif isinstance(table, tuple) and obstacles == "reach":  # a window's plane and noise
        masks = jax.vmap(lambda d, t, n: mask(d, table_depth=t, noise=n))(pdep, *table)
    else:
        plane = table[0] if isinstance(table, tuple) else table
        masks = jax.vmap(lambda d, t: mask(d, table_depth=t))(pdep, plane)
    return jax.vmap(dilate, in_axes=(0, None))(masks, margin_px)

