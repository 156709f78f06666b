"""Benchmark: weak labelling throughput, hybgrax vs the NumPy reference, in one run.

    python experiments/bench_labeling.py                 # default: 2f, 3f-v1, 4f-v2
    python experiments/bench_labeling.py --grippers 2f --patches 4096 --ref-patches 4

For each gripper it scores the same object-mask patches with

* ``hybgrax``: the candidate bank (O and C of every candidate rendered once) and two matrix
  products per patch, ``jax.jit(jax.vmap(score_bank))`` plus ``weak_labels``, in batches;
* ``direct``: the same JAX maths but rendering every candidate for every patch
  (``vmap(vmap(score_pose))``), i.e. a vectorised rasterizer without the bank;
* ``numpy``: the per-candidate Python loop of ``tests/reference.py`` (what a NumPy/OpenCV port
  writes), on a few of the patches;

and prints patches/s for each and the ratios, for the training grid (36 × 11) and the exhaustive
grid (360 × 3), plus the single-patch latency of the exhaustive grid (bank prebuilt, jitted,
median of repeated calls). It also reports agreement on the reference patches. hybgrax is not an
approximation: it computes the same pixel sets, but in float32 where the reference uses
float64, so a pixel centre lying within float32 rounding (~1e-5 px) of a finger edge can fall on
the other side; on the exhaustive grid that flips a pixel in about one candidate per patch
(|dQ| ≈ 0.01: one pixel of R2 plus its centroid shift), never a feasibility decision so far.

Patches are ``random_blob_masks`` (unions of 1–3 rotated boxes/ellipses near the centre, the
kind of mask a tabletop object gives; swap in real patches with ``--masks FILE.npy``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from reference import random_blob_masks, score_grid_np  # noqa: E402

from hybgrax.grids import exhaustive_grid, training_grid  # noqa: E402
from hybgrax.grippers import get_gripper  # noqa: E402
from hybgrax.quality import (QParams, make_candidate_bank, score_bank, score_pose,  # noqa: E402
                             weak_labels)


def labeller(grid):
    def label(masks, bank, params):
        def one(m):
            t = score_bank(m, bank, params)
            return weak_labels(t.q, t.feasible, grid)
        return jax.vmap(one)(masks)
    return jax.jit(label)


def direct_labeller(spec, grid):
    th, w = grid.flat()

    def one(m, params):
        t = jax.vmap(score_pose, in_axes=(None, None, 0, 0, None))(m, spec, th, w, params)
        return weak_labels(t.q.reshape(grid.shape), t.feasible.reshape(grid.shape), grid)
    return jax.jit(jax.vmap(one, in_axes=(0, None)))


def timed(fn, reps=3):
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def bench_grid(name, spec, grid, masks, ref_masks, batch, direct_patches):
    params = QParams()
    t0 = time.perf_counter()
    bank = jax.block_until_ready(make_candidate_bank(spec, grid, masks.shape[1]))
    t_bank = time.perf_counter() - t0
    label = labeller(grid)
    jm = jnp.asarray(masks)
    chunks = [jm[i:i + batch] for i in range(0, len(jm), batch)]
    jax.block_until_ready(label(chunks[0], bank, params))  # compile
    t_fast = timed(lambda: [label(c, bank, params) for c in chunks])
    fast = len(masks) / t_fast

    direct = direct_labeller(spec, grid)
    dm = jm[:direct_patches]
    jax.block_until_ready(direct(dm, params))
    t_direct = timed(lambda: direct(dm, params), reps=2)
    direct_rate = direct_patches / t_direct

    t0 = time.perf_counter()
    refs = [score_grid_np(m, spec, grid.thetas, grid.widths) for m in ref_masks]
    np_rate = len(ref_masks) / (time.perf_counter() - t0)

    # agreement on the reference patches
    got = jax.vmap(lambda m: score_bank(m, bank, params))(jnp.asarray(ref_masks))
    feas_bad = sum(int((np.asarray(got.feasible[i]) != rf).sum()) for i, (_, rf) in enumerate(refs))
    diffs = [np.abs(np.asarray(got.q[i]) - rq) for i, (rq, _) in enumerate(refs)]
    dq = max(float(d.max()) for d in diffs)
    n_diff = sum(int((d > 1e-3).sum()) for d in diffs)
    a, w = grid.shape
    print(f"  {name:10s} grid {a}x{w}: hybgrax {fast:9.0f} patches/s | direct render "
          f"{direct_rate:7.0f}/s | numpy loop {np_rate:6.2f}/s | hybgrax/numpy {fast / np_rate:8.0f}x"
          f" | hybgrax/direct {fast / direct_rate:5.1f}x | bank build {t_bank * 1e3:.0f} ms | "
          f"agreement on {len(refs)} patch(es) x {a * w} candidates: {feas_bad} feasibility "
          f"mismatches, {n_diff} candidates with |dQ| > 1e-3, max |dQ| {dq:.1e}")
    return bank


def single_latency(spec, grid, bank, mask, reps=200):
    f = jax.jit(lambda m, b, p: weak_labels(*(lambda t: (t.q, t.feasible))(score_bank(m, b, p)),
                                            grid))
    m = jnp.asarray(mask)
    jax.block_until_ready(f(m, bank, QParams()))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f(m, bank, QParams()))
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grippers", nargs="+", default=["2f", "3f-v1", "4f-v2"])
    ap.add_argument("--patches", type=int, default=4096)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--ref-patches", type=int, default=3)
    ap.add_argument("--direct-patches", type=int, default=32)
    ap.add_argument("--masks", help="optional (N, 64, 64) bool .npy of real patches")
    args = ap.parse_args(argv)
    masks = (np.load(args.masks).astype(bool) if args.masks
             else random_blob_masks(args.patches, seed=0))
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}, {os.cpu_count()} cores; "
          f"{len(masks)} patches of {masks.shape[1]}x{masks.shape[2]}")
    for name in args.grippers:
        spec = get_gripper(name)
        print(f"{name}:")
        bench_grid("training", spec, training_grid(spec), masks, masks[:args.ref_patches],
                   args.batch, args.direct_patches)
        ex = exhaustive_grid(spec)
        bank = bench_grid("exhaustive", spec, ex, masks[: max(args.batch, 1024)],
                          masks[:1], args.batch, max(4, args.direct_patches // 8))
        print(f"  exhaustive single-patch latency (bank prebuilt, jitted): "
              f"{single_latency(spec, ex, bank, masks[0]):.2f} ms (paper's rule base: "
              f"1927-2457 ms)")


if __name__ == "__main__":
    main()
