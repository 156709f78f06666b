"""The candidate grids, pinned to their definitions (``hybgrax.grids`` docstring table): every
angle and width written out by hand, the wrap and clipping of the fine grid, the row-major
flattening, and the errors."""

import numpy as np
import pytest

from hybgrax.grids import (GRIDS, authors_grid, coarse_grid, exhaustive_grid, fine_grid,
                           make_grid, named_grid, training_grid)
from hybgrax.grippers import get_gripper


def _deg(grid):
    return np.round(np.rad2deg(np.asarray(grid.thetas, np.float64)), 4)


@pytest.mark.parametrize("make,theta_step,widths", [
    (training_grid, 10, [9, 13, 17, 21, 25, 29, 33, 37, 41, 45, 49]),
    (coarse_grid, 20, [9, 17, 25, 33, 41, 49]),
    (exhaustive_grid, 1, [9, 29, 49]),
    (authors_grid, 5, [9 + 10 * i / 3 for i in range(13)]),
])
def test_named_grids_on_the_paper_range(make, theta_step, widths):
    g = make((9.0, 49.0))
    assert _deg(g).tolist() == list(range(0, 360, theta_step))
    np.testing.assert_allclose(g.widths, widths, rtol=0, atol=1e-5)
    assert g.shape == (360 // theta_step, len(widths))
    assert g.thetas.dtype == np.float32 and g.widths.dtype == np.float32


def test_named_grid_is_the_function_of_that_name_and_takes_a_gripper():
    spec = get_gripper("3f-v1")
    for name, make in GRIDS.items():
        a, b = named_grid(name, spec), make((float(spec.width_min), float(spec.width_max)))
        assert np.array_equal(a.thetas, b.thetas) and np.array_equal(a.widths, b.widths)
    assert sorted(GRIDS) == ["authors", "coarse", "exhaustive", "train"]
    with pytest.raises(ValueError, match="unknown grid 'fine'; choose one of train, coarse, "
                                         "exhaustive, authors$"):
        named_grid("fine")


@pytest.mark.parametrize("make,steps", [(training_grid, (10, 4)), (coarse_grid, (20, 8)),
                                        (exhaustive_grid, (1, 20)), (authors_grid, (5, 10 / 3))])
def test_named_grids_follow_the_width_range_they_are_given(make, steps):
    g = make((5.0, 30.0))
    n = int(np.floor(25 / steps[1] + 1e-6)) + 1
    np.testing.assert_allclose(g.widths, 5 + steps[1] * np.arange(n), atol=1e-5)
    assert g.shape == (round(360 / steps[0]), n)


def test_make_grid_steps_that_do_not_divide_the_ranges():
    """θ covers [0, 360) without reaching 360; widths stop at the last step within the max."""
    g = make_grid(7.0, 4.0, (9.0, 48.5))
    assert _deg(g).tolist() == [7 * i for i in range(52)]  # 357° last, 364° not
    assert np.asarray(g.widths).tolist() == [9, 13, 17, 21, 25, 29, 33, 37, 41, 45]
    one = make_grid(90.0, 5.0, (20.0, 20.0))  # a fixed opening: one width
    assert _deg(one).tolist() == [0, 90, 180, 270] and np.asarray(one.widths).tolist() == [20]
    # a step that lands on the max up to float rounding keeps the max
    assert np.asarray(make_grid(10.0, 0.1, (0.0, 0.3)).widths).size == 4


def test_flat_is_row_major_over_thetas_then_widths():
    g = make_grid(120.0, 10.0, (10.0, 30.0))
    th, wd = g.flat()
    assert np.round(np.rad2deg(np.asarray(th))).tolist() == [0, 0, 0, 120, 120, 120,
                                                             240, 240, 240]
    assert np.asarray(wd).tolist() == [10, 20, 30] * 3


def test_fine_grid_wraps_angles_and_clips_widths():
    g = fine_grid(np.deg2rad(355.0), 10.0, (9.0, 49.0))
    assert _deg(g).tolist() == [345, 350, 355, 0, 5]
    assert np.asarray(g.widths).tolist() == [9, 9, 10, 12, 14]  # 6 and 8 clipped to 9
    top = fine_grid(0.0, 48.0, (9.0, 49.0), theta_step_deg=2.0, width_step=1.0,
                    theta_span_deg=4.0, width_span=2.0)
    assert _deg(top).tolist() == [356, 358, 0, 2, 4]
    assert np.asarray(top.widths).tolist() == [46, 47, 48, 49, 49]
    spec = get_gripper("2f")  # a GripperSpec gives its own range
    assert np.asarray(fine_grid(1.0, 100.0, spec).widths).max() == float(spec.width_max)


@pytest.mark.parametrize("args,needle", [
    ((0.0, 4.0), "grid steps must be positive"),
    ((10.0, -1.0), "grid steps must be positive"),
    ((10.0, 0.0), "grid steps must be positive"),
    ((10.0, 4.0, (49.0, 9.0)), "empty width range"),
])
def test_bad_grids_are_refused(args, needle):
    with pytest.raises(ValueError, match=needle):
        make_grid(*args)
