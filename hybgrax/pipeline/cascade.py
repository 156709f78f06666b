"""The pipeline's evaluation of its points (``HybGrasp.evaluate_points``): each variant's pose
at a point, and the cascade that stops at the first feasible one."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from hybgrax.models.grconvnet import GraspPeaks
from hybgrax.quality import score_bank, score_pose

__all__ = ["poses", "evaluate_points", "uniform_start", "pm_pose", "rule_pose", "feasible",
           "tighten"]


def poses(m, prgb, pdep, masks, points: GraspPeaks, index):
    """(θ, w, score) of this variant at n points: (n,) each; ``index`` (n,) int32 is each
    point's rank (it seeds ``drlr``'s uniform start, so a point's pose does not depend on
    which other points are evaluated with it)."""
    if m.variant == "pm":
        return (*pm_pose(m, points), points.quality)
    if m.variant == "rule":
        th, w, q = rule_pose(m, masks)
        return th, w, jax.nn.sigmoid(q / 100.0)
    if m.variant == "drlr":
        th, w, q, _ = m.refine(masks, *uniform_start(m, index))
        score = jax.nn.sigmoid(q / 100.0)
    else:
        th, w, score = m.adapt(prgb, pdep)
    if m.variant == "hybgrasp":
        th, w, _, feas = m.refine(masks, th, w)
        if m.restart:  # the ``hybgrax.pipeline`` docstring, step 5
            def again(_):
                th2, w2, _, f2 = m.refine(masks, *uniform_start(m, index))
                take = ~feas & f2
                return jnp.where(take, th2, th), jnp.where(take, w2, w)

            th, w = jax.lax.cond(jnp.all(feas), lambda _: (th, w), again, None)
    if m.tighten and m.variant != "gadanext":  # the refined variants
        w = tighten(m, masks, th, w)
    return th, w, score


def tighten(m, masks, theta, width, step: float = 1.0):
    """Close each feasible pose to the narrowest opening that stays feasible on the observed
    mask, at the same θ (``HybGrasp.tighten``): the paper's principle 4 ("among multiple
    feasible estimates of the gripper width, the smallest one should be preferred", its R4)
    made exact along the one axis where it is monotone. The opening shrinks in ``step`` px
    until the first infeasible width (or ``spec.width_min``): every width in between is
    feasible, so the fingers never jump across an obstacle into a gap. The observed mask
    already carries the collision margin (``QParams.margin`` / ``margin_px``), so the fingers
    keep it. ``HybGrasp.tighten_slack`` px are then given back (never more than the pose
    had). An infeasible pose is left as it is.

    Why (and why it is not DRLR's job): GAdaNext's widths carry a clearance
    (``hybgrax.models.inference``, c = 5: its pose must still be accepted 10 px narrower),
    and the greedy policy, stepping 2 px with θ, seldom walks the width down far (on a
    ladder's rung in the shared real samples it left GAdaNext's 21 px where 9 px was
    feasible and had a higher Q). A pre-grasp opening wider than needed sweeps over more of
    what is beside the object.

    masks: (n, S, S) bool observed masks; theta, width: (n,) radians / patch px → the
    tightened width (n,), patch px.
    """
    lo = m.spec.width_min
    n_w = int(math.ceil(m.gadanext_config.size / step)) + 1  # no opening exceeds the patch
    offsets = step * jnp.arange(n_w, dtype=jnp.float32)  # 0, 1, 2, … px narrower

    def one(mask, th, w):
        ws = jnp.maximum(w - offsets, lo)
        ok = feasible(m, jnp.broadcast_to(mask, (n_w, *mask.shape)),
                      jnp.broadcast_to(th, (n_w,)), ws)
        run = jnp.cumprod(ok.astype(jnp.int32)) > 0  # feasible all the way from w
        j = jnp.maximum(jnp.sum(run) - 1, 0)
        return jnp.where(ok[0], jnp.minimum(ws[j] + m.tighten_slack, w), w)

    return jax.vmap(one)(masks, theta, width)


def evaluate_points(m, prgb, pdep, ptable, points: GraspPeaks):
    """Poses at the n points of ``localize`` (its slots, valid first) → theta, width, score,
    feasible, evaluated, each (n,).

    ``cascade=False``: every point, as one batch. ``cascade=True``: one point at a time in
    ``localize``'s order (a ``lax.while_loop``), stopping at the first valid point whose pose
    is feasible on the observed mask — the candidate the ranking puts first anyway, so
    the best grasp is the same (up to float rounding of batched vs single network calls)
    while the usual cost is one point's, not k. Points after it are not evaluated
    (``evaluated`` False, pose = GR-ConvNet's rectangle, score 0, feasible False).
    """
    k = points.x.shape[0]
    valid = points.valid
    if not m.cascade:
        masks = m.observe(pdep, ptable)
        th, w, sc = poses(m, prgb, pdep, masks, points, jnp.arange(k))
        return th, w, sc, feasible(m, masks, th, w), jnp.ones(k, bool)
    init = (jnp.int32(0), jnp.bool_(False), *pm_pose(m, points), jnp.zeros(k),
            jnp.zeros(k, bool), jnp.zeros(k, bool))

    def body(c):
        i, _, th, w, sc, feas, ev = c
        one = lambda a: jax.lax.dynamic_slice_in_dim(a, i, 1)  # noqa: E731
        mask = m.observe(one(pdep), jax.tree.map(one, ptable))
        t, ww, ss = poses(m, one(prgb), one(pdep), mask, jax.tree.map(one, points), i[None])
        f = feasible(m, mask, t, ww)[0]
        put = lambda a, v: a.at[i].set(v.astype(a.dtype))  # noqa: E731
        done = valid[i] & (f | (m.variant == "pm"))  # PM: GR-ConvNet's first point
        return (i + 1, done, put(th, t[0]), put(w, ww[0]), put(sc, ss[0]),
                put(feas, f), put(ev, jnp.bool_(True)))

    n = jnp.sum(points.valid)  # valid slots come first (localize's order)
    out = jax.lax.while_loop(lambda c: (c[0] < n) & ~c[1], body, init)
    return out[2:]


def uniform_start(m, index):
    """The ``drlr`` variant's start at points of rank ``index`` (n,): θ0, w0, each (n,)."""
    wmin, wmax = m.spec.width_min, m.spec.width_max

    def start(i):
        kt, kw = jax.random.split(jax.random.fold_in(jax.random.key(m.seed), i))
        return (jax.random.uniform(kt, (), maxval=2 * jnp.pi),
                jax.random.uniform(kw, (), minval=wmin, maxval=wmax))

    return jax.vmap(start)(index)


def pm_pose(m, points: GraspPeaks):
    """GR-ConvNet's rectangle as the gripper's pose at the n points: θ (n,) in [0, 2π), w (n,)
    patch px, clipped to the gripper's range.

    ``HybGrasp.pm_opening_offset`` (metres, default 0: the rectangle as it is) adds to the
    opening first: an ablation of the baseline, not a setting of it. Our GR-ConvNet learnt
    its widths from ``hybgrax synth``'s labels, which open the chord plus 2 cm
    (``SynthConfig.opening_margin``); the paper's PM, a Jacquard-trained GR-ConvNet, failed
    mostly by collisions, and Jacquard's ladder labels open the chord plus a few millimetres
    (its phone's the chord × 1.5). −0.018 gives PM chord + 2 mm; measured in
    ``experiments/README.md`` ("PM's opening")."""
    w = points.width / m.patch_scale + m.pm_opening_offset * m.spec.px_per_m
    return jnp.mod(points.theta, 2 * jnp.pi), jnp.clip(w, m.spec.width_min, m.spec.width_max)


def rule_pose(m, masks):
    """The rule-based search on the observed (n, S, S) bool masks → theta (n,) radians, width
    (n,) patch px, q (n,): the best feasible exhaustive-grid candidate (else the best Q)."""
    terms = jax.vmap(score_bank, in_axes=(0, None, None))(masks, m.bank, m.q_params)
    q = terms.q.reshape(masks.shape[0], -1)
    feas = terms.feasible.reshape(masks.shape[0], -1)
    best = jnp.argmax(jnp.where(feas, q, q - 1e6), axis=-1)
    return m.bank.thetas[best], m.bank.widths[best], jnp.take_along_axis(
        q, best[:, None], axis=-1)[:, 0]


def feasible(m, masks, theta, width):
    """(n,) bool: the poses (θ, w) (n,) each pass the footprint/sweep check on the (n, S, S)
    observed masks (``hybgrax.quality.score_pose``)."""
    return jax.vmap(lambda mk, t, w: score_pose(mk, m.spec, t, w, m.q_params).feasible
                    )(masks, theta, width)
