"""Paper Table III in physics: HybGrasp vs the parallel model (PM), five paper grippers, SR and
CFR per object category, on random-test and on the household test objects — every method from
the rendered RGB-D image alone (``hybgrax eval sim --method hybgrasp|pm``: GR-ConvNet picks the
point for both, so they differ only in θ and w; ``--methods`` adds ``rule``, ``gadanext``,
``drlr`` or an oracle).

The paper's Table III is a real robot on its own objects (household / tool-like / 3D-printed
adversarial, 180 grasps per gripper); its totals are in the table for comparison, not as a
like-for-like figure. Ours: ``--trials`` single-object scenes per (set, gripper, method), seed
0, objects cycled; categories are the object sets' (random: size classes, household: families'
kinds). Results: ``experiments/results/table3.{md,csv,png}``; runs cached in
``results/runs/`` (rerun to resume; ``--fresh`` to redo).

    python experiments/table3.py --trials 100
"""

from __future__ import annotations

import argparse

from tablelib import abstentions, bar_figure, pct, physics_run, write_table

GRIPPERS = ("2f", "3f-v1", "3f-v2", "4f-v1", "4f-v2")
PAPER = {  # Table III totals: SR, CFR (%), real robot
    ("2f", "pm"): (68.8, 76.8), ("2f", "hybgrasp"): (88.3, 19.0),
    ("3f-v1", "pm"): (61.1, 85.7), ("3f-v1", "hybgrasp"): (90.0, 5.6),
    ("3f-v2", "pm"): (49.4, 71.4), ("3f-v2", "hybgrasp"): (81.7, 33.3),
    ("4f-v1", "pm"): (62.2, 76.5), ("4f-v1", "hybgrasp"): (91.1, 31.3),
    ("4f-v2", "pm"): (58.9, 82.4), ("4f-v2", "hybgrasp"): (85.0, 40.7),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--grippers", nargs="+", default=list(GRIPPERS))
    ap.add_argument("--methods", nargs="+", default=["hybgrasp", "pm"])
    ap.add_argument("--objects", nargs="+", default=["random-test", "household-test"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fresh", action="store_true")
    args = ap.parse_args()

    runs = {}
    for objs in args.objects:
        for g in args.grippers:
            for m in args.methods:
                r = physics_run(objs, g, m, args.trials, args.seed, args.workers, args.fresh)
                runs[objs, g, m] = r
                print(f"{objs:15s} {g:6s} {m:9s} SR {pct(r['sr']):>5} CFR {pct(r['cfr']):>5} "
                      f"({r['trials']} trials, {r['wall_s']} s)", flush=True)
    text = []
    for objs in args.objects:
        cats = sorted({c for (o, _, _), r in runs.items() if o == objs for c in r["by_category"]})
        header = (["gripper", "method"] + [f"{c} SR / CFR" for c in cats]
                  + ["total SR", "CFR", "abstained (SR / CFR had all been executed)",
                     "ms / grasp", "paper SR / CFR (real)"])
        rows = []
        for g in args.grippers:
            for m in args.methods:
                r = runs[objs, g, m]
                cells = []
                for c in cats:
                    v = r["by_category"].get(c)
                    cells.append("–" if v is None else
                                 f"{pct(v['sr'])} / {pct(v['cfr'])} ({v['trials']})")
                paper = PAPER.get((g, m))
                rows.append([g, m] + cells + [pct(r["sr"]), pct(r["cfr"]), abstentions(r),
                                              f"{r['propose_ms_median']:.0f}",
                                              "–" if paper is None else f"{paper[0]} / {paper[1]}"])
        text.append(write_table(
            f"table3_{objs}", header, rows,
            f"Table III in physics on `{objs}`: SR / CFR in %, (graded trials), "
            f"`python experiments/table3.py --trials {args.trials}` (seed {args.seed}); "
            f"ms / grasp = median time of the method's proposal (pipeline on the rendered "
            f"image) on this CPU; abstained: trials where the method found no collision-free "
            f"grasp and declined (failures, not collisions; `hybgrax.eval.rgbd`)."))
        bar_figure(f"table3_{objs}", list(args.grippers),
                   {m: [100 * runs[objs, g, m]["sr"] for g in args.grippers]
                    for m in args.methods}, "success rate (%)",
                   f"physics from RGB-D, {objs}, {args.trials} trials per bar")
    print("\n\n".join(text))


if __name__ == "__main__":
    main()
