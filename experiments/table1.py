"""Paper Table I at patch level: SR and latency of the rule base, only GAdaNext, only DRLR and
GAdaNext + DRLR (HybGrasp) on our synthetic test split, five paper grippers.

Each method is the pipeline's own stage (``hybgrax.pipeline.HybGrasp.poses``, shipped
checkpoints) on a labelled test patch (``hybgrax label`` output, the patch at a
physics-verified parallel label's centre): it sees the RGB-D patch and the object mask derived
from its depth (dilated as in the pipeline: ``default_margin_px``, none with the shipped
policies, whose Q carries a 2 px margin); success is DESIGN.md's patch
check on the ground-truth mask (open footprint misses it, closing sweep touches it), the
paper's criterion. ``drlr`` starts from a uniform random pose (seeded by the patch index).
Latency: median ms of one patch through the jitted stage, batch 1, after a warm-up.

Needs the test patch sets (experiments/README "The project's dataset"):

    hybgrax synth --out DATA/synth/test --scenes 200 --split test --seed 2 --workers 2
    for g in 2f 3f-v1 3f-v2 4f-v1 4f-v2; do
      hybgrax label --dataset DATA/synth/test --gripper $g --out DATA/patches/test/$g; done
    python experiments/table1.py --patches DATA/patches/test --limit 512

Results: ``experiments/results/table1.{md,csv,png}``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from tablelib import bar_figure, write_table

GRIPPERS = ("2f", "3f-v1", "3f-v2", "4f-v1", "4f-v2")
METHODS = ("rule", "gadanext", "drlr", "hybgrasp")
LABEL = {"rule": "Rule base", "gadanext": "Only GAdaNext", "drlr": "Only DRLR",
         "hybgrasp": "GAdaNext + DRLR"}
PAPER = {  # Table I: SR %, latency ms
    "rule": [(None, 1927), (None, 2215), (None, 2232), (None, 2450), (None, 2457)],
    "gadanext": [(74.5, 25.1), (76.1, 28.08), (73.6, 26.3), (70.0, 24.74), (67.1, 26.4)],
    "drlr": [(73.3, 101.5), (64.7, 103.7), (58.9, 118.1), (66.4, 120.5), (40.7, 129.3)],
    "hybgrasp": [(89.6, 127.0), (90.34, 131.7), (88.3, 144.7), (85.6, 153.7), (89.4, 157.0)],
}


def evaluate(model, data: dict, batch: int, reps: int):
    import jax
    import jax.numpy as jnp

    from hybgrax.train.gadanext import patch_success

    run = jax.jit(lambda m, rgb, dep, idx: m.poses(rgb, dep, m.observe(dep), None, idx)[:2])
    ok = []
    n = len(data["depth"])
    for i in range(0, n, batch):
        sl = slice(i, min(i + batch, n))
        idx = np.arange(sl.start, sl.stop, dtype=np.int32)
        pad = batch - len(idx)  # fixed shapes: one compile
        take = lambda a: np.concatenate([a[sl], np.repeat(a[sl][-1:], pad, 0)])  # noqa: E731
        th, w = run(model, take(data["rgb"]), take(data["depth"]),
                    np.concatenate([idx, np.full(pad, idx[-1], np.int32)]))
        good = patch_success(th, w, jnp.asarray(take(data["mask_gt"])), model.spec)
        ok.append(np.asarray(good)[:len(idx)])
    one = (data["rgb"][:1], data["depth"][:1], np.zeros(1, np.int32))
    jax.block_until_ready(run(model, *one))
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(run(model, *one))
        ts.append(1e3 * (time.perf_counter() - t))
    return float(np.concatenate(ok).mean()), float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patches", required=True, help="folder of <gripper>/ patch sets")
    ap.add_argument("--limit", type=int, default=512, help="patches per gripper (evenly spaced)")
    ap.add_argument("--grippers", nargs="+", default=list(GRIPPERS))
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--reps", type=int, default=20)
    args = ap.parse_args()

    from hybgrax.data.shards import evenly_spaced, load_patch_set
    from hybgrax.pipeline import HybGrasp

    res = {}
    for g in args.grippers:
        ps = load_patch_set(os.path.join(args.patches, g))
        idx = evenly_spaced(len(ps), args.limit)
        data = ps.get(idx, ["rgb", "depth", "mask_gt"])
        data["depth"] = data["depth"].astype(np.float32)
        for m in args.methods:
            sr, ms = evaluate(HybGrasp.shipped(g, m), data, args.batch, args.reps)
            res[g, m] = (sr, ms, len(idx))
            print(f"{g:6s} {m:9s} SR {100 * sr:5.1f} %  {ms:7.1f} ms  ({len(idx)} patches)",
                  flush=True)
    header = ["method"] + [f"{g} SR / ms" for g in args.grippers] + ["paper SR / ms (Titan V)"]
    rows = []
    for m in args.methods:
        cells = [f"{100 * res[g, m][0]:.1f} / {res[g, m][1]:.1f}" for g in args.grippers]
        paper = "; ".join(f"{'–' if s is None else s} / {t}" for s, t in PAPER[m])
        rows.append([LABEL[m]] + cells + [paper])
    n = res[args.grippers[0], args.methods[0]][2]
    print(write_table("table1", header, rows,
                      f"Table I at patch level on our synthetic test split ({n} patches per "
                      f"gripper, evenly spaced): SR % (DESIGN.md patch check on the true mask) /"
                      f" ms per patch on this CPU, `python experiments/table1.py --patches "
                      f"{args.patches} --limit {args.limit}`. Paper: Jacquard, per gripper in "
                      f"the order {', '.join(GRIPPERS)}."))
    bar_figure("table1", list(args.grippers),
               {LABEL[m]: [100 * res[g, m][0] for g in args.grippers] for m in args.methods},
               "patch success (%)", "Table I (patch level), synthetic test split")


if __name__ == "__main__":
    main()
