import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import render_pose_np, spec_to_np

from hybgrax.grippers import PRESETS, get_gripper, make_gripper
from hybgrax.render import finger_coords, pixel_grid, render_open, render_pose, render_sweep


def random_spec(rng):
    n = int(rng.integers(1, 5))
    for _ in range(100):
        fingers = [(float(rng.uniform(0, 360)), float(rng.uniform(-6, 6)),
                    float(rng.uniform(2, 12)), float(rng.uniform(1, 9))) for _ in range(n)]
        palm = ((float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3))),
                (float(rng.uniform(2, 8)), float(rng.uniform(2, 20)))) if rng.random() < 0.3 else None
        try:
            return make_gripper(fingers, width_range=(9, 49), palm=palm,
                                close_distance=float(rng.choice([0.0, 2.0])))
        except ValueError:
            continue
    raise RuntimeError("no valid random spec")


def test_parity_with_numpy_on_random_specs_and_poses():
    rng = np.random.default_rng(0)
    jitted = jax.jit(render_pose, static_argnums=3)
    for _ in range(12):
        spec = random_spec(rng)
        size = int(rng.choice([31, 64]))
        for _ in range(4):
            theta = float(rng.uniform(-math.pi, 2 * math.pi))
            width = float(rng.uniform(9, 49))
            o, c = jitted(spec, jnp.float32(theta), jnp.float32(width), size)
            ro, rc = render_pose_np(*spec_to_np(spec), np.float32(theta), np.float32(width), size)
            assert (np.asarray(o) == ro).all() and (np.asarray(c) == rc).all()


@pytest.mark.parametrize("name", PRESETS)
def test_parity_presets_axis_aligned(name):
    spec = get_gripper(name)
    for deg in (0, 90, 180, 270, 45):
        th = math.radians(deg)
        o, c = render_pose(spec, th, 21.0)
        ro, rc = render_pose_np(*spec_to_np(spec), np.float32(th), 21.0)
        assert (np.asarray(o) == ro).all() and (np.asarray(c) == rc).all()


def test_hand_worked_two_finger_at_zero():
    spec = make_gripper([(0, 0, 8, 10), (180, 0, 8, 10)])
    o = np.asarray(render_open(spec, 0.0, 9.0))
    c = np.asarray(render_sweep(spec, 0.0, 9.0))
    # centre 31.5: x = col - 31.5 in [4.5, 12.5) -> cols 36..43; |y| <= 5 -> rows 27..36
    expect = np.zeros((64, 64), bool)
    expect[27:37, 36:44] = True
    expect[27:37, 20:28] = True
    assert (o == expect).all()
    sweep = np.zeros((64, 64), bool)
    sweep[27:37, 32:44] = True  # x in [0, 12.5)
    sweep[27:37, 20:32] = True
    assert (c == sweep).all()
    assert (o <= c).all()  # the sweep contains the open fingers


def test_rotation_by_90_rotates_the_mask():
    spec = get_gripper("3f-v1")
    o0, c0 = render_pose(spec, 0.3, 25.0)
    o1, c1 = render_pose(spec, 0.3 + math.pi / 2, 25.0)
    # CCW in the image by 90 degrees = np.rot90 (counter-clockwise)
    assert (np.rot90(np.asarray(o0)) == np.asarray(o1)).all()
    assert (np.rot90(np.asarray(c0)) == np.asarray(c1)).all()


def test_vmap_matches_loop_and_jit_matches_eager():
    spec = get_gripper("4f-v1")
    th = jnp.linspace(0, 6, 7)
    w = jnp.linspace(9, 49, 7)
    vo, vc = jax.vmap(render_pose, in_axes=(None, 0, 0))(spec, th, w)
    for i in range(7):
        o, c = render_pose(spec, th[i], w[i])
        assert (vo[i] == o).all() and (vc[i] == c).all()
    jo, _ = jax.jit(render_pose)(spec, th[3], w[3])
    assert (jo == vo[3]).all()


def test_wider_opening_moves_fingers_out():
    spec = get_gripper("2f")
    n = [int(np.asarray(render_open(spec, 0.0, w)).sum()) for w in (9.0, 29.0, 49.0)]
    assert n[0] == n[1] == n[2] == 160  # same finger area while inside the patch
    sweeps = [int(np.asarray(render_sweep(spec, 0.0, w)).sum()) for w in (9.0, 29.0, 49.0)]
    assert sweeps[0] < sweeps[1] < sweeps[2]


def _palm_only(palm, theta, margin=0.0, size=64):
    """The open footprint of a gripper whose two fingers stand far outside the palm."""
    spec = make_gripper([(0, 0, 4, 2), (180, 0, 4, 2)], width_range=(9, 49), palm=palm)
    o = np.asarray(render_open(spec, theta, 40.0, size, margin))
    x, y = pixel_xy(size)
    along = x * math.cos(theta) + y * math.sin(theta)
    return o & ~(np.abs(along) >= 19 - margin)  # |s| ≥ w/2 − m holds only the fingers


def pixel_xy(size):
    idx = np.arange(size) - (size - 1) / 2
    return np.broadcast_to(idx[None], (size, size)), np.broadcast_to(-idx[:, None], (size, size))


def test_palm_hand_worked_edges_margin_and_rotation():
    """The palm is |p − c| ≤ size/2 (+ margin) in the gripper frame (render.py's docstring),
    closed: a 5 × 9 px palm's edges at ±2.5 and ±4.5 px fall on pixel centres (S = 64, centre
    31.5) and are inside; a 1 px margin adds a pixel on every side; θ = 90° swaps the axes."""
    expect = np.zeros((64, 64), bool)
    expect[27:37, 29:35] = True  # |y| ≤ 4.5 → rows 27..36; |x| ≤ 2.5 → cols 29..34
    assert (_palm_only(((0, 0), (5, 9)), 0.0) == expect).all()
    grown = np.zeros((64, 64), bool)
    grown[26:38, 28:36] = True  # ≤ 5.5 and ≤ 3.5
    assert (_palm_only(((0, 0), (5, 9)), 0.0, margin=1.0) == grown).all()
    assert (_palm_only(((0, 0), (5, 9)), math.pi / 2) == expect.T).all()
    shifted = np.zeros((64, 64), bool)
    shifted[25:35, 31:37] = True  # centre (2, 2): x ∈ [−0.5, 4.5], y ∈ [−2.5, 6.5]
    assert (_palm_only(((2, 2), (5, 9)), 0.0) == shifted).all()
    small = np.zeros((64, 64), bool)
    small[30:34, 31:33] = True  # a palm under 2 px: half-sizes 0.75, 1.5
    assert (_palm_only(((0, 0), (1.5, 3)), 0.0) == small).all()
    assert (_palm_only(((0, 0), (3, 1.5)), 0.0) == small.T).all()


@pytest.mark.parametrize("margin", [0.0, 0.8])
def test_palm_with_margin_matches_numpy_on_random_poses(margin):
    rng = np.random.default_rng(7)
    for _ in range(6):
        spec = make_gripper([(0, 0, 6, 4), (180, 1, 6, 4)], width_range=(9, 49),
                            palm=((float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3))),
                                  (float(rng.uniform(2, 8)), float(rng.uniform(2, 20)))))
        theta, width = float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(9, 49))
        o, c = render_pose(spec, theta, width, 64, margin)
        ro, rc = render_pose_np(*spec_to_np(spec), np.float32(theta), np.float32(width), 64,
                                margin)
        assert (np.asarray(o) == ro).all() and (np.asarray(c) == rc).all()


def test_pixel_grid_definition_and_bad_sizes():
    x, y = pixel_grid(3)
    assert x.dtype == y.dtype == np.float32
    assert x.tolist() == [[-1, 0, 1]] * 3 and y.tolist() == [[1, 1, 1], [0, 0, 0], [-1, -1, -1]]
    assert pixel_grid(1)[0].tolist() == [[0.0]] and pixel_grid(1)[1].tolist() == [[0.0]]
    for bad in (0, -2, 2.5):
        with pytest.raises(ValueError, match=f"patch size must be a positive int, got {bad}"):
            pixel_grid(bad)


def test_render_sweep_and_open_honour_the_size():
    spec = get_gripper("3f-v1")
    for size in (31, 48):
        o, c = render_pose(spec, 0.4, 21.0, size)
        assert (np.asarray(render_sweep(spec, 0.4, 21.0, size)) == np.asarray(c)).all()
        assert (np.asarray(render_open(spec, 0.4, 21.0, size)) == np.asarray(o)).all()


def test_coordinates_stay_float32_with_x64_enabled():
    """``pixel_grid`` and ``finger_coords`` are float32 (their docstrings), also for a user who
    runs JAX with 64-bit floats and passes a float64 θ: the snapping to 1/1024 px and every
    boundary tie are decided in float32, as the NumPy reference decides them."""
    spec = get_gripper("3f-v1")
    with jax.enable_x64(True):
        s, l = finger_coords(spec, np.float64(0.3), 16)
        assert s.dtype == l.dtype == jnp.float32
        o, c = render_pose(spec, np.float64(0.3), np.float64(21.0), 32, np.float64(0.5))
    o32, c32 = render_pose(spec, 0.3, 21.0, 32, 0.5)
    assert (np.asarray(o) == np.asarray(o32)).all() and (np.asarray(c) == np.asarray(c32)).all()
