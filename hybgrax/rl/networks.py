"""Actor-critic networks for DRLR: a patchify MLP (default) and a small CNN (for comparison).

The observation is the environment's ``(64, 64, 3) uint8`` frame stack (``hybgrax.rl.env``):
frame k holds ``object + 2 * gripper`` per pixel. The first layer sees gripper and object ∩ gripper
planes directly (collisions), instead of having to learn an AND of two bits from the codes.

Why patchify by default: on this 2-core CPU the gradient of ``nn.Conv`` inside ``lax.scan`` (which
is where PPO's update runs) is far slower than the same convolution outside a scan, while a
"patchify" layer written as reshape + ``nn.Dense`` has no such penalty
(``experiments/bench_drlr_net.py`` measures both; figures in experiments/README.md, DRLR).
The patch net: 8-row strips → Dense (per strip, shared) → flatten → Dense → heads.
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from hybgrax.models.gadanext import count_params  # the one definition, re-exported here

__all__ = ["frame_features", "PatchActorCritic", "ConvActorCritic", "make_network",
           "NETWORKS", "count_params"]

NUM_ACTIONS = 4


def frame_features(obs):
    """Decode frame codes into float planes.

    Args:
      obs: (..., S, S, 3) uint8, codes ``object + 2 * gripper`` (oldest frame first).

    Returns:
      (..., S, S, 5) float32: object, gripper at t−2, t−1, t, object ∩ gripper at t.
    """
    obs = jnp.asarray(obs).astype(jnp.uint8)
    obj = obs[..., 2] & 1
    grip = obs >> 1
    overlap = obj & grip[..., 2]
    planes = jnp.concatenate([obj[..., None], grip, overlap[..., None]], axis=-1)
    return planes.astype(jnp.float32)


class _Heads(nn.Module):
    @nn.compact
    def __call__(self, h):
        logits = nn.Dense(NUM_ACTIONS, kernel_init=nn.initializers.orthogonal(0.01))(h)
        value = nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0))(h)[..., 0]
        return logits, value


class PatchActorCritic(nn.Module):
    """Patchify actor-critic (shared trunk), written as reshape + Dense only.

    Patches are strips of ``strip`` full rows (8 × 64 px by default): reshaping the row-major
    observation into strips is free, whereas square patches need a transpose whose minor
    dimension is the 3 frames — on CPU that transpose and any per-pixel work on a (…, 3) or
    (…, 5) minor axis cost more than the matrix products themselves (measured, see
    experiments/README.md, DRLR). Each strip is embedded from three planes that are cheap on the
    interleaved layout: the code c, gripper (c ≥ 2) and object ∩ gripper (c = 3), for all three
    frames; their span contains the object plane (c − 2·gripper).

    Attributes:
      strip: rows per patch (divides S). embed: features per patch. hidden: last dense layer.

    Call: obs (B, S, S, 3) uint8 → logits (B, 4) float32, value (B,) float32.
    """

    strip: int = 8
    embed: int = 32
    hidden: int = 256

    @nn.compact
    def __call__(self, obs):
        b, s = obs.shape[0], obs.shape[1]
        if s % self.strip:
            raise ValueError(f"strip {self.strip} must divide the patch size {s}")
        x = obs.reshape(b, s // self.strip, self.strip * s * obs.shape[-1]).astype(jnp.float32)
        grip = (x >= 2).astype(jnp.float32)
        both = (x >= 3).astype(jnp.float32)
        h = (nn.Dense(self.embed, name="embed_code")(x)
             + nn.Dense(self.embed, use_bias=False, name="embed_grip")(grip)
             + nn.Dense(self.embed, use_bias=False, name="embed_both")(both))
        h = nn.gelu(h).reshape(b, -1)
        h = nn.relu(nn.Dense(self.hidden)(h))
        return _Heads()(h)


class ConvActorCritic(nn.Module):
    """NatureCNN-style actor-critic (SB3's ``CnnPolicy`` trunk), for comparison.

    Call: obs (B, S, S, 3) uint8 → logits (B, 4) float32, value (B,) float32.
    """

    hidden: int = 256

    @nn.compact
    def __call__(self, obs):
        x = frame_features(obs)
        x = nn.relu(nn.Conv(32, (8, 8), strides=(4, 4), padding="VALID")(x))
        x = nn.relu(nn.Conv(64, (4, 4), strides=(2, 2), padding="VALID")(x))
        x = nn.relu(nn.Conv(64, (3, 3), strides=(1, 1), padding="VALID")(x))
        x = x.reshape(x.shape[0], -1)
        h = nn.relu(nn.Dense(self.hidden)(x))
        return _Heads()(h)


NETWORKS = {"patch": PatchActorCritic, "conv": ConvActorCritic}


def make_network(name: str = "patch", **kwargs) -> nn.Module:
    """``patch`` (default) or ``conv``; kwargs go to the module."""
    if name not in NETWORKS:
        raise ValueError(f"unknown network {name!r}; choose one of {', '.join(NETWORKS)}")
    return NETWORKS[name](**kwargs)


