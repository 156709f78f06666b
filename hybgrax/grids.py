"""Candidate grids over (θ, w): the paper's training, coarse, fine and rule-based grids.

A ``CandidateGrid`` is the outer product ``thetas × widths``; candidate ``(i, j)`` is
``(thetas[i], widths[j])`` and arrays of scores over a grid have shape ``(A, W)``.

=================  =====================  ==========================================
grid               steps (θ, w)           size for the width range [9, 49]
=================  =====================  ==========================================
``training``       10°, 4 px over [0, 360) 36 × 11 (paper §V-A, GAdaNext labels)
``coarse``         20°, 8 px               18 × 6  (first pass of coarse-to-fine)
``fine``           5°, 2 px around centre  5 × 5   (±10°, ±4 px: one coarse cell)
``exhaustive``     1°, 20 px               360 × 3 (the paper's rule-based baseline)
``authors``        5°, 10/3 px             72 × 13 (the authors' labeller: w_a step 5)
=================  =====================  ==========================================

Widths run from the range minimum up in steps while they stay within the maximum.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from flax import struct

__all__ = [
    "CandidateGrid",
    "make_grid",
    "training_grid",
    "coarse_grid",
    "exhaustive_grid",
    "fine_grid",
    "named_grid",
    "authors_grid",
    "GRIDS",
]


@struct.dataclass
class CandidateGrid:
    """Attributes: thetas: (A,) float32 radians; widths: (W,) float32 px."""

    thetas: jnp.ndarray
    widths: jnp.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """(A, W): number of angles and of widths."""
        return (int(np.shape(self.thetas)[0]), int(np.shape(self.widths)[0]))

    def flat(self):
        """Every candidate: (A*W,) thetas and (A*W,) widths, row-major over (A, W)."""
        a, w = self.shape
        th = jnp.repeat(jnp.asarray(self.thetas), w)
        wd = jnp.tile(jnp.asarray(self.widths), a)
        return th, wd


def _width_range(width_range) -> tuple[float, float]:
    if hasattr(width_range, "width_min"):  # a GripperSpec
        return float(width_range.width_min), float(width_range.width_max)
    lo, hi = (float(v) for v in width_range)
    if not hi >= lo:
        raise ValueError(f"empty width range {width_range!r}")
    return lo, hi


def make_grid(theta_step_deg: float, width_step: float, width_range=(9.0, 49.0)) -> CandidateGrid:
    """θ in [0°, 360°) by ``theta_step_deg``; w from the range minimum by ``width_step``.

    Args:
      theta_step_deg: angle step in degrees (> 0).
      width_step: width step in pixels (> 0).
      width_range: (min, max) in pixels, or a GripperSpec (its width range).
    """
    if not (theta_step_deg > 0 and width_step > 0):
        raise ValueError(f"grid steps must be positive, got ({theta_step_deg}, {width_step})")
    lo, hi = _width_range(width_range)
    n_theta = int(math.ceil(360.0 / theta_step_deg - 1e-9))
    thetas = np.deg2rad(np.arange(n_theta, dtype=np.float64) * theta_step_deg)
    n_w = int(math.floor((hi - lo) / width_step + 1e-6)) + 1
    widths = lo + np.arange(n_w, dtype=np.float64) * width_step
    return CandidateGrid(thetas=np.asarray(thetas, np.float32), widths=np.asarray(widths, np.float32))


def training_grid(width_range=(9.0, 49.0)) -> CandidateGrid:
    """(10°, 4 px): the grid GAdaNext is trained on; 36 × 11 on [9, 49]."""
    return make_grid(10.0, 4.0, width_range)


def coarse_grid(width_range=(9.0, 49.0)) -> CandidateGrid:
    """(20°, 8 px): the coarse pass of coarse-to-fine prediction; 18 × 6 on [9, 49]."""
    return make_grid(20.0, 8.0, width_range)


def exhaustive_grid(width_range=(9.0, 49.0)) -> CandidateGrid:
    """(1°, 20 px): the paper's rule-based search; 360 × 3 on [9, 49]."""
    return make_grid(1.0, 20.0, width_range)


def fine_grid(theta_center, width_center, width_range=(9.0, 49.0), *, theta_step_deg=5.0,
              width_step=2.0, theta_span_deg=10.0, width_span=4.0) -> CandidateGrid:
    """(5°, 2 px) candidates within ±10°, ±4 px of a centre (traceable: centre may be traced).

    Widths are clipped to the range, so near its ends some candidates repeat.

    Args:
      theta_center: () radians. width_center: () px.
      width_range: (min, max) px, or a GripperSpec (which may be traced, e.g. under jit/vmap).
    """
    if hasattr(width_range, "width_min"):  # a GripperSpec, possibly traced
        lo, hi = width_range.width_min, width_range.width_max
    else:
        lo, hi = _width_range(width_range)
    n_t = int(round(theta_span_deg / theta_step_deg))
    n_w = int(round(width_span / width_step))
    dt = np.deg2rad(np.arange(-n_t, n_t + 1) * theta_step_deg).astype(np.float32)
    dw = (np.arange(-n_w, n_w + 1) * width_step).astype(np.float32)
    thetas = jnp.mod(jnp.asarray(theta_center, jnp.float32) + dt, 2 * jnp.pi)
    widths = jnp.clip(jnp.asarray(width_center, jnp.float32) + dw, lo, hi)
    return CandidateGrid(thetas=thetas, widths=widths)


def authors_grid(width_range=(9.0, 49.0)) -> CandidateGrid:
    """(5°, 10/3 px): the authors' labelling grid (θ every 5°, their width scale w_a every 5,
    i.e. 10/3 px of opening); 72 × 28 on the ``2f-authors`` range."""
    return make_grid(5.0, 10.0 / 3.0, width_range)


GRIDS = {"train": training_grid, "coarse": coarse_grid, "exhaustive": exhaustive_grid,
         "authors": authors_grid}


def named_grid(name: str, width_range=(9.0, 49.0)) -> CandidateGrid:
    """``train``, ``coarse``, ``exhaustive`` or ``authors``."""
    if name not in GRIDS:
        raise ValueError(f"unknown grid {name!r}; choose one of {', '.join(GRIDS)}")
    return GRIDS[name](width_range)
