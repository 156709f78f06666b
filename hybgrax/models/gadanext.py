"""GAdaNext (paper §IV-B): scores (θ, w) candidates of a gripper on a 64×64 RGB-D patch.

Each candidate enters as a rendered *gripper mask* (one channel: 1 on the open footprint
O(θ, w), 0.5 where the fingers only sweep while closing, C(θ, w) \\ O(θ, w), 0 elsewhere; see
``gripper_mask_channel``), so one network serves any gripper. The output is one logit per
candidate: "is this (θ, w) a weak-label positive".

Architecture (``GAdaNextConfig()`` defaults, C = ``dim`` = 32, S = 64, H = ``head_hidden``)::

    RGB   (S,S,3) ─ patchify 4×4/4 → C, LN ─┐
    depth (S,S,1) ─ patchify 4×4/4 → C, LN ─┴ + ─ 2 ConvNeXt blocks (16×16×C) ── f16 ─┐
                                                 LN, 2×2/2 conv → 2C                   │
                                                 2 ConvNeXt blocks (8×8×2C) ── f8      │
                     trunk = f16 + Dense_C(nearest-upsample×2(f8))  ◄──────────────────┘
    per candidate k:
    gripper mask (S,S,1) ─ patchify 4×4/4 → H0 = m_k           (the mask's own shallow stem)
    h_k = GELU(Dense_H0(LN(trunk)) + m_k) ─ Dense_H1, GELU     (16×16 cells, late fusion)
        ─ [mean-pool ‖ max-pool over cells] (2·H1) ─ Dense → logit_k

A ConvNeXt block is: 7×7 depthwise conv → LayerNorm → Dense(4C) → GELU → Dense(C) → layer
scale γ → residual add (Liu et al. 2022; the paper's Fig. 4a). The RGB-D trunk runs once per
patch; per candidate only the mask stem and a two-layer pointwise MLP over the 16×16 cells run
(≈0.8 M multiply-adds), so scoring K candidates costs one trunk plus K small heads, not K full
networks. The head's first layer acts on [trunk ‖ mask features] and is split into its two
halves, so the trunk half is computed once. (A full 16×16 ConvNeXt block per candidate
measured ~180 ms for 158 candidates on the 2-core CPU; this head ~9 ms.) Mean pooling
measures overlap, max pooling lets one colliding cell veto a candidate.

Parameters with the defaults: 111 041 (``count_params``; checked in tests).

``arch="paper"`` is the paper's network instead (Fig. 4a and the authors' code): the gripper
mask is a fifth input channel beside RGB-D, and the whole ConvNeXt trunk above (one 4×4/4
patchify stem on the 5 channels, the same two stages) runs once *per candidate*, its 8×8 stage
mean-pooled, LayerNorm, Dense → logit. ``encode`` then only preprocesses the patch, and
``score`` does all the work. Same interface, so training, prediction and the pipeline take
either; it costs K full networks per patch (the measured trade-off is in the model card).

Inputs are preprocessed inside the model: RGB uint8 [0, 255] (or float [0, 1]) → [-0.5, 0.5];
depth in metres → (d - mean(d)) · 10, clipped to ±3 (a 10 cm step is 1.0), per patch.
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["GAdaNextConfig", "GAdaNext", "ConvNeXtBlock", "gripper_mask_channel",
           "preprocess_patch", "count_params", "config_from_params", "random_params",
           "MASK_OPEN", "MASK_SWEEP", "ARCHS"]

MASK_OPEN = 1.0
MASK_SWEEP = 0.5
ARCHS = ("head", "paper")


@dataclasses.dataclass(frozen=True)
class GAdaNextConfig:
    """Static architecture of GAdaNext (hashable: used as a Flax attribute and jit static arg).

    Attributes:
      dim: C, channels at 16×16 (stage 2 has 2C).
      depths: ConvNeXt blocks in the trunk's two stages.
      head_hidden: widths of the per-candidate pointwise MLP (first = mask-stem channels).
      mlp_ratio: inverted-bottleneck expansion in the trunk's ConvNeXt blocks.
      kernel: depthwise kernel size.
      patch: patchify stem size and stride (S must be divisible by 2·patch).
      size: patch side S.
      layer_scale_init: initial γ (ConvNeXt uses 1e-6 for deep nets; this net is shallow and
        trained on short schedules, so γ starts at 0.1).
      arch: ``"head"`` (ours: the trunk once per patch, a small head per candidate) or
        ``"paper"`` (the whole trunk per candidate on RGB-D + mask; module docstring).
    """

    dim: int = 32
    depths: tuple = (2, 2)
    head_hidden: tuple = (64, 32)
    mlp_ratio: int = 4
    kernel: int = 7
    patch: int = 4
    size: int = 64
    layer_scale_init: float = 0.1
    arch: str = "head"

    def __post_init__(self):
        if self.arch not in ARCHS:
            raise ValueError(f"GAdaNext arch must be one of {', '.join(ARCHS)}, got "
                             f"{self.arch!r}")

    def to_dict(self) -> dict:
        """A JSON-able dict (tuples as lists; the inverse of ``from_dict``)."""
        d = dataclasses.asdict(self)
        d["depths"] = list(self.depths)
        d["head_hidden"] = list(self.head_hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "GAdaNextConfig":
        """From a ``to_dict`` dict (missing ``depths`` / ``head_hidden`` take the defaults)."""
        d = dict(d)
        d["depths"] = tuple(d.get("depths", cls.depths))
        d["head_hidden"] = tuple(d.get("head_hidden", cls.head_hidden))
        return cls(**d)


def gripper_mask_channel(open_mask, sweep_mask):
    """The one-channel candidate encoding: 1 on O, 0.5 on C \\ O, 0 elsewhere.

    Args:
      open_mask, sweep_mask: (..., S, S) bool (``hybgrax.render.render_pose``).

    Returns:
      (..., S, S) float32.
    """
    return jnp.where(open_mask, MASK_OPEN, jnp.where(sweep_mask, MASK_SWEEP, 0.0)).astype(
        jnp.float32)


def preprocess_patch(rgb, depth):
    """RGB (B,S,S,3) uint8 [0,255] or float [0,1] and depth (B,S,S) metres → (B,S,S,3), (B,S,S,1)."""
    if jnp.issubdtype(rgb.dtype, jnp.integer):
        rgb = rgb.astype(jnp.float32) / 255.0
    rgb = rgb.astype(jnp.float32) - 0.5
    d = depth.astype(jnp.float32)
    d = jnp.clip((d - jnp.mean(d, axis=(-2, -1), keepdims=True)) * 10.0, -3.0, 3.0)
    return rgb, d[..., None]


class ConvNeXtBlock(nn.Module):
    """7×7 depthwise conv, LayerNorm, Dense(r·C), GELU, Dense(C), layer scale, residual."""

    dim: int
    mlp_ratio: int = 4
    kernel: int = 7
    layer_scale_init: float = 0.1

    @nn.compact
    def __call__(self, x):  # (..., H, W, C)
        k = self.kernel
        y = nn.Conv(self.dim, (k, k), padding="SAME", feature_group_count=self.dim,
                    name="dwconv")(x)
        y = nn.LayerNorm(epsilon=1e-6, name="norm")(y)
        y = nn.Dense(self.dim * self.mlp_ratio, name="pw1")(y)
        y = nn.gelu(y)
        y = nn.Dense(self.dim, name="pw2")(y)
        gamma = self.param("gamma", nn.initializers.constant(self.layer_scale_init), (self.dim,))
        return x + gamma * y


class _Stem(nn.Module):
    dim: int
    patch: int

    @nn.compact
    def __call__(self, x):
        p = self.patch
        x = nn.Conv(self.dim, (p, p), strides=(p, p), padding="VALID", name="patchify")(x)
        return nn.LayerNorm(epsilon=1e-6, name="norm")(x)


class GAdaNext(nn.Module):
    """See the module docstring. ``__call__(rgb, depth, masks) -> (B, K) logits``."""

    config: GAdaNextConfig = GAdaNextConfig()

    def setup(self):
        """Build the submodules of ``config.arch``; a ValueError for an inconsistent config."""
        c = self.config
        if c.size % (2 * c.patch):
            raise ValueError(f"patch size {c.size} must be divisible by 2*patch={2 * c.patch}")
        if len(c.depths) != 2 or not c.head_hidden:
            raise ValueError(f"need depths=(d1, d2) and a non-empty head_hidden, got {c}")
        blk = lambda d, r, n: ConvNeXtBlock(d, r, c.kernel, c.layer_scale_init, name=n)
        self.stage1 = [blk(c.dim, c.mlp_ratio, f"stage1_{i}") for i in range(c.depths[0])]
        self.down_norm = nn.LayerNorm(epsilon=1e-6)
        self.down = nn.Conv(2 * c.dim, (2, 2), strides=(2, 2), padding="VALID")
        self.stage2 = [blk(2 * c.dim, c.mlp_ratio, f"stage2_{i}") for i in range(c.depths[1])]
        if c.arch == "paper":
            self.stem = _Stem(c.dim, c.patch)  # on RGB-D + the candidate's mask, 5 channels
            self.pool_norm = nn.LayerNorm(epsilon=1e-6)
            self.logit = nn.Dense(1)
            return
        self.rgb_stem = _Stem(c.dim, c.patch)
        self.depth_stem = _Stem(c.dim, c.patch)
        self.context = nn.Dense(c.dim)
        h = c.head_hidden
        self.mask_stem = nn.Conv(h[0], (c.patch, c.patch), strides=(c.patch, c.patch),
                                 padding="VALID")
        self.head_norm = nn.LayerNorm(epsilon=1e-6)
        self.head_in = nn.Dense(h[0], use_bias=False)
        self.head = [nn.Dense(n) for n in h[1:]]
        self.logit = nn.Dense(1)

    def encode(self, rgb, depth):
        """RGB-D trunk, once per patch.

        Args:
          rgb: (B, S, S, 3) uint8 or float [0, 1]. depth: (B, S, S) float32 metres.

        Returns:
          (B, S/p, S/p, C) float32 features.
        """
        rgb, d = preprocess_patch(rgb, depth)
        if self.config.arch == "paper":  # the trunk needs the candidate: (B, S, S, 4) inputs
            return jnp.concatenate([rgb, d], axis=-1)
        x = self.rgb_stem(rgb) + self.depth_stem(d)
        x, y = self._stages(x)
        y = jnp.repeat(jnp.repeat(y, 2, axis=-3), 2, axis=-2)
        return x + self.context(y)

    def _stages(self, x):
        for b in self.stage1:
            x = b(x)
        y = self.down(self.down_norm(x))
        for b in self.stage2:
            y = b(y)
        return x, y

    def _score_paper(self, inputs, masks):
        b, k = masks.shape[:2]
        x = jnp.concatenate([jnp.broadcast_to(inputs[:, None], (b, k) + inputs.shape[1:]),
                             masks[..., None].astype(jnp.float32)], axis=-1)
        _, y = self._stages(self.stem(x.reshape(b * k, *x.shape[2:])))
        pooled = self.pool_norm(jnp.mean(y, axis=(1, 2)))
        return self.logit(pooled)[:, 0].reshape(b, k)

    def score(self, features, masks):
        """Per-candidate head.

        Args:
          features: (B, h, w, C) from ``encode`` (``arch="paper"``: its (B, S, S, 4) inputs).
          masks: (B, K, S, S) float32 gripper-mask channels (``gripper_mask_channel``).

        Returns:
          (B, K) float32 logits.
        """
        if self.config.arch == "paper":
            return self._score_paper(features, masks)
        b, k = masks.shape[:2]
        m = self.mask_stem(masks.reshape(b * k, *masks.shape[2:], 1).astype(jnp.float32))
        m = m.reshape(b, k, *m.shape[1:])  # (B, K, h, w, H0)
        x = nn.gelu(self.head_in(self.head_norm(features))[:, None] + m)
        for dense in self.head:
            x = nn.gelu(dense(x))
        pooled = jnp.concatenate([jnp.mean(x, axis=(2, 3)), jnp.max(x, axis=(2, 3))], axis=-1)
        return self.logit(pooled)[..., 0]

    def __call__(self, rgb, depth, masks):
        """(B,S,S,3), (B,S,S), (B,K,S,S) → (B, K) logits."""
        return self.score(self.encode(rgb, depth), masks)


def count_params(params) -> int:
    """Total number of scalars in a parameter pytree."""
    return int(sum(np.prod(np.shape(v)) for v in jax.tree.leaves(params)))


def random_params(config: GAdaNextConfig, seed: int = 0):
    """Untrained parameters of ``GAdaNext(config)`` from ``jax.random.key(seed)``: the
    random-weight control of the evaluations (``experiments/eval_models.py --untrained``, the
    ``gadanext-random`` physics method, ``tests/test_shipped.py``)."""
    s = config.size
    return GAdaNext(config).init(jax.random.key(seed), jnp.zeros((1, s, s, 3), jnp.uint8),
                                 jnp.zeros((1, s, s)), jnp.zeros((1, 1, s, s)))["params"]


def config_from_params(variables) -> GAdaNextConfig:
    """The architecture a GAdaNext parameter tree was built with (``size`` assumed 64)."""
    p = variables.get("params", variables)
    paper = "stem" in p
    kern = p["stem" if paper else "rgb_stem"]["patchify"]["kernel"]  # (p, p, 5 or 3, C)
    if paper:
        hidden = list(GAdaNextConfig.head_hidden)
    else:
        hidden = [int(p["mask_stem"]["kernel"].shape[-1])]
        hidden += [int(p[f"head_{i}"]["kernel"].shape[-1]) for i in range(len(p))
                   if f"head_{i}" in p]
    blk = p["stage1_0"] if "stage1_0" in p else None
    return GAdaNextConfig(arch="paper" if paper else "head",
        dim=int(kern.shape[-1]),
        depths=(sum(k.startswith("stage1_") for k in p), sum(k.startswith("stage2_") for k in p)),
        head_hidden=tuple(hidden),
        mlp_ratio=(int(blk["pw1"]["kernel"].shape[-1]) // int(kern.shape[-1]) if blk
                   else GAdaNextConfig.mlp_ratio),
        kernel=int(blk["dwconv"]["kernel"].shape[0]) if blk else GAdaNextConfig.kernel,
        patch=int(kern.shape[0]))
