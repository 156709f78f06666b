"""Q at its edges (issue 15: the cases mutation testing found untested): through-check points
off the patch and on its first pixel, a one-pixel sweep, Q exactly at ``min_q``, the terms
QTerms carries, non-square masks, ``weak_labels``' and ``QParams``' checks."""

import math

import jax
import numpy as np
import pytest
from reference import through_np

from hybgrax import get_gripper, training_grid
from hybgrax.q_params import QParams, stack_q_params
from hybgrax.quality import (compute_terms, score_candidates, score_pose, through_hits,
                             through_points, weak_labels)


def _through_points_np(theta, width, prm, size):
    """The sample points' flat indices from the module docstring's definition, −1 off the
    patch (what ``reference.through_np`` tests point by point)."""
    c = (size - 1) / 2.0
    ux, uy = math.cos(theta), math.sin(theta)
    out = np.full((3, 5), -1)
    for a, k in enumerate((-1, 0, 1)):
        for b, j in enumerate((-2, -1, 0, 1, 2)):
            x = k * prm.through_offset * ux - j * prm.through_spread * (width + prm.through_pad) * uy
            y = k * prm.through_offset * uy + j * prm.through_spread * (width + prm.through_pad) * ux
            col, row = math.floor(c + x + 0.5), math.floor(c - y + 0.5)
            if 0 <= col < size and 0 <= row < size:
                out[a, b] = row * size + col
    return out


def test_through_points_off_the_patch_are_minus_one():
    """On a 9 px patch with points spread up to ±12 px most fall off it, on every side."""
    rng = np.random.default_rng(0)
    prm = QParams(through=1.0, through_offset=4.0, through_spread=0.2, through_pad=2.0)
    seen_off = seen_on = 0
    for _ in range(40):
        theta, width = float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(2, 30))
        got = np.asarray(through_points(theta, width, prm, 9))
        want = _through_points_np(theta, width, prm, 9)
        np.testing.assert_array_equal(got, want)
        seen_off += int((want == -1).sum())
        seen_on += int((want >= 0).sum())
    assert seen_off > 100 and seen_on > 100  # both kinds exercised


def test_through_check_reads_the_patchs_first_pixel():
    """Points at (0, 0), (0, 4), (0, 8) of a 9 px patch (θ = 0, offset 4, 2 px across): the
    check passes on exactly those three pixels, and fails when (0, 0) is removed."""
    prm = QParams(through=1.0, through_offset=4.0, through_spread=0.1)
    mask = np.zeros((9, 9), bool)
    mask[0, [0, 4, 8]] = True
    assert np.asarray(through_points(0.0, 20.0, prm, 9))[:, 4].tolist() == [0, 4, 8]
    assert bool(through_hits(mask.reshape(-1), 0.0, 20.0, prm, 9))
    assert through_np(mask, 0.0, 20.0, 4.0, 0.1)
    mask[0, 0] = False
    assert not bool(through_hits(mask.reshape(-1), 0.0, 20.0, prm, 9))
    assert not through_np(mask, 0.0, 20.0, 4.0, 0.1)


def test_a_failed_through_check_makes_a_candidate_infeasible():
    """With the through term on (weight 1) a failed check costs the weight twice over and
    feasibility; the default ``through_ok`` means passed."""
    prm = QParams(through=1.0)
    args = (0.0, 10.0, 0.0, 0.0, 20.0, prm, 64)
    passed, failed = compute_terms(*args), compute_terms(*args, through_ok=False)
    assert bool(passed.feasible) and not bool(failed.feasible)
    assert float(passed.q) - float(failed.q) == pytest.approx(2.0)
    assert not bool(failed.through)


def test_one_pixel_in_the_sweep_is_grasped_and_centred_by_its_own_position():
    """|C ∩ M| = 1 at (col − c, row − c) = (3, 4): grasped (r2 = 1), and r3 = −(3² + 4²)."""
    t = compute_terms(0.0, 1.0, 3.0, 4.0, 20.0, QParams(), 64)
    assert bool(t.feasible) and float(t.r2) == 1.0
    assert float(t.r3) == -25.0
    t1 = compute_terms(0.0, 1.0, 3.0, 4.0, 20.0, QParams(centre_power=1.0), 64)
    assert float(t1.r3) == -5.0


def test_terms_hold_what_q_is_made_of():
    """QTerms' r1 and r4 are the collision and width terms; q is their weighted sum."""
    prm = QParams()
    free = compute_terms(0.0, 12.0, 6.0, -6.0, 21.0, prm, 64)
    hit = compute_terms(2.0, 12.0, 6.0, -6.0, 21.0, prm, 64)
    assert float(free.r1) == prm.r1 and float(hit.r1) == -prm.r1
    assert float(free.r4) == -21.0
    want = prm.lam1 * prm.r1 + prm.lam2 * 12.0 + prm.lam3 * -0.5 + prm.lam4 * -21.0
    assert float(free.q) == pytest.approx(want, rel=1e-6)


def test_q_exactly_at_min_q_is_feasible():
    q = float(compute_terms(0.0, 12.0, 6.0, -6.0, 21.0, QParams(), 64).q)
    assert bool(compute_terms(0.0, 12.0, 6.0, -6.0, 21.0, QParams(min_q=q), 64).feasible)
    assert not bool(compute_terms(0.0, 12.0, 6.0, -6.0, 21.0,
                                  QParams(min_q=np.nextafter(np.float32(q), np.float32(1e9))),
                                  64).feasible)


def test_non_square_masks_are_refused():
    spec = get_gripper("2f")
    for mask in (np.zeros((64, 48), bool), np.zeros((48, 64), bool), np.zeros((64,), bool)):
        with pytest.raises(ValueError, match=r"object mask must be \(S, S\), got shape"):
            score_pose(mask, spec, 0.0, 20.0)
        with pytest.raises(ValueError, match=r"object mask must be \(S, S\)"):
            score_candidates(mask, spec, training_grid(spec))


def test_weak_labels_checks_and_fields():
    spec = get_gripper("2f")
    grid = training_grid(spec)
    a, w = grid.shape
    rng = np.random.default_rng(1)
    q = rng.standard_normal((a, w)).astype(np.float32)
    feas = rng.random((a, w)) < 0.5
    th, wd = (np.asarray(v) for v in grid.flat())
    for n in (1, a * w):  # both ends of the range
        lab = weak_labels(q, feas, grid, n)
        order = np.lexsort((np.arange(a * w), -np.where(feas.reshape(-1), q.reshape(-1),
                                                        -np.inf)))[:n]
        np.testing.assert_array_equal(np.asarray(lab.index), order)
        np.testing.assert_array_equal(np.asarray(lab.widths), wd[order])
        np.testing.assert_array_equal(np.asarray(lab.thetas), th[order])
    for n in (0, a * w + 1):
        with pytest.raises(ValueError, match=rf"n must be in \[1, {a * w}\], got {n}"):
            weak_labels(q, feas, grid, n)
    with pytest.raises(ValueError, match="q and feasible must be"):
        weak_labels(q, feas[:, :-1], grid)
    with pytest.raises(ValueError, match="q and feasible must be"):
        weak_labels(q[:-1], feas, grid)


@pytest.mark.parametrize("field", ["margin", "through_offset", "through_spread"])
def test_qparams_refuses_negative_distances(field):
    with pytest.raises(ValueError, match=rf"QParams.{field} must be >= 0 px, got -1"):
        QParams(**{field: -1.0})


def test_qparams_checks_every_concrete_field_after_a_traced_one():
    """Under vmap over one field the others are still concrete and still checked."""
    def make(lam1):
        return QParams(lam1=lam1, through_spread=-1.0)

    with pytest.raises(ValueError, match="QParams.through_spread must be >= 0 px"):
        jax.vmap(make)(np.ones(3, np.float32))


def test_qparams_refuses_text_and_stack_refuses_nothing():
    with pytest.raises(ValueError, match="^QParams.lam2 must be a number, got 'much'$"):
        QParams(lam2="much")
    with pytest.raises(ValueError, match="^stack_q_params needs at least one QParams$"):
        stack_q_params([])


def test_abstract_qparams_are_not_checked():
    """Trees of shapes (``jax.eval_shape``, orbax's restore targets) and of None pass: only
    concrete numbers are checked."""
    abstract = jax.tree.map(lambda v: jax.ShapeDtypeStruct(np.shape(v), np.float32), QParams())
    assert isinstance(abstract.lam1, jax.ShapeDtypeStruct)
    assert jax.tree.map(lambda v: None, QParams()).lam1 is None
    assert jax.eval_shape(lambda: QParams(lam1=2.0)).lam1.shape == ()
