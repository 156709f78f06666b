"""Paper Table II in physics: the four simulation grippers (``barrett-2f``, ``robotiq-2f-85``,
``barrett``, ``barrett-b``), HybGrasp vs PM vs the rule base, SR and time per grasp, from the
rendered RGB-D image alone, random-test objects.

GAdaNext takes the gripper as a rendered mask, so the shipped model runs on these grippers
unchanged (it was trained on the five paper grippers only: this is the paper's adaptation
claim, measured). DRLR policies are per gripper and none is shipped for these four; each uses
the shipped policy of the paper gripper with the same finger layout (``DRLR_FROM``: two opposed
fingers → ``2f``; the BarrettHand one against two parallel → ``3f-v1``, against two at
150° and 210° → ``3f-v2``), which the table states.
The paper's AdaGrasp-2D and HybGrasp columns are its own simulation on Dex-Net objects.

    python experiments/table2.py --trials 100

Results: ``experiments/results/table2.{md,csv,png}``; runs cached in ``results/runs/``.
"""

from __future__ import annotations

import argparse

from tablelib import abstentions, bar_figure, pct, physics_run, write_table

GRIPPERS = ("barrett-2f", "robotiq-2f-85", "barrett", "barrett-b")
DRLR_FROM = {"barrett-2f": "2f", "robotiq-2f-85": "2f", "barrett": "3f-v1", "barrett-b": "3f-v2"}
PAPER = {"barrett-2f": (77, 1809, 87, 361), "robotiq-2f-85": (88, 1826, 86, 319),
         "barrett": (89, 1818, 86, 343), "barrett-b": (81, 1822, 79, 359)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--objects", default="random-test")
    ap.add_argument("--methods", nargs="+", default=["hybgrasp", "pm", "rule"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fresh", action="store_true")
    args = ap.parse_args()

    runs = {}
    for g in GRIPPERS:
        for m in args.methods:
            opts = {"drlr_gripper": DRLR_FROM[g]}
            r = physics_run(args.objects, g, m, args.trials, args.seed, args.workers,
                            args.fresh, **opts)
            runs[g, m] = r
            print(f"{g:14s} {m:9s} SR {pct(r['sr']):>5} CFR {pct(r['cfr']):>5} "
                  f"{r['propose_ms_median']:6.0f} ms ({r['trials']} trials)", flush=True)
    header = (["gripper", "DRLR policy"]
              + [f"{m} SR / CFR / ms / abstained" for m in args.methods]
              + ["paper AdaGrasp-2D SR / ms", "paper HybGrasp SR / ms"])
    rows = []
    for g in GRIPPERS:
        cells = [f"{pct(runs[g, m]['sr'])} / {pct(runs[g, m]['cfr'])} / "
                 f"{runs[g, m]['propose_ms_median']:.0f} / {abstentions(runs[g, m])}"
                 for m in args.methods]
        a, at, h, ht = PAPER[g]
        rows.append([g, DRLR_FROM[g]] + cells + [f"{a} / {at}", f"{h} / {ht}"])
    print(write_table(
        "table2", header, rows,
        f"Table II in physics on `{args.objects}`, from RGB-D alone: SR / CFR in %, ms = median"
        f" time of the method's proposal on this CPU (pipeline; trials excluded), {args.trials}"
        f" trials per cell, seed {args.seed}; `python experiments/table2.py --trials "
        f"{args.trials}`. Abstained: trials where the method found no collision-free grasp "
        f"and declined (failures, not collisions), with the SR / CFR had they been executed. "
        f"The paper's figures: its simulation, Dex-Net objects, Titan V."))
    bar_figure("table2", list(GRIPPERS),
               {m: [100 * runs[g, m]["sr"] for g in GRIPPERS] for m in args.methods},
               "success rate (%)", f"Table II grippers, {args.objects}, from RGB-D")


if __name__ == "__main__":
    main()
