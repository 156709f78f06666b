"""Four rules the pipeline derives from its inputs: the scale an image is brought to, the
collision margin a policy's poses get, where the camera sees bare table, and how deep a grasp
goes.

**Scale.** GR-ConvNet runs at the scale it was trained at (``TRAIN_PX_PER_M`` = 500 px per metre of
table), whatever the input's resolution: with a calibrated camera's ``input_px_per_m`` the
image is resized by ``TRAIN_PX_PER_M / input_px_per_m``; without it, by ``TRAIN_SIDE /
min(H, W)`` (Jacquard's rule: the shorter side becomes 224 px). ``HybGrasp.image_scale`` and
``HybGrasp.working_shape`` are these functions with the pipeline's ``input_px_per_m``.

**Margin.** ``default_margin_px``: the observed mask's dilation that gives every pose a 2 px
clearance in all (the ``hybgrax.pipeline`` docstring, "Margin").

**Bare table.** ``bare_table``: the pixels where the camera sees the table itself, lower above
its plane than the fingers' tips go (``tip_clearance``) or than 3σ of the sensor's noise.

**Height.** ``grasp_heights``: the height above the table the open fingers are lowered to, part
of the pipeline's answer (``RankedGrasps.height``), as a robot executes it.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from hybgrax.depth import REACH_TOLERANCE, table_noise
from hybgrax.images import MIN_IMAGE_SIDE
from hybgrax.observe import TRAIN_PX_PER_M, TRAIN_SIDE, crop_patch_jax
from hybgrax.quality import QParams
from hybgrax.render import render_fingers, render_palm

__all__ = ["MAX_WORKING_SIDE", "CLEARANCE_PX", "image_scale", "working_shape",
           "default_margin_px", "bare_table", "enclose_widths", "grasp_heights"]

MAX_WORKING_SIDE = 1024  # px a side at the training scale (2 m of table): ``working_shape``


def image_scale(shape, input_px_per_m: float | None = None) -> float:
    """Training-scale pixels per input pixel for an input of ``shape`` (H, W, ...)."""
    if input_px_per_m is not None:
        return TRAIN_PX_PER_M / float(input_px_per_m)
    return TRAIN_SIDE / float(min(shape[0], shape[1]))


def working_shape(shape, input_px_per_m: float | None = None) -> tuple[int, int]:
    """The (h, w) GR-ConvNet sees for an input of ``shape``: scaled, rounded to multiples of 4
    (the network's stride). A ValueError where that is under ``MIN_IMAGE_SIDE`` or over
    ``MAX_WORKING_SIDE`` px a side (an ``input_px_per_m`` that cannot be the camera's: at the
    training scale's 2 mm per pixel 1024 px are 2 m of table)."""
    s = image_scale(shape, input_px_per_m)
    if not math.isfinite(s * max(shape[:2])):
        raise ValueError(f"input_px_per_m={input_px_per_m!r} makes the {shape[1]}×"
                         f"{shape[0]} px image infinitely large at the training scale")
    h, w = (max(4, int(round(v * s / 4)) * 4) for v in shape[:2])
    if max(h, w) > MAX_WORKING_SIDE or min(shape[0] * s, shape[1] * s) < MIN_IMAGE_SIDE:
        raise ValueError(
            f"the {shape[1]}×{shape[0]} px image at {TRAIN_PX_PER_M / s:g} px/m would be "
            f"{_px(shape[1] * s)}×{_px(shape[0] * s)} px at the training scale "
            f"({TRAIN_PX_PER_M:g} px/m), outside [{MIN_IMAGE_SIDE}, {MAX_WORKING_SIDE}] px a "
            f"side: is the image's px per metre (--px-per-m) right?")
    return h, w


def _px(v: float) -> str:
    return f"{v:.0f}" if v < 1e7 else f"{v:.3g}"


CLEARANCE_PX = 2  # the collision clearance every pose gets, px (``default_margin_px``)


def default_margin_px(q_params: QParams) -> int:
    """The mask dilation that gives a policy's Q a 2 px collision clearance in all: 2 px when
    its Q has no margin (the paper's), none when its Q carries it (``QParams.margin = 2``, the
    labels' Q the shipped policies were trained on since 2026-12-15's fifth session). A
    dilation on top of Q's own margin counted the margin twice; on the dev objects (``python
    experiments/tune_pipeline_dev.py --trials 60 --set m1:margin_px=1 --set m0:margin_px=0``
    with the margin-Q policies) household-dev mean SR was 83.7 % at 2 px, 90.0 % at 1 and
    92.7 % at 0 (random-val 92.9 / 93.2 / 93.2 %, no collisions in any)."""
    margin = float(np.asarray(q_params.margin))
    return int(max(0, round(CLEARANCE_PX - margin)))


def bare_table(m, depth, plane):
    """(h, w) bool: where the camera sees bare table (``HybGrasp.skip_bare``'s test, item 5 of
    ``hybgrax.points``): lower above the plane than ``tip_clearance`` or than
    ``bare_sigmas`` (3) σ of the sensor's noise over the whole image
    (``hybgrax.depth.table_noise``, on every 4th pixel each way: a σ, not a map), the same
    allowance as ``grasp_heights``' enclosing test; ``bare_sigmas=0`` is ``tip_clearance``
    alone (before 2026-12-20). One noisy pixel decides, so with stereo depth (σ about 3 mm
    on the table of the shared Jacquard samples) a 3 mm threshold reads bare table as
    object at random. σ is 0 on rendered top-down depth, so there the test is
    ``tip_clearance`` alone.

    Args:
      m: the ``HybGrasp`` (tip_clearance, bare_sigmas, min_height). depth: (h, w) float32
        metres, the prepared image's. plane: its ``image_plane``.
    """
    up = plane - depth
    if m.bare_sigmas == 0:
        return up < m.tip_clearance
    coarse = up[::4, ::4]
    noise = table_noise(coarse, jnp.ones(coarse.shape, bool), min_height=m.min_height)
    return up < jnp.maximum(m.tip_clearance, m.bare_sigmas * noise)


def enclose_widths(m, depth, plane, points, theta, width):
    """Openings widened so that an enclosing grasp keeps the collision clearance where it
    closes (``HybGrasp.enclose_widen``). An enclosing grasp (``grasp_heights``) goes lower
    than the 3 cm the observed masks were made for, and its own test at that depth is the
    open fingers' footprint dilated ``enclose_margin`` (1) px over bare table: against an
    object wider below than at 3 cm (a carton under its sloping top) the fingers kept 1 px
    where the masks give 2 (``CLEARANCE_PX``). Each pose whose fingers, dilated
    ``CLEARANCE_PX``, are not all over bare table is opened by 1, 2, … ``enclose_widen`` px
    (at most ``width_max``) to the first width where they are; a pose that no such width
    clears keeps its width (and ``grasp_heights`` decides as before). Widening by at most
    2 × ``CLEARANCE_PX`` keeps the swept band between the old and the new finger faces
    inside the new footprint's dilation, so it too is bare table.

    Chosen in physics: on the dev objects (``python experiments/tune_pipeline_dev.py
    --trials 100 --set w4:enclose_widen=4``) 4 px gave 97.0 / 89.4 % mean SR (random-val /
    household-dev) against 0's 96.8 / 89.4 %, CFR 0 both; on robosuite's six grocery meshes
    seen as meshes but colliding as their 1–2.3 mm larger hulls (``experiments/README.md``,
    "Objects we did not make", with a6175b6's one line reverted) 0 px collided 7 times in
    240 trials over 2f–4f-v1 (SR 93.3 / 93.3 / 95.0 / 98.3 / 100 % over the five
    grippers), 4 px gave 100 / 98.3 / 100 / 100 / 100 %. ``enclose_margin`` 2 instead
    removed those collisions but made slips (86.7 / 90 / 90 / 95 / 100 %): it sends such
    grasps back to the surface rule, where widening keeps them low.

    Args: as ``grasp_heights`` (theta, width (n,) radians / patch px). Returns: width (n,).
    """
    n_w = int(m.enclose_widen) + 1
    size, s = m.gadanext_config.size, m.patch_scale
    up = plane - depth

    def one(x, y, th, w):
        hp = crop_patch_jax(up, x, y, s, size)
        bare_below = jnp.maximum(m.tip_clearance, 3.0 * table_noise(
            hp, jnp.ones(hp.shape, bool), min_height=m.min_height))
        ws = jnp.minimum(w + jnp.arange(n_w, dtype=jnp.float32), m.spec.width_max)
        clear = jax.vmap(lambda ww: jnp.max(jnp.where(render_fingers(
            m.spec, th, ww, size, float(CLEARANCE_PX)), hp, -jnp.inf)) < bare_below)(ws)
        j = jnp.argmax(clear)  # the first clear width
        return jnp.where(clear[0] | ~clear[j], w, ws[j])

    return jax.vmap(one)(points.x, points.y, theta, width)


def grasp_heights(m, depth, plane, points, theta=None, width=None):
    """How deep each grasp goes, as a robot executes it (``RankedGrasps.height``,
    ``tip_depth``): the open fingers are lowered to ``height`` above the table, then close.

    ``descend="surface"``: the executor's rule that the observed masks assume
    (``hybgrax.depth.reach_mask``, ``hybgrax.sim.trials``), ``height = max(h −
    grasp_depth, tip_clearance)``, h the highest surface in the 3 × 3 pixels at the
    point. ``"enclose"`` (default; needs the poses ``theta``, ``width``): where every open
    finger (its footprint dilated ``enclose_margin`` px, 1 by default) comes down on bare
    table (lower than ``tip_clearance``, the bare-table test of ``skip_bare``, or than 3σ of
    the sensor's noise around the patch, ``hybgrax.depth.table_noise``: a stereo table never
    reads within 3 mm under every finger; σ is 0 for rendered depth), an enclosing grasp,
    the fingers go as low as they can: ``tip_clearance`` above the table, at most
    ``max_grasp_depth`` below h, and with a palm no lower than ``REACH_TOLERANCE`` above
    what is under it less ``finger_height``; a small object is then gripped at its base.
    Any other grasp (a finger inside a bowl, on a handle) keeps the surface rule. Chosen on
    the dev objects (``python experiments/tune_pipeline_dev.py --trials 100 --set
    s:descend=surface --set e5:max_grasp_depth=0.05``), mean SR over the five grippers,
    random-val / household-dev: surface 95.4 / 94.4 %; enclose at most 4 cm below the top
    97.0 / 94.6 % (no cell lower: the small random objects' slips, gripped 3 cm below their
    top on sloped sides, become lifts); at most 5 cm 97.2 / 94.0 % (the 2f lets two
    pitchers slip). The masks were made for the surface rule's height; an enclosing
    grasp's fingers meet nothing lower either, since they come down on bare table. h and
    the footprint read the whole image's plane (``plane``); the masks measure the table on
    a window around the patch (``local_table``), which on a real table differs by
    millimetres. ``enclose_margin`` 2 (the masks' ``CLEARANCE_PX``) was no better on the dev
    objects (96.6 / 89.4 % against 1 px's 96.8 / 89.4 %, ``--set m2:enclose_margin=2``), and
    on meshes larger than they look it traded collisions for slips (``enclose_widths``).

    Args:
      m: the ``HybGrasp`` (its spec, gadanext_config.size, patch_scale, descend, grasp_depth,
        max_grasp_depth, tip_clearance, finger_height, enclose_margin).
      depth: (h, w) float32 metres, the prepared image's (not levelled). plane: its
        ``image_plane``. points: GraspPeaks of (n,), prepared-image px. theta, width:
        (n,) the poses (radians, patch px), for ``"enclose"``.

    Returns:
      height (n,) metres above the table, tip_depth (n,) metres from the camera.
    """
    up = plane - depth
    top = jax.lax.reduce_window(up, -jnp.inf, jax.lax.max, (3, 3), (1, 1), "SAME")
    r = jnp.clip(jnp.round(points.y).astype(jnp.int32), 0, depth.shape[0] - 1)
    c = jnp.clip(jnp.round(points.x).astype(jnp.int32), 0, depth.shape[1] - 1)
    h = top[r, c]
    height = jnp.maximum(h - m.grasp_depth, m.tip_clearance)
    if m.descend == "enclose":
        if theta is None or width is None:
            raise ValueError("descend='enclose' needs the poses: pass theta and width")
        size, s = m.gadanext_config.size, m.patch_scale

        def under(x, y, th, w):  # the highest surface under the fingers and the palm, and
            hp = crop_patch_jax(up, x, y, s, size)  # the sensor's noise there (reach_mask's)
            noise = table_noise(hp, jnp.ones(hp.shape, bool), min_height=m.min_height)
            highest = lambda mask: jnp.max(jnp.where(mask, hp, -jnp.inf))  # noqa: E731
            return (highest(render_fingers(m.spec, th, w, size, m.enclose_margin)),
                    highest(render_palm(m.spec, th, size, 1.0)), noise)

        fingers, palm, noise = jax.vmap(under)(points.x, points.y, theta, width)
        low = jnp.maximum(jnp.maximum(h - m.max_grasp_depth, m.tip_clearance),
                          palm - m.finger_height + REACH_TOLERANCE)
        bare = fingers < jnp.maximum(m.tip_clearance, 3.0 * noise)
        height = jnp.where(bare, low, height)
    return height, plane[r, c] - height
