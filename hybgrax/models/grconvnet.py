"""GR-ConvNet (Kumra et al. 2020) in Flax: pixel-wise grasp quality, angle and width maps.

Architecture (C = ``GRConvNetConfig.channels``; every conv is conv → BatchNorm → ReLU)::

    RGB-D (H,W,4) ─ 9×9 conv C ─ 4×4/2 conv 2C ─ 4×4/2 conv 4C ─ 5 residual blocks (4C)
      ─ 4×4/2 transposed conv 2C ─ 4×4/2 transposed conv C ─ 9×9 transposed conv C
      ─ four 2×2 heads: quality, cos 2θ, sin 2θ, width (H, W each)

H and W must be multiples of 4. Parameters: 1 900 964 with C = 32 (the original's width) and
121 772 with C = 8, the default here: on the 2-core CPU a 224×224 image takes ~26 ms at C = 8,
~60 ms at C = 12 and ~143 ms at C = 16 (the 9×9 convolutions at full resolution dominate), and
the target is ≤ 50 ms. Train wider (``--channels 32``) where latency does not matter. Those two
9×9 layers (4 → C and C → C channels) are computed on 2×2 pixel blocks (``blocked_conv``: the
same sums, as a 5×5 convolution on 4× the channels, where XLA's CPU convolution is far more
efficient), and the two stride-2 transposed convolutions without the zeros they insert
between input pixels (``subpixel_conv_transpose``: one 3×3 convolution to the four output
phases): the forward pass is about 2× faster than with plain ``nn.Conv`` /
``nn.ConvTranspose``, same parameters (``python experiments/bench_models.py`` prints the
two side by side).

Targets (``grasp_targets``): for every labelled rectangle (x, y, θ, w, h) — centre, closing-axis
angle, opening width along that axis, jaw size across it, image pixels — the pixels of its
centre third along the closing axis (|a| ≤ w/6, |b| ≤ h/2) get quality 1, cos 2θ, sin 2θ and
w / width_scale; where rectangles overlap the later one wins (as in the original).
``postprocess`` smooths the maps (Gaussian σ = 2 on quality and angle, 1 on width), takes local
maxima of quality at least ``min_distance`` apart and above ``threshold``, and ranks them.
The rectangle metric for evaluation is ``hybgrax.rectangles.rectangle_match`` (exact IoU).

Conventions (DESIGN.md): x = column, y = row (down); θ in radians, counter-clockwise as seen in
the image, the closing axis of a parallel gripper; a grasp is symmetric under θ → θ + π, hence
the cos 2θ / sin 2θ encoding. The width head predicts the opening width in units of
``WIDTH_SCALE`` = 150 px *at the training scale* (the original's constant), and
``postprocess`` multiplies by the same constant whatever the input's size. The network is
fully convolutional, so it runs on an image of any size **at the scale it was trained at**
(ours: 2 mm per pixel, trained on 112 px centre crops, run on whole 224 px images); an image
at another scale must be resized to it first (the Jacquard loader resizes 1024 → 224, which
is the scale the widths are learnt in). An earlier version divided by the input's side,
which silently doubled every width when a model trained on 112 px crops ran on a 224 px
image (rectangle accuracy 98 % on crops, 1.5 % on whole images).

Inputs are preprocessed inside the model: RGB uint8 [0, 255] (or float [0, 1]) minus 0.5;
depth in metres minus its image mean, clipped to ±1 (the original's normalisation).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

__all__ = ["WIDTH_SCALE", "GRConvNetConfig", "GRConvNet", "preprocess_image", "GraspPeaks",
           "rect_mask", "grasp_targets", "postprocess", "config_from_params"]


@dataclasses.dataclass(frozen=True)
class GRConvNetConfig:
    """Attributes: channels: C; res_blocks: residual blocks at 4C (the original: 5)."""

    channels: int = 8
    res_blocks: int = 5

    def to_dict(self) -> dict:
        """A JSON-able dict (the inverse of ``from_dict``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "GRConvNetConfig":
        """From a ``to_dict`` dict."""
        return cls(**d)


def preprocess_image(rgb, depth):
    """(B,H,W,3) uint8 or float [0,1] RGB and (B,H,W) depth in metres → (B,H,W,4) float32."""
    if jnp.issubdtype(rgb.dtype, jnp.integer):
        rgb = rgb.astype(jnp.float32) / 255.0
    rgb = rgb.astype(jnp.float32) - 0.5
    d = depth.astype(jnp.float32)
    d = jnp.clip(d - jnp.mean(d, axis=(-2, -1), keepdims=True), -1.0, 1.0)
    return jnp.concatenate([rgb, d[..., None]], axis=-1)


def _blocked_kernel(kernel, b: int):
    """(k, k, Ci, Co) kernel of a stride-1 'SAME' convolution → the (U, U, b²Ci, b²Co) kernel
    of the same convolution on b×b pixel blocks (``blocked_conv``), U = 2⌈(k//2)/b⌉ + 1."""
    r = kernel.shape[0] // 2
    reach = -(-r // b)
    taps = np.zeros((2 * reach + 1, b, b), np.int64)  # [block offset u, input pos, output pos]
    inside = np.zeros(taps.shape, bool)
    for ui, u in enumerate(range(-reach, reach + 1)):
        for i in range(b):
            for o in range(b):
                a = b * u + i - o  # the tap that carries input pos i of block u to output pos o
                taps[ui, i, o], inside[ui, i, o] = a + r, -r <= a <= r
    big = kernel[taps[:, None, :, None, :, None], taps[None, :, None, :, None, :]]
    big = jnp.where((inside[:, None, :, None, :, None] & inside[None, :, None, :, None, :])
                    [..., None, None], big, 0)  # (U, U, i_r, i_c, o_r, o_c, Ci, Co)
    u = big.shape[0]
    ci, co = kernel.shape[2:]
    return big.transpose(0, 1, 2, 3, 6, 4, 5, 7).reshape(u, u, b * b * ci, b * b * co)


def blocked_conv(x, kernel, b: int = 2):
    """A stride-1 'SAME' convolution (cross-correlation, as ``nn.Conv``) computed on b×b
    pixel blocks: the image becomes (H/b, W/b, b²·Ci) and the kernel a smaller one on b²·Ci →
    b²·Co channels (``_blocked_kernel``; the taps outside the original kernel are zeros).

    The same sums in another order (float32 rounding apart), but XLA's CPU convolution is
    several times faster per multiply-add with 16–32 channels than with GR-ConvNet's 4–8:
    the two 9×9 layers at full resolution take about half the time (module docstring).

    Args:
      x: (B, H, W, Ci) float32, H and W multiples of b. kernel: (k, k, Ci, Co), k odd.

    Returns:
      (B, H, W, Co) float32.
    """
    n, h, w, ci = x.shape
    co = kernel.shape[-1]
    xb = x.reshape(n, h // b, b, w // b, b, ci).transpose(0, 1, 3, 2, 4, 5)
    y = jax.lax.conv_general_dilated(
        xb.reshape(n, h // b, w // b, b * b * ci), _blocked_kernel(kernel, b), (1, 1), "SAME",
        dimension_numbers=("NHWC", "HWIO", "NHWC"))
    return y.reshape(n, h // b, w // b, b, b, co).transpose(0, 1, 3, 2, 4, 5).reshape(n, h, w, co)


def subpixel_conv_transpose(x, kernel, s: int = 2):
    """``nn.ConvTranspose(strides=(s, s), padding="SAME")`` (kernel not flipped, as flax has
    it) computed without the zeros it inserts between input pixels: each of the s² output
    phases is a small correlation of the input, and one convolution computes all of them as
    s²·Co channels, which are then interleaved (depth to space).

    The transposed form correlates the s-fold dilated input, so (s² − 1)/s² of its
    multiply-adds are with inserted zeros; here only the taps that meet input pixels remain
    (plus zeros where the phases' windows differ in length). Same sums, float32 rounding
    apart: GR-ConvNet's two stride-2 up-sampling layers take about half the time.

    Args:
      x: (B, H, W, Ci) float32. kernel: (k, k, Ci, Co).

    Returns:
      (B, s·H, s·W, Co) float32.
    """
    big, lo = _subpixel_kernel(kernel, s)
    u = big.shape[0]
    n, h, w, _ = x.shape
    co = kernel.shape[-1]
    xp = jnp.pad(x, ((0, 0), (-lo, u - 1 + lo), (-lo, u - 1 + lo), (0, 0)))
    y = jax.lax.conv_general_dilated(xp, big, (1, 1), "VALID",
                                     dimension_numbers=("NHWC", "HWIO", "NHWC"))
    y = y.reshape(n, h, w, s, s, co).transpose(0, 1, 3, 2, 4, 5)
    return y.reshape(n, s * h, s * w, co)


def _subpixel_kernel(kernel, s: int):
    """(k, k, Ci, Co) kernel of a stride-s 'SAME' transposed convolution → the (U, U, Ci,
    s²·Co) kernel of ``subpixel_conv_transpose`` (one gather through a NumPy tap table, as
    ``_blocked_kernel``), and ``lo``, the input offset of its first row / column.

    Output s·q + r takes input q + d through tap j when j ≡ pad − r (mod s), d = (r + j −
    pad) / s, ``pad`` being lax.conv_transpose's 'SAME' front padding of the dilated input."""
    k = kernel.shape[0]
    pad = k - 1 if s > k - 1 else -(-(k + s - 2) // 2)
    offs = [(r, j, (r + j - pad) // s) for r in range(s) for j in range(k)
            if (r + j - pad) % s == 0]
    lo = min(d for *_, d in offs)
    u = max(d for *_, d in offs) - lo + 1
    taps = np.zeros((u, s), np.int64)  # [window offset, output phase] → tap
    inside = np.zeros((u, s), bool)
    for r, j, d in offs:
        taps[d - lo, r], inside[d - lo, r] = j, True
    big = kernel[taps[:, None, :, None], taps[None, :, None, :]]  # (U, U, s, s, Ci, Co)
    big = jnp.where((inside[:, None, :, None] & inside[None, :, None, :])[..., None, None],
                    big, 0)
    ci, co = kernel.shape[2:]
    return big.transpose(0, 1, 4, 2, 3, 5).reshape(u, u, ci, s * s * co), lo


class _SameParamsConv(nn.Module):
    """A convolution layer with ``nn.Conv`` / ``nn.ConvTranspose``'s parameters, names and
    initialisers (so checkpoints and initial weights are unchanged), computed by ``fn(x,
    kernel)``: ``blocked_conv`` for a stride-1 'SAME' layer (for stride 1 ``nn.Conv`` and
    ``nn.ConvTranspose`` are the same map), ``subpixel_conv_transpose`` for a stride-2
    transposed one."""

    features: int
    kernel: int
    fn: Callable

    @nn.compact
    def __call__(self, x):
        k = self.param("kernel", nn.initializers.lecun_normal(),
                       (self.kernel, self.kernel, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        return self.fn(x.astype(jnp.float32), k) + bias


class _ConvBN(nn.Module):
    features: int
    kernel: int
    stride: int = 1
    transpose: bool = False
    relu: bool = True
    blocked: bool = True

    @nn.compact
    def __call__(self, x, train: bool):
        k, s = (self.kernel, self.kernel), (self.stride, self.stride)
        if self.blocked and self.stride == 1 and self.kernel >= 7:  # the full-resolution 9×9s
            x = _SameParamsConv(self.features, self.kernel, blocked_conv, name="conv")(x)
        elif self.blocked and self.transpose and self.stride == 2:  # the up-sampling layers
            x = _SameParamsConv(self.features, self.kernel, subpixel_conv_transpose,
                                name="conv")(x)
        elif self.transpose:
            x = nn.ConvTranspose(self.features, k, strides=s, padding="SAME", name="conv")(x)
        else:
            x = nn.Conv(self.features, k, strides=s, padding="SAME", name="conv")(x)
        x = nn.BatchNorm(use_running_average=not train, momentum=0.9, name="bn")(x)
        return nn.relu(x) if self.relu else x


class _Residual(nn.Module):
    features: int

    @nn.compact
    def __call__(self, x, train: bool):
        y = _ConvBN(self.features, 3)(x, train)
        y = _ConvBN(self.features, 3, relu=False)(y, train)
        return x + y


class GRConvNet(nn.Module):
    """``__call__(rgb, depth, train) -> dict`` of (B, H, W) float32 maps.

    Keys: ``quality``, ``cos``, ``sin`` (of 2θ) and ``width`` (opening width / WIDTH_SCALE).
    Variables: ``params`` and ``batch_stats`` (BatchNorm; ``mutable=["batch_stats"]`` when
    training).
    """

    config: GRConvNetConfig = GRConvNetConfig()
    blocked: bool = True  # 9×9s by ``blocked_conv``, stride-2 transposed convs by
    #                       ``subpixel_conv_transpose`` (False: plain flax layers, to compare)

    @nn.compact
    def __call__(self, rgb, depth, train: bool = False):
        c = self.config.channels
        h, w = rgb.shape[-3:-1]
        if h % 4 or w % 4 or depth.shape[-2:] != (h, w):
            raise ValueError(f"GR-ConvNet needs H, W multiples of 4 and matching depth, got "
                             f"rgb {rgb.shape}, depth {depth.shape}")
        x = preprocess_image(rgb, depth)
        x = _ConvBN(c, 9, blocked=self.blocked)(x, train)
        x = _ConvBN(2 * c, 4, 2)(x, train)
        x = _ConvBN(4 * c, 4, 2)(x, train)
        for _ in range(self.config.res_blocks):
            x = _Residual(4 * c)(x, train)
        x = _ConvBN(2 * c, 4, 2, transpose=True)(x, train)
        x = _ConvBN(c, 4, 2, transpose=True)(x, train)
        x = _ConvBN(c, 9, 1, transpose=True, blocked=self.blocked)(x, train)
        heads = nn.Conv(4, (2, 2), padding="SAME", name="heads")(x)
        return {k: heads[..., i] for i, k in enumerate(("quality", "cos", "sin", "width"))}


def config_from_params(variables) -> GRConvNetConfig:
    """The architecture a GR-ConvNet variable tree was built with."""
    p = variables.get("params", variables)
    c = int(p["_ConvBN_0"]["conv"]["kernel"].shape[-1])
    return GRConvNetConfig(channels=c, res_blocks=sum(k.startswith("_Residual_") for k in p))


@struct.dataclass
class GraspPeaks:
    """Ranked grasps, best first; arrays are (..., n).

    x, y: pixel column / row; theta: radians (DESIGN.md), in (-π/2, π/2]; width: opening width
    px; height: jaw size px (= width / 2, as in the original); quality: smoothed quality;
    valid: False for slots without a local maximum above the threshold.
    """

    x: jnp.ndarray
    y: jnp.ndarray
    theta: jnp.ndarray
    width: jnp.ndarray
    height: jnp.ndarray
    quality: jnp.ndarray
    valid: jnp.ndarray


def rect_mask(rects, shape, along_fraction=1.0):
    """Pixels inside rotated rectangles.

    Args:
      rects: (R, 5) float32 (x, y, θ, w, h).
      shape: static (H, W).
      along_fraction: keep |a| ≤ fraction·w/2 along the closing axis (1/3 for targets).

    Returns:
      (R, H, W) bool, decided at pixel centres.
    """
    rects = jnp.asarray(rects, jnp.float32)
    ys, xs = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
    x, y, th, w, h = (rects[:, i, None, None] for i in range(5))
    dx, dy = xs - x, ys - y
    a = dx * jnp.cos(th) - dy * jnp.sin(th)  # along the closing axis (cos θ, -sin θ)
    b = dx * jnp.sin(th) + dy * jnp.cos(th)  # across it
    return (jnp.abs(a) <= along_fraction * w / 2) & (jnp.abs(b) <= h / 2)


WIDTH_SCALE = 150.0


def grasp_targets(rects, valid, shape, width_scale: float = WIDTH_SCALE):
    """Training maps from labelled rectangles (one image; vmap for batches).

    Args:
      rects: (R, 5) float32 (x, y, θ, w, h) image px / radians. valid: (R,) bool.
      shape: static (H, W). width_scale: px per unit of the width map.

    Returns:
      dict of (H, W) float32: quality, cos, sin, width.
    """
    rects = jnp.asarray(rects, jnp.float32)
    inside = rect_mask(rects, shape, 1.0 / 3.0) & jnp.asarray(valid)[:, None, None]
    r = rects.shape[0]
    order = jnp.where(inside, jnp.arange(1, r + 1)[:, None, None], 0)
    idx = jnp.argmax(order, axis=0)
    hit = jnp.any(inside, axis=0)
    th, w = rects[idx, 2], rects[idx, 3]
    z = jnp.zeros(shape, jnp.float32)
    return {"quality": hit.astype(jnp.float32), "cos": jnp.where(hit, jnp.cos(2 * th), z),
            "sin": jnp.where(hit, jnp.sin(2 * th), z),
            "width": jnp.where(hit, w / width_scale, z)}


def _smoothing_matrix(n: int, sigma: float) -> np.ndarray:
    """(n, n) A with (A @ v) = v edge-padded by r = int(4σ + 0.5), convolved with the
    normalised Gaussian of ±r taps, cropped back to n (scipy's ``mode="nearest"``)."""
    radius = int(4 * sigma + 0.5)
    t = np.arange(-radius, radius + 1)
    k = np.exp(-0.5 * (t / sigma) ** 2)
    k /= k.sum()
    a = np.zeros((n, n))
    rows = np.arange(n)[:, None]
    np.add.at(a, (np.broadcast_to(rows, (n, t.size)), np.clip(rows + t, 0, n - 1)),
              np.broadcast_to(k, (n, t.size)))
    return a.astype(np.float32)


def _gaussian(img, sigma: float):
    """Separable Gaussian smoothing with edge padding, as two matrix products (a vmapped
    ``jnp.convolve`` cost ~2 ms per 224×224 map on the 2-core CPU; this ~0.5 ms)."""
    h, w = img.shape
    return _smoothing_matrix(h, sigma) @ img @ _smoothing_matrix(w, sigma).T


def postprocess(maps, *, n: int = 5, min_distance: int = 5, threshold: float = 0.2,
                sigmas=(2.0, 2.0, 1.0), width_scale: float = WIDTH_SCALE,
                exclude_border: int | None = None) -> GraspPeaks:
    """Ranked grasps from one image's maps (vmap for batches).

    Args:
      maps: dict of (H, W) float32: quality, cos, sin, width (the model's output or targets).
      n: static number of grasps. min_distance: static peak separation (px, Chebyshev).
      threshold: smallest smoothed quality of a peak. sigmas: Gaussian σ for quality, angle,
        width. width_scale: px per unit of the width map (as in ``grasp_targets``).
      exclude_border: static; no peak within this many pixels of the image border (the
        original's ``peak_local_max`` excludes ``min_distance`` by default: border peaks are
        artefacts of the padding, off the object on real images). None = ``min_distance``;
        0 keeps them.

    Returns:
      GraspPeaks with (n,) arrays; width in px (map × width_scale).
    """
    q = _gaussian(maps["quality"], sigmas[0])
    c, s = _gaussian(maps["cos"], sigmas[1]), _gaussian(maps["sin"], sigmas[1])
    wd = _gaussian(maps["width"], sigmas[2]) * width_scale
    win = 2 * min_distance + 1
    # a square window's max is separable: win × 1 then 1 × win (equal; 0.3 ms instead of
    # 6.9 ms for an 11 × 11 window on a 224 × 224 map on the 2-core CPU)
    local_max = jax.lax.reduce_window(q, -jnp.inf, jax.lax.max, (win, 1), (1, 1), "SAME")
    local_max = jax.lax.reduce_window(local_max, -jnp.inf, jax.lax.max, (1, win), (1, 1), "SAME")
    peak = (q >= local_max) & (q > threshold)
    b = min_distance if exclude_border is None else int(exclude_border)
    if b > 0:
        h, w = q.shape
        rows, cols = jnp.arange(h)[:, None], jnp.arange(w)[None, :]
        peak &= (rows >= b) & (rows < h - b) & (cols >= b) & (cols < w - b)
    score, flat = jax.lax.top_k(jnp.where(peak, q, -jnp.inf).reshape(-1), n)
    yy, xx = flat // q.shape[1], flat % q.shape[1]
    theta = 0.5 * jnp.arctan2(s.reshape(-1)[flat], c.reshape(-1)[flat])
    width = wd.reshape(-1)[flat]
    return GraspPeaks(x=xx.astype(jnp.float32), y=yy.astype(jnp.float32), theta=theta, width=width,
                  height=width / 2, quality=q.reshape(-1)[flat], valid=jnp.isfinite(score))

