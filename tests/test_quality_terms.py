"""Q's terms beyond the paper (QParams.margin, the through check, the authors' preset),
against the plain NumPy copies in ``reference.py`` and against hand-worked cases."""

import math

import jax
import numpy as np
import pytest
from reference import PAPER_Q, q_full_np, random_blob_masks, render_pose_np, spec_to_np
from test_render import random_spec

from hybgrax.cli import Q_PRESET_NAMES
from hybgrax.grids import make_grid, named_grid
from hybgrax.grippers import get_gripper, make_gripper
from hybgrax.quality import (Q_PRESETS, QParams, make_candidate_bank, q_params_dict, q_preset,
                             score_bank, score_candidates, score_pose)
from hybgrax.render import render_pose

score_jit = jax.jit(score_candidates)


def _prm(params: QParams) -> dict:
    d = {k: float(getattr(params, k)) for k in PAPER_Q if k != "lam"}
    d["lam"] = tuple(float(getattr(params, f"lam{i}")) for i in range(1, 5))
    return d


@pytest.mark.parametrize("margin", [0.5, 1.3])
def test_margin_grows_the_open_footprint_only(margin):
    rng = np.random.default_rng(int(margin * 10))
    for spec in (random_spec(rng), get_gripper("3f-v1")):
        for theta, width in ((0.0, 21.0), (0.7, 30.0), (math.pi / 2, 15.0)):
            o, s = (np.asarray(v) for v in render_pose(spec, theta, width, 64, margin))
            ro, rs = render_pose_np(*spec_to_np(spec), theta, width, 64, margin)
            assert (o == ro).all() and (s == rs).all()
            o0, s0 = (np.asarray(v) for v in render_pose(spec, theta, width, 64))
            assert (o0 <= o).all() and o.sum() > o0.sum() and (s == s0).all()


def test_margin_moves_the_narrowest_opening_off_the_edge():
    """An 8 px bar (rows 28..35) between two fingers closing across it (θ = 90°): the inner
    faces sit at ±w/2 and the bar's outer pixel centres at ±3.5, so at m = 0 any w > 7 is free
    (the fingers graze the bar's edge pixels); with a 1 px margin the faces must clear 4.5."""
    spec = make_gripper([(0, 0, 8, 10), (180, 0, 8, 10)])
    m = np.zeros((64, 64), bool)
    m[28:36, 10:54] = True
    free = lambda w, mg: not bool(score_pose(m, spec, math.pi / 2, w, QParams(margin=mg)).collision)
    assert free(7.01, 0.0) and not free(7.0, 0.0)
    assert not free(8.99, 1.0) and free(9.01, 1.0)


@pytest.mark.parametrize("seed", range(3))
def test_every_term_matches_the_numpy_copy(seed):
    rng = np.random.default_rng(seed)
    spec = random_spec(rng) if seed else get_gripper("3f-v2")
    mask = random_blob_masks(1, seed=10 + seed)[0]
    params = QParams(lam2=0.01, margin=[0.0, 0.7, 1.5][seed], centre_power=[1.0, 1.5, 2.0][seed],
                     overlap_bonus=3.0, through=5.0, through_offset=4.0, through_spread=0.1,
                     through_pad=[0.0, 2.0, 4.0][seed], min_q=[40.0, -math.inf, 45.0][seed])
    grid = make_grid(30.0, 8.0, (9, 49))
    q, f = (np.asarray(v) for v in score_jit(mask, spec, grid, params))
    th, w = (np.asarray(v) for v in grid.flat())
    ref = [q_full_np(mask, spec_to_np(spec), float(a), float(b), _prm(params))
           for a, b in zip(th, w)]
    np.testing.assert_allclose(q.reshape(-1), [r[0] for r in ref], rtol=1e-5, atol=1e-3)
    assert (f.reshape(-1) == [r[1] for r in ref]).all()
    # the bank and the direct renderer agree, through check and all
    direct = jax.vmap(score_pose, in_axes=(None, None, 0, 0, None))(mask, spec, th, w, params)
    assert (np.asarray(direct.feasible).reshape(-1) == f.reshape(-1)).all()


def test_through_check_by_hand():
    """The through lines sit at -o, 0, +o px along the closing axis: the object must reach o
    past the centre both ways along it. A 4 px tall bar passes closed along its length (θ = 0)
    when it is long, fails when it is short (±3.5 px < o = 6), and fails closed across it
    (θ = 90°: ±1.5 px); a 16 px tall block passes across."""
    spec = make_gripper([(0, 0, 8, 10), (180, 0, 8, 10)])
    p = QParams(through=10.0, through_offset=6.0, through_spread=0.05)
    long_bar = np.zeros((64, 64), bool)
    long_bar[30:34, 12:52] = True
    short_bar = np.zeros((64, 64), bool)
    short_bar[30:34, 28:36] = True
    block = np.zeros((64, 64), bool)
    block[24:40, 28:36] = True
    t = lambda m, th, w: score_pose(m, spec, th, w, p)
    assert bool(t(long_bar, 0.0, 45.0).through)
    assert not bool(t(long_bar, math.pi / 2, 13.0).through)
    assert not bool(t(short_bar, 0.0, 15.0).through)
    assert not bool(t(short_bar, 0.0, 15.0).feasible)
    assert bool(t(block, math.pi / 2, 21.0).through)
    off = QParams(through=0.0, through_offset=6.0)
    assert bool(score_pose(short_bar, spec, 0.0, 15.0, off).feasible)  # off: not required
    dq = float(t(long_bar, 0.0, 45.0).q - score_pose(long_bar, spec, 0.0, 45.0, off).q)
    assert dq == pytest.approx(10.0)


def _authors_step(mask, theta, w_a, n_fingers):
    """The authors' ``step`` (auto_labeling_revised.py) restated in their own units on our
    pixel-centre geometry: w_a the width scale, 224 px crop = 3.5 × our 64 px patch. Returns
    (reward_sum, done)."""
    size, c = 64, 31.5
    gap = 2 * w_a / 3 - 4  # fingers 4 px long centred at ±w_a/3 (15/45 of w_a)
    fingers = [(0.0, 0.0, 4.0, 6.0), (math.pi, 0.0, 4.0, 6.0)] if n_fingers == 2 else [
        (0.0, 0.0, 4.0, 6.0), (math.pi, 10.0, 4.0, 6.0), (math.pi, -10.0, 4.0, 6.0)]
    o, s = render_pose_np(fingers, None, 0.0, theta, gap, size)
    grasped = bool((s & mask).any())
    free = not bool((o & mask).any())
    reward = 10 if grasped else -10
    lines = []
    d224 = w_a / 8  # lateral spacing, 224 px
    for k in (-10, 0, 10):  # 224 px along the closing axis
        pts = []
        for n in (-2, -1, 0, 1, 2):
            x = (k * math.cos(theta) - n * d224 * math.sin(theta)) / 3.5
            y = (k * math.sin(theta) + n * d224 * math.cos(theta)) / 3.5
            col, row = math.floor(c + x + 0.5), math.floor(c - y + 0.5)
            pts.append(0 <= col < size and 0 <= row < size and bool(mask[row, col]))
        lines.append(any(pts))
    through = all(lines)
    reward += 10 if through else -10
    collide_reward = 30 if free else -30
    rows, cols = np.nonzero(s & mask)
    dist224 = 3.5 * math.hypot(cols.mean() - c, rows.mean() - c) if grasped else 3.5 * c * 2 ** .5
    pixels224 = 3.5 ** 2 * len(rows)
    total = reward + collide_reward + 0.01 * pixels224 - 0.5 * dist224 - 0.5 * w_a
    return total, grasped and free and through


@pytest.mark.parametrize("name,n", [("2f-authors", 2), ("3f-authors", 3)])
def test_authors_preset_reproduces_their_rules(name, n):
    spec = get_gripper(name)
    grid = named_grid("authors", spec)
    assert grid.shape == (72, 28)
    w_a = np.arange(31, 171, 5)
    np.testing.assert_allclose(np.asarray(grid.widths), 2 * w_a / 3 - 4, rtol=1e-6)
    params = q_preset("authors")
    for seed in (3, 4):
        mask = random_blob_masks(1, seed=seed)[0]
        q, f = (np.asarray(v) for v in score_jit(mask, spec, grid, params))
        for i in range(0, 72, 7):
            for j in range(0, 28, 3):
                total, done = _authors_step(mask, float(grid.thetas[i]), float(w_a[j]), n)
                assert q[i, j] - 3.0 == pytest.approx(total, abs=2e-3)  # their score = Q − 3
                assert f[i, j] == (done and total >= 0)


def test_presets_bad_values_and_records():
    assert set(Q_PRESETS) == set(Q_PRESET_NAMES)
    assert Q_PRESETS["paper"] == QParams()
    with pytest.raises(ValueError, match="unknown Q preset 'mine'.*paper, authors"):
        q_preset("mine")
    for kw, field in ((dict(margin=-0.5), "margin"), (dict(lam3=float("nan")), "lam3"),
                      (dict(r1=float("inf")), "r1"), (dict(centre_power=0.0), "centre_power"),
                      (dict(through_offset=-1.0), "through_offset")):
        with pytest.raises(ValueError, match=f"QParams.{field}"):
            QParams(**kw)
    assert q_params_dict(QParams()) == {"lam1": 1.0, "lam2": 0.002, "lam3": 0.02, "lam4": 0.1,
                                        "r1": 50.0}
    rec = q_params_dict(QParams(margin=1.0))
    assert rec["margin"] == 1.0 and QParams(**rec) == QParams(margin=1.0)
    spec = get_gripper("2f")
    bank = make_candidate_bank(spec, named_grid("coarse", spec), 64, 1.0)
    with pytest.raises(ValueError, match="margin 1.0 px but QParams.margin is 0.0"):
        score_bank(np.zeros((64, 64), bool), bank, QParams())
