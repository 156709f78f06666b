"""The heuristic grasp quality Q of HybGrasp (paper Eq. 2–3) and weak labels.

For an object mask M (S×S bool) and a candidate a = (θ, w) with open footprint O(a) and closing
sweep C(a) (``hybgrax.render``):

* R1 = +r1 without collision (|O ∩ M| = 0), −r1 with it;
* R2 = |C ∩ M|, the overlap in pixels;
* R3 = −‖ctr(C ∩ M) − c‖², c the patch centre, in px²; when the overlap is empty, R3 is the
  worst value any centroid can have, −2·((S−1)/2)² (the squared half-diagonal), so that an
  empty sweep never looks well centred (this matters for DRLR's rewards; the paper leaves the
  empty case undefined);
* R4 = −w, in px;
* Q = λ1 R1 + λ2 R2 + λ3 R3 + λ4 R4; feasible ⇔ no collision and R2 > 0.

Defaults (``QParams()``): λ = (1, 0.002, 0.02, 0.1), r1 = 50. The paper gives no values. These
make collision dominate everything else on a 64 px patch — the other terms can swing at most
0.002·4096 + 0.02·1985 + 0.1·49 ≈ 53 < 2·r1 = 100, so a colliding candidate never outranks a
free one. Among feasible candidates, one width step of the training grid (4 px, −0.4) weighs as
much as 200 px of extra overlap or a centroid 4.5 px further off centre, so principle 4 of the
paper (prefer the smallest feasible width) wins over a larger overlap: a bar is grasped across
its short side, not end to end (a case in ``tests/test_quality.py``). A larger λ2 (e.g. 0.01)
flips that and grasps the bar along its length.

Scoring a fixed grid is done with a *candidate bank*: the O and C masks of every candidate,
rendered once, flattened to (K, S·S) float32 matrices, so that the counts and centroid sums of
all K candidates are two matrix products with the mask (exact: every product and sum is an
integer or half-integer well below 2^24). Render once, score many: ``make_candidate_bank``
outside the hot loop, ``score_bank`` inside. ``score_candidates`` does both and, under
``jax.vmap`` over masks, renders the bank once for the whole batch.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hybgrax.grids import CandidateGrid
from hybgrax.grippers import GripperSpec
from hybgrax.render import pixel_grid, render_pose

__all__ = [
    "QParams",
    "QTerms",
    "CandidateBank",
    "WeakLabels",
    "compute_terms",
    "score_pose",
    "make_candidate_bank",
    "score_bank",
    "score_candidates",
    "weak_labels",
    "N_LABELS",
]

N_LABELS = 10
_HIGHEST = jax.lax.Precision.HIGHEST


@struct.dataclass
class QParams:
    """Weights of Q (pytree: vmap over them for an ablation). See the module docstring."""

    lam1: float = 1.0
    lam2: float = 0.002
    lam3: float = 0.02
    lam4: float = 0.1
    r1: float = 50.0


@struct.dataclass
class QTerms:
    """Q and its parts for one or many candidates (all arrays of the candidates' shape).

    q, r1, r2, r3, r4: float32. collision, feasible: bool.
    """

    q: jnp.ndarray
    r1: jnp.ndarray
    r2: jnp.ndarray
    r3: jnp.ndarray
    r4: jnp.ndarray
    collision: jnp.ndarray
    feasible: jnp.ndarray


def _centred_coords(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Image-frame pixel coordinates relative to the centre: col − c and row − c, (S, S)."""
    x, y = pixel_grid(size)
    return x, -y


def compute_terms(n_open, n_sweep, sum_x, sum_y, width, params: QParams, size: int) -> QTerms:
    """Q from the counts of one or many candidates (broadcasting).

    Args:
      n_open: |O ∩ M|. n_sweep: |C ∩ M|.
      sum_x, sum_y: sums over C ∩ M of the pixels' (col − c) and (row − c).
      width: the candidates' widths, px.
      params: QParams.
      size: static patch size S.
    """
    n_open = jnp.asarray(n_open, jnp.float32)
    n_sweep = jnp.asarray(n_sweep, jnp.float32)
    collision = n_open > 0
    r1 = jnp.where(collision, -params.r1, params.r1)
    has = n_sweep > 0
    denom = jnp.maximum(n_sweep, 1.0)
    cx, cy = sum_x / denom, sum_y / denom
    worst = 2.0 * ((size - 1) / 2.0) ** 2
    r3 = jnp.where(has, -(cx * cx + cy * cy), -worst)
    r4 = -jnp.asarray(width, jnp.float32)
    q = params.lam1 * r1 + params.lam2 * n_sweep + params.lam3 * r3 + params.lam4 * r4
    return QTerms(q=q, r1=r1, r2=n_sweep, r3=r3, r4=r4, collision=collision,
                  feasible=~collision & has)


def _check_mask(mask):
    if mask.ndim != 2 or mask.shape[0] != mask.shape[1]:
        raise ValueError(f"object mask must be (S, S), got shape {mask.shape} {mask.dtype}")


def score_pose(mask, spec: GripperSpec, theta, width, params: QParams = QParams()) -> QTerms:
    """Q of one pose by direct rendering (any traced θ, w: DRLR, fine grids). Vmap for batches.

    Args:
      mask: (S, S) bool (or 0/1) object mask.
      spec: the gripper. theta: () radians. width: () px.
    """
    mask = jnp.asarray(mask)
    _check_mask(mask)
    size = mask.shape[0]
    m = mask.astype(bool)
    open_mask, sweep = render_pose(spec, theta, width, size)
    xs, ys = _centred_coords(size)
    hit = sweep & m
    return compute_terms(jnp.sum(open_mask & m), jnp.sum(hit), jnp.sum(jnp.where(hit, xs, 0.0)),
                         jnp.sum(jnp.where(hit, ys, 0.0)), width, params, size)


@struct.dataclass
class CandidateBank:
    """Every candidate of a grid, rendered.

    Attributes:
      open_flat: (K, S*S) float32 0/1, O of each candidate (K = A*W, row-major over the grid).
      sweep_flat: (K, S*S) float32 0/1, C of each candidate.
      widths: (K,) float32 px. thetas: (K,) float32 rad.
      grid_shape: static (A, W). size: static S.
    """

    open_flat: jnp.ndarray
    sweep_flat: jnp.ndarray
    thetas: jnp.ndarray
    widths: jnp.ndarray
    grid_shape: tuple = struct.field(pytree_node=False)
    size: int = struct.field(pytree_node=False)


@functools.partial(jax.jit, static_argnums=3)
def _render_all(spec, thetas, widths, size):
    return jax.vmap(render_pose, in_axes=(None, 0, 0, None))(spec, thetas, widths, size)


def make_candidate_bank(spec: GripperSpec, grid: CandidateGrid, size: int = 64) -> CandidateBank:
    """Render O and C for every candidate of ``grid`` (jit-able; spec and grid may be traced)."""
    thetas, widths = grid.flat()
    o, c = _render_all(spec, thetas, widths, size)
    k = thetas.shape[0]
    return CandidateBank(
        open_flat=o.reshape(k, size * size).astype(jnp.float32),
        sweep_flat=c.reshape(k, size * size).astype(jnp.float32),
        thetas=thetas,
        widths=widths,
        grid_shape=grid.shape,
        size=size,
    )


def score_bank(mask, bank: CandidateBank, params: QParams = QParams()) -> QTerms:
    """Q of every candidate in ``bank`` for one mask.

    Args:
      mask: (S, S) bool or 0/1 object mask, S = bank.size.

    Returns:
      QTerms whose arrays are (A, W).
    """
    mask = jnp.asarray(mask)
    _check_mask(mask)
    if mask.shape[0] != bank.size:
        raise ValueError(f"mask is {mask.shape}, candidate bank was rendered for {bank.size}")
    m = mask.astype(jnp.float32).reshape(-1)
    xs, ys = (v.reshape(-1) for v in _centred_coords(bank.size))
    cols = jnp.stack([m, m * xs, m * ys], axis=1)  # (S*S, 3)
    n_open = jnp.dot(bank.open_flat, m, precision=_HIGHEST)
    sweep = jnp.dot(bank.sweep_flat, cols, precision=_HIGHEST)
    terms = compute_terms(n_open, sweep[:, 0], sweep[:, 1], sweep[:, 2], bank.widths, params,
                          bank.size)
    return jax.tree.map(lambda v: v.reshape(bank.grid_shape), terms)


def score_candidates(mask, spec: GripperSpec, grid: CandidateGrid,
                     params: QParams = QParams()):
    """Q and feasibility of every (θ, w) of ``grid`` for one object mask.

    Under ``jax.vmap`` over masks (spec, grid unbatched) the candidates are rendered once for
    the batch. For repeated calls, build the bank once with ``make_candidate_bank`` and call
    ``score_bank``.

    Args:
      mask: (S, S) bool object mask.
      spec: the gripper. grid: the candidates. params: QParams.

    Returns:
      q: (A, W) float32. feasible: (A, W) bool.
    """
    mask = jnp.asarray(mask)
    _check_mask(mask)
    terms = score_bank(mask, make_candidate_bank(spec, grid, mask.shape[0]), params)
    return terms.q, terms.feasible


@struct.dataclass
class WeakLabels:
    """The best feasible candidates, best first. Arrays are (N,).

    thetas (rad), widths (px), q: float32; index: int32 flat index into the grid (A*W);
    valid: bool, False for the slots left over when fewer than N candidates are feasible
    (their other fields then describe arbitrary infeasible candidates and must be ignored).
    """

    thetas: jnp.ndarray
    widths: jnp.ndarray
    q: jnp.ndarray
    index: jnp.ndarray
    valid: jnp.ndarray


def weak_labels(q, feasible, grid: CandidateGrid, n: int = N_LABELS) -> WeakLabels:
    """The ``n`` best feasible candidates by Q (ties: lower flat index first).

    Args:
      q: (A, W) float32 and feasible: (A, W) bool, from ``score_candidates``.
      grid: the grid they were scored on. n: static number of labels (paper: N_l = 10).
    """
    a, w = grid.shape
    if q.shape != (a, w) or feasible.shape != (a, w):
        raise ValueError(f"q and feasible must be {(a, w)} for this grid, got {q.shape}, "
                         f"{feasible.shape}")
    if not 0 < n <= a * w:
        raise ValueError(f"n must be in [1, {a * w}], got {n}")
    flat_q = q.reshape(-1)
    flat_f = feasible.reshape(-1)
    # top_k keeps the lower index first among equal keys; infeasible candidates all tie at -inf.
    _, idx = jax.lax.top_k(jnp.where(flat_f, flat_q, -jnp.inf), n)
    thetas, widths = grid.flat()
    return WeakLabels(thetas=thetas[idx], widths=widths[idx], q=flat_q[idx],
                      index=idx.astype(jnp.int32), valid=flat_f[idx])


from hybgrax.depth import object_mask_from_depth  # noqa: E402  (re-exported: hybgrax.quality API)

__all__ += ["object_mask_from_depth"]
