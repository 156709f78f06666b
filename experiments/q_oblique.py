"""Where exhaustive Q closes a parallel gripper on a flat rectangle, by width step.

A 27 × 60 px rectangle (a 5.4 × 12 cm phone at the training scale) drawn on a 64 px patch with
its long axis at 25° and at 70°; the best feasible (θ, w) of the 2f over a 1° angle grid with
width steps of 20 px (the rule-based search's ``exhaustive_grid``), 4 px (the training grid's)
and 1 px, for the ``paper``, ``labels`` and ``authors`` Q presets; printed: how far that
closing is from the rectangle's short axis (0° = straight across).

    python experiments/q_oblique.py
"""

from __future__ import annotations

import cv2
import jax.numpy as jnp
import numpy as np

from hybgrax import get_gripper
from hybgrax.grids import make_grid
from hybgrax.q_params import q_preset
from hybgrax.quality import score_candidates

S = 64


def rectangle(long_deg: float) -> np.ndarray:
    """(S, S) bool: the 27 × 60 px rectangle, its long axis at ``long_deg`` in the image."""
    m = np.zeros((S, S), np.uint8)
    box = cv2.boxPoints(((31.5, 31.5), (60, 27), -long_deg))
    cv2.fillPoly(m, [np.round(box).astype(np.int32)], 1)
    return m.astype(bool)


def short_axis_deg(mask: np.ndarray) -> float:
    """The mask's minor principal axis, degrees in [0, 180), counter-clockwise as seen."""
    ys, xs = np.nonzero(mask)
    _, vec = np.linalg.eigh(np.cov(np.stack([xs, -ys])))
    return float(np.degrees(np.arctan2(vec[1, 0], vec[0, 0])) % 180)


def main() -> None:
    spec = get_gripper("2f")
    print("| long axis | Q preset | width step 20 px | 4 px | 1 px |")
    print("|---|---|---|---|---|")
    for long_deg in (25.0, 70.0):
        mask = rectangle(long_deg)
        short = short_axis_deg(mask)
        for preset in ("paper", "labels", "authors"):
            cells = []
            for step in (20.0, 4.0, 1.0):
                grid = make_grid(1.0, step, (9.0, 49.0))
                q, ok = score_candidates(jnp.asarray(mask), spec, grid, q_preset(preset))
                q = np.where(np.asarray(ok), np.asarray(q), -np.inf)
                a, w = np.unravel_index(np.argmax(q), q.shape)
                th = float(np.degrees(float(grid.thetas[a])) % 180)
                off = abs((th - short + 90) % 180 - 90)
                cells.append(f"{off:.1f}° (w {float(grid.widths[w]):.0f})")
            print(f"| {long_deg:.0f}° | {preset} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
