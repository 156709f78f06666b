"""Latency of the whole pipeline per grasp on this machine: per stage and in total, batch 1
and batched, beside the paper's Table I times (Titan V + i9: HybGrasp 127–157 ms, only GAdaNext
25–28 ms, only DRLR 102–129 ms, the rule base 1 927–2 457 ms per gripper).

Input: the packaged 224×224 sample scene (``hybgrax.images.sample_scene_paths``), shipped
checkpoints, ``k`` GR-ConvNet points (default 5). For each variant:

* ``fused``: ``HybGrasp.__call__`` (one jitted, vmapped function), median of ``--reps`` calls
  after a warm-up (compilation excluded), with the default cascade (points evaluated in
  GR-ConvNet's order until one is feasible) and with ``cascade=False`` (all k evaluated);
* ``stages``: ``HybGrasp.timed`` — prepare, localize, crop, pose, choose — medians;
* ``batched``: a batch of ``--batch`` copies of the scene (flipped alternately), ms per image;
  then, for the first variant, that batch path (GR-ConvNet, points and patches vmapped, the
  cascade mapped one image at a time) against the whole pipeline vmapped, interleaved, and
  their ratio.

Target (pipeline issue): ≤ 50 ms per grasp, batch 1, k = 5, on this 2-core CPU. The machine
is shared: compare figures from one run only.

    python experiments/bench_pipeline.py [--reps 20] [--gripper 3f-v1] [--k 5] [--batch 8]
    python experiments/bench_pipeline.py --variants hybgrasp --also surface:descend=surface

``--also NAME:KEY=VALUE,…`` times the first variant with those ``HybGrasp`` fields changed
too, interleaved with the default's calls, and prints the ratio (``surface`` above: the grasp
height's rule for enclosing grasps against the plain 3 cm rule).
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

from bench_models import _median_ms  # the same timing rule as the models' benchmark

PAPER_MS = {"hybgrasp": (127.0, 157.0), "gadanext": (24.7, 28.1), "drlr": (101.5, 129.3),
            "rule": (1927.0, 2457.0), "pm": (None, None)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--gripper", default="3f-v1")
    ap.add_argument("--k", type=int, default=5)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--variants", nargs="+",
                    default=["hybgrasp", "gadanext", "drlr", "rule", "pm"])
    ap.add_argument("--also", action="append", default=[], metavar="NAME:KEY=VALUE,...")
    args = ap.parse_args()

    import cv2
    import jax

    from hybgrax.images import read_image, sample_scene_paths
    from hybgrax.pipeline import HybGrasp

    r, d, _ = sample_scene_paths()
    rgb = cv2.cvtColor(read_image(r, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    depth = read_image(d).astype(np.float32)
    flip = lambda a, i: a if i % 2 == 0 else np.ascontiguousarray(a[:, ::-1])  # noqa: E731
    rgbs = np.stack([flip(rgb, i) for i in range(args.batch)])
    depths = np.stack([flip(depth, i) for i in range(args.batch)])
    res = {"device": str(jax.devices()[0]), "cpus": os.cpu_count(), "gripper": args.gripper,
           "k": args.k, "image": list(rgb.shape[:2]), "variants": {}}
    print(f"{args.gripper}, k = {args.k}, 224×224 sample scene, {res['device']}, "
          f"{res['cpus']} CPUs; ms per grasp (median of {args.reps})")
    print(f"{'variant':9s} {'fused':>7s} {'all-k':>7s} {'batched':>8s}   stages (timed)"
          f"{'':30s} paper (Titan V)")
    for v in args.variants:
        m = HybGrasp.shipped(args.gripper, v, k=args.k)
        full = m.configured(cascade=False)
        fused = _median_ms(lambda: m(rgb, depth), args.reps)
        allk = _median_ms(lambda: full(rgb, depth), args.reps)
        batched = _median_ms(lambda: m(rgbs, depths), max(3, args.reps // 4)) / args.batch
        _, stages = m.timed(rgb, depth, repeats=args.reps)
        lo, hi = PAPER_MS[v]
        paper = "–" if lo is None else f"{lo:.0f}–{hi:.0f}"
        st = " ".join(f"{k} {stages[k]:.1f}" for k in ("localize", "pose", "prepare", "crop",
                                                       "choose"))
        print(f"{v:9s} {fused:7.1f} {allk:7.1f} {batched:8.1f}   {st} "
              f"({stages['points_evaluated']} pt)  {paper}", flush=True)
        res["variants"][v] = dict(fused_ms=fused, all_k_ms=allk, batched_ms_per_image=batched,
                                  stages_ms=stages, paper_ms=[lo, hi])
    # the batch path (``hybgrax.pipeline.system._run_batch``: vmapped front, mapped back)
    # against the whole of ``run_one`` vmapped, interleaved, for the first variant
    m = HybGrasp.shipped(args.gripper, args.variants[0], k=args.k)
    whole = jax.jit(lambda mm, a, b: jax.vmap(mm.run_one)(a, b))
    pairs = [(_median_ms(lambda: m(rgbs, depths), 2) / args.batch,
              _median_ms(lambda: whole(m, rgbs, depths), 2) / args.batch)
             for _ in range(max(3, args.reps // 4))]
    split_ms, whole_ms = (float(np.median([p[i] for p in pairs])) for i in (0, 1))
    res["batch_paths"] = dict(split_ms_per_image=split_ms, whole_vmap_ms_per_image=whole_ms,
                              ratio=split_ms / whole_ms)
    print(f"{args.variants[0]} batch of {args.batch}: {split_ms:.1f} ms per image (front "
          f"vmapped, back mapped) vs {whole_ms:.1f} (all vmapped): ratio "
          f"{split_ms / whole_ms:.3f}", flush=True)
    if args.also:
        from tablelib import parse_value

        base = HybGrasp.shipped(args.gripper, args.variants[0], k=args.k)
        res["also"] = {}
        for spec in args.also:
            name, _, kv = spec.partition(":")
            other = base.configured(**{k: parse_value(v) for k, v in
                                       (p.split("=") for p in kv.split(",") if p)})
            pairs = [(_median_ms(lambda: base(rgb, depth), 5),
                      _median_ms(lambda: other(rgb, depth), 5)) for _ in range(args.reps // 5 + 1)]
            a_ms = float(np.median([a for a, _ in pairs]))
            b_ms = float(np.median([b for _, b in pairs]))
            res["also"][name] = dict(changes=kv, ms=b_ms, default_ms=a_ms, ratio=b_ms / a_ms)
            print(f"{args.variants[0]} default {a_ms:.1f} ms vs {name} ({kv}) {b_ms:.1f} ms: "
                  f"default / {name} = {a_ms / b_ms:.3f}", flush=True)
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results",
                       "bench_pipeline.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out + ".tmp", "w") as fh:
        json.dump(res, fh, indent=1)
    os.replace(out + ".tmp", out)
    print(f"written {out}")


if __name__ == "__main__":
    main()
