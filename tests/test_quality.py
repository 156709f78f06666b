import math

import jax
import numpy as np
import pytest
from reference import (q_np, random_blob_masks, render_pose_np, score_grid_np, spec_to_np,
                       weak_labels_np)
from test_render import random_spec

from hybgrax.grids import (coarse_grid, exhaustive_grid, fine_grid, make_grid, named_grid,
                           training_grid)
from hybgrax.grippers import PAPER_GRIPPERS, get_gripper, make_gripper
from hybgrax.quality import (QParams, make_candidate_bank, score_bank, score_candidates,
                             score_pose, stack_q_params, weak_labels)

score_jit = jax.jit(score_candidates)


def test_grid_sizes():
    assert training_grid().shape == (36, 11)
    assert coarse_grid().shape == (18, 6)
    assert exhaustive_grid().shape == (360, 3)
    np.testing.assert_allclose(exhaustive_grid().widths, [9, 29, 49])
    f = fine_grid(math.radians(40), 47.0)
    assert f.shape == (5, 5)
    np.testing.assert_allclose(np.rad2deg(f.thetas), [30, 35, 40, 45, 50], atol=1e-4)
    np.testing.assert_allclose(f.widths, [43, 45, 47, 49, 49])
    spec = get_gripper("robotiq-2f-85")
    traced = jax.jit(lambda s, t, w: fine_grid(t, w, s).widths)(spec, 0.0, 42.0)
    np.testing.assert_allclose(traced, [38, 40, 42, 42.5, 42.5])
    with pytest.raises(ValueError, match="unknown grid"):
        named_grid("medium")
    with pytest.raises(ValueError, match="positive"):
        make_grid(0, 4)


@pytest.mark.parametrize("seed", range(4))
def test_score_candidates_matches_numpy_loop(seed):
    rng = np.random.default_rng(seed)
    spec = random_spec(rng) if seed else get_gripper("3f-v2")
    masks = random_blob_masks(2, seed=seed)
    grid = make_grid(30.0, 10.0, (9, 49))
    for m in masks:
        q, f = score_jit(m, spec, grid, QParams())
        rq, rf = score_grid_np(m, spec, grid.thetas, grid.widths)
        assert (np.asarray(f) == rf).all()
        np.testing.assert_allclose(np.asarray(q), rq, rtol=1e-5, atol=1e-4)


def test_score_pose_matches_numpy_and_bank():
    spec = get_gripper("4f-v1")
    m = random_blob_masks(1, seed=7)[0]
    grid = training_grid()
    bank_terms = score_bank(m, make_candidate_bank(spec, grid))
    th, w = grid.flat()
    direct = jax.vmap(score_pose, in_axes=(None, None, 0, 0))(m, spec, th, w)
    np.testing.assert_allclose(direct.q.reshape(36, 11), bank_terms.q, rtol=1e-6, atol=1e-5)
    assert (direct.feasible.reshape(36, 11) == bank_terms.feasible).all()
    o, s = render_pose_np(*spec_to_np(spec), float(th[5]), float(w[5]))
    rq, rf, n_open, n_sweep, r3 = q_np(m, o, s, float(w[5]))
    t = score_pose(m, spec, th[5], w[5])
    assert float(t.r2) == n_sweep and bool(t.collision) == (n_open > 0)
    np.testing.assert_allclose(float(t.r3), r3, rtol=1e-5)


def test_bar_between_two_fingers_hand_worked():
    """A horizontal bar 24 px long (cols 20..43), 8 px tall (rows 28..35), centred."""
    spec = make_gripper([(0, 0, 8, 10), (180, 0, 8, 10)])
    m = np.zeros((64, 64), bool)
    m[28:36, 20:44] = True
    # closing along the bar (θ = 0): bar spans x in [-11.5, 11.5]; collision until w/2 > 11.5
    t23 = score_pose(m, spec, 0.0, 23.0)   # inner faces at 11.5: the bar's end pixels are hit
    assert bool(t23.collision)
    t25 = score_pose(m, spec, 0.0, 25.0)
    assert not bool(t25.collision) and bool(t25.feasible)
    # sweep: |y| <= 5 covers all 8 rows, x in (-12.5, 12.5) covers all 24 columns
    assert float(t25.r2) == 8 * 24 and abs(float(t25.r3)) < 1e-6
    # the open fingers at w = 23 overlap the bar in one column at each end: 2 * 8 rows
    o = np.asarray(jax.jit(lambda: __import__("hybgrax").render.render_open(spec, 0.0, 23.0))())
    assert int((o & m).sum()) == 16
    # across the bar (θ = 90°): free from the smallest width, 80 px of overlap (10 cols x 8 rows)
    t90 = score_pose(m, spec, math.pi / 2, 9.0)
    assert bool(t90.feasible) and float(t90.r2) == 80
    # defaults prefer the short side: a smaller width beats more overlap
    q, f = score_candidates(m, spec, training_grid())
    best = np.unravel_index(int(np.argmax(np.where(f, q, -np.inf))), q.shape)
    # across the bar at the smallest width (θ within 10° of 90° or 270°; a slight tilt sweeps
    # a pixel or two more of the bar)
    assert best[1] == 0 and min(abs(best[0] - 9), abs(best[0] - 27)) <= 1
    # a larger overlap weight flips it to end-to-end, w = 25
    q2, f2 = score_candidates(m, spec, training_grid(), QParams(lam2=0.05))
    best2 = np.unravel_index(int(np.argmax(np.where(f2, q2, -np.inf))), q2.shape)
    assert best2[1] == 4 and best2[0] in (0, 18)


def test_offcentre_object_has_worse_r3_and_empty_sweep_is_worst():
    spec = get_gripper("2f")
    m = np.zeros((64, 64), bool)
    m[20:26, 28:36] = True   # above the centre
    far = score_pose(m, spec, math.pi / 2, 33.0)   # sweep along y reaches it
    assert bool(far.feasible) and float(far.r3) < -50
    empty = score_pose(np.zeros((64, 64), bool), spec, 0.0, 9.0)
    assert not bool(empty.feasible) and float(empty.r3) == pytest.approx(-2 * 31.5 ** 2)


@pytest.mark.parametrize("name,k", [("4f-v2", 1), ("2f", 2), ("4f-v1", 2)])
def test_rotational_symmetry(name, k):
    """Rotating the mask by 90°·k shifts Q along θ by that angle (grid step 10°)."""
    spec = get_gripper(name)
    grid = training_grid()
    m = random_blob_masks(1, seed=3)[0]
    q, f = score_jit(m, spec, grid, QParams())
    qr, fr = score_jit(np.rot90(m, k), spec, grid, QParams())
    shift = 9 * k  # 90° = 9 steps of 10°
    # a pose at θ on the rotated mask equals the pose at θ - 90k on the original one
    np.testing.assert_allclose(np.asarray(qr), np.roll(np.asarray(q), shift, axis=0),
                               rtol=1e-5, atol=1e-4)
    assert (np.asarray(fr) == np.roll(np.asarray(f), shift, axis=0)).all()
    # and the gripper's own symmetry: 4f-v2 is periodic in 90°, 2f / 4f-v1 in 180°
    period = {"4f-v2": 9, "2f": 18, "4f-v1": 18}[name]
    np.testing.assert_allclose(np.asarray(q), np.roll(np.asarray(q), period, axis=0),
                               rtol=1e-5, atol=1e-4)


def test_3f_v1_is_not_180_periodic():
    spec = get_gripper("3f-v1")
    m = random_blob_masks(1, seed=5)[0]
    q, _ = score_jit(m, spec, training_grid(), QParams())
    assert not np.allclose(np.asarray(q), np.roll(np.asarray(q), 18, axis=0))


def test_jit_equals_eager_and_no_retrace():
    spec = get_gripper("3f-v1")
    grid = training_grid()
    masks = random_blob_masks(3, seed=11)
    traces = []

    def f(m, s, g, p):
        traces.append(1)
        return score_candidates(m, s, g, p)

    jf = jax.jit(f)
    q1, f1 = jf(masks[0], spec, grid, QParams())
    q2, f2 = jf(masks[1], spec, grid, QParams(lam2=0.5))  # new values, same shapes
    assert len(traces) == 1
    eq, ef = score_candidates(masks[1], spec, grid, QParams(lam2=0.5))
    np.testing.assert_allclose(np.asarray(q2), np.asarray(eq), rtol=1e-6)
    assert (np.asarray(f2) == np.asarray(ef)).all()


@pytest.mark.slow  # 12-13 s; CI runs it (the fast suite's 10-minute budget)
def test_vmap_over_masks_and_over_params():
    spec = get_gripper("2f")
    grid = training_grid()
    masks = random_blob_masks(4, seed=2)
    qb, fb = jax.vmap(score_candidates, in_axes=(0, None, None, None))(masks, spec, grid, QParams())
    for i in range(4):
        qi, fi = score_candidates(masks[i], spec, grid, QParams())
        np.testing.assert_allclose(qb[i], qi, rtol=1e-6)
    params = stack_q_params([QParams(), QParams(lam1=2.0, lam2=0.0, lam3=0.0, lam4=0.0, r1=1.0)])
    qp, _ = jax.vmap(score_candidates, in_axes=(None, None, None, 0))(masks[0], spec, grid, params)
    feas = np.asarray(fb[0])
    np.testing.assert_allclose(np.asarray(qp[1])[feas], 2.0)  # only R1 counts: 2 * (+1)


@pytest.mark.parametrize("name", PAPER_GRIPPERS)
def test_weak_labels_match_reference(name):
    spec = get_gripper(name)
    grid = training_grid()
    m = random_blob_masks(1, seed=PAPER_GRIPPERS.index(name))[0]  # hash() varies per process
    q, f = score_jit(m, spec, grid, QParams())
    wl = weak_labels(q, f, grid)
    rq, rf = score_grid_np(m, spec, grid.thetas, grid.widths)
    idx, valid = weak_labels_np(rq, rf)
    # Q agrees to float32 rounding; compare by value to be robust to near-ties
    assert (np.asarray(wl.valid) == valid).all()
    ok = np.asarray(wl.valid)
    np.testing.assert_allclose(np.sort(np.asarray(wl.q)[ok]), np.sort(rq.ravel()[idx][ok]),
                               atol=1e-4)
    th, w = grid.flat()
    assert (np.asarray(wl.thetas) == np.asarray(th)[np.asarray(wl.index)]).all()
    assert (np.diff(np.asarray(wl.q)[np.asarray(wl.valid)]) <= 1e-6).all()


def test_weak_labels_fewer_feasible_are_marked():
    spec = get_gripper("2f")
    grid = training_grid()
    m = np.zeros((64, 64), bool)
    m[:, 8:56] = True   # a band 48 px wide spanning the patch: only w = 49 across it is free
    q, f = score_candidates(m, spec, grid)
    n_feas = int(np.asarray(f).sum())
    assert 0 < n_feas < 10
    wl = weak_labels(q, f, grid)
    assert int(np.asarray(wl.valid).sum()) == n_feas
    assert np.asarray(wl.valid)[:n_feas].all() and not np.asarray(wl.valid)[n_feas:].any()
    empty = weak_labels(*score_candidates(np.ones((64, 64), bool), spec, grid), grid)
    assert not np.asarray(empty.valid).any()


def test_bad_inputs():
    spec = get_gripper("2f")
    with pytest.raises(ValueError, match=r"object mask must be \(S, S\)"):
        score_candidates(np.zeros((64, 64, 3)), spec, training_grid())
    bank = make_candidate_bank(spec, coarse_grid(), 32)
    with pytest.raises(ValueError, match="rendered for 32"):
        score_bank(np.zeros((64, 64)), bank)
    q, f = score_candidates(np.zeros((64, 64)), spec, coarse_grid())
    with pytest.raises(ValueError, match="for this grid"):
        weak_labels(q, f, training_grid())
