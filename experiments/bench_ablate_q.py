"""Benchmark: K Q settings labelling a patch set in one compiled call vs one labelling per setting.

    python experiments/bench_ablate_q.py --patches DATA/patches/val/2f --limit 2048

Side by side in one process, on the same depth patches of a ``hybgrax label`` patch set (the
training grid, N_l = 10 labels, masks from depth as ``hybgrax label`` makes them):

* ``one call``: ``experiments/ablate_q.py``'s ``make_label_all`` — ``jax.vmap`` over the
  stacked settings of ``jax.vmap`` over patches — jitted once and run once (compilation
  included), after the object masks are made once;
* ``per setting``: for each setting what ``hybgrax label`` does, ``make_labeller(spec, grid,
  params)`` (its candidate bank and its jit) then labelling every patch in batches of 256
  (compilation included, as K separate runs would have it; process start and file I/O, which
  separate runs would add, are not counted);
* ``per setting, warm``: K labellings' worth of work with a compiled labeller reused (one per
  margin, since the bank depends on it; timing only, its labels are not compared): the floor
  of the sequential way, were compilation free.

Prints seconds for each and the ratios, and checks that the one call's labels equal the
per-setting labels.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from ablate_q import make_label_all, settings  # noqa: E402

from hybgrax.data.patches import make_labeller  # noqa: E402
from hybgrax.data.shards import evenly_spaced, load_patch_set  # noqa: E402
from hybgrax.depth import object_mask_from_depth  # noqa: E402
from hybgrax.grids import training_grid  # noqa: E402
from hybgrax.grippers import get_gripper  # noqa: E402
from hybgrax.quality import stack_q_params  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patches", required=True, help="one gripper's patch set")
    ap.add_argument("--gripper", default=None, help="default: the patch set's")
    ap.add_argument("--limit", type=int, default=2048)
    ap.add_argument("--settings", type=int, default=16, help="how many of ablate_q's settings")
    args = ap.parse_args()

    ps = load_patch_set(args.patches)
    spec = get_gripper(args.gripper or ps.manifest["config"]["gripper"]["name"])
    grid = training_grid(spec)
    depth = ps.get(evenly_spaced(len(ps), args.limit), ["depth"])["depth"].astype(np.float32)
    named = settings()[:args.settings]
    params = [p for _, p in named]
    n, k = len(depth), len(params)
    print(f"{spec.name}: {k} settings × {n} patches, training grid {grid.shape}")

    t0 = time.perf_counter()
    masks = jax.jit(jax.vmap(lambda d: object_mask_from_depth(d, min_height=0.01)))(depth)
    fn = make_label_all(spec, grid)
    one = jax.block_until_ready(fn(stack_q_params(params), masks))
    t_one = time.perf_counter() - t0

    dummy = np.zeros(depth.shape, bool)
    t0 = time.perf_counter()
    seq = []
    for p in params:
        lab = make_labeller(spec, grid, p)
        seq.append(np.concatenate([lab(depth[i:i + 256], dummy[i:i + 256])["label_index"]
                                   for i in range(0, n, 256)]))
    t_seq = time.perf_counter() - t0

    # warm: one compiled labeller per margin (the bank depends on it), params traced
    warm = {}
    for p in params:
        key = float(p.margin)
        if key not in warm:
            warm[key] = make_labeller(spec, grid, p)
            warm[key](depth[:256], dummy[:256])
    t0 = time.perf_counter()
    for p in params:
        lab = warm[float(p.margin)]
        for i in range(0, n, 256):
            lab(depth[i:i + 256], dummy[i:i + 256])
    t_warm = time.perf_counter() - t0

    same = all(np.array_equal(np.asarray(one.index[j]), seq[j]) for j in range(k))
    print(f"one call (compile included)        {t_one:7.2f} s")
    print(f"per setting (compile included)     {t_seq:7.2f} s   ratio {t_seq / t_one:5.2f}×")
    print(f"per setting, warm (labelling only) {t_warm:7.2f} s   ratio {t_warm / t_one:5.2f}×")
    print(f"labels identical to the per-setting ones: {same}")


if __name__ == "__main__":
    main()
