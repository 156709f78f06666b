"""GAdaNext alone in physics: pybullet trials of its poses against the rule and a control.

All methods here are *oracles* for the grasp point (the true mask's centroid; named
``…-oracle`` since the pipeline issue: ``rule`` and ``gadanext`` are now the pipeline's, from
RGB-D alone). The figures reported with this script were measured under the old names.

For every paper gripper, ``--trials`` single-object trials on the random-test objects (never
seen in training), seed 0, each method proposing (θ, w) at the target's mask centroid:

* ``gadanext-c0``: the shipped GAdaNext, the paper's argmax over the fine grid;
* ``gadanext-c2``: clearance 2;
* ``gadanext-oracle``: the default clearance 5 (``hybgrax.models.inference.DEFAULT_CLEARANCE``, chosen with
  this script on ``--objects random-val --methods gadanext-c0 … gadanext-c8``);
* ``gadanext-random``: the same network with random weights, clearance 5 (a control: what
  the image-free part of the procedure gives);
* ``rule-oracle``: exhaustive Q on the rendered segmentation, dilated 2 px (issue 3's baseline; it
  sees the true mask, GAdaNext only RGB-D).

Each row is one ``hybgrax eval sim --objects random-test --gripper G --method M --trials N
--seed S`` run (``--seed``, default 0); this script only loops and tabulates (``--json``: one object per run).
``--checkpoint WORKDIR`` evaluates another GAdaNext (a training workdir) in the gadanext-*
methods.

    python experiments/eval_gadanext_sim.py --trials 100
"""

from __future__ import annotations

import argparse
import json
import time

METHODS = ("rule-oracle", "gadanext-c0", "gadanext-c2", "gadanext-oracle", "gadanext-random")
GRIPPERS = ("2f", "3f-v1", "3f-v2", "4f-v1", "4f-v2")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--grippers", nargs="+", default=list(GRIPPERS))
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--objects", default="random-test")
    ap.add_argument("--checkpoint", default=None,
                    help="a GAdaNext training workdir for the gadanext-* methods (default: shipped)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0,
                    help="the runs' seed (scene i: seed · 1 000 003 + i; another seed, other "
                         "poses of the same objects)")
    ap.add_argument("--height", choices=("trial", "enclose"), default="trial",
                    help="the gadanext-* methods' grasp height: the trial's 3 cm rule, or the "
                         "pipeline's rule for enclosing poses (hybgrax.eval.methods)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from hybgrax.grippers import get_gripper
    from hybgrax.eval.methods import get_method
    from hybgrax.sim.objects import object_set
    from hybgrax.eval.runner import evaluate

    objs = object_set(args.objects)
    opts = lambda n: ({"checkpoint": args.checkpoint, "height": args.height}  # noqa: E731
                      if n.startswith("gadanext") else {})
    methods = {name: get_method(name, **opts(name)) for name in args.methods}  # one model each
    table = {}
    for g in args.grippers:
        for name, method in methods.items():
            t = time.perf_counter()
            rep = evaluate(objs, get_gripper(g), method, trials=args.trials, seed=args.seed,
                           workers=args.workers, progress=False)
            causes = {k: sum(v["causes"][k] for v in rep.by_category.values())
                      for k in ("collision", "empty", "slipped")}
            row = {"gripper": g, "method": name, "trials": rep.trials, "sr": rep.sr, **causes,
                   "wall_s": round(time.perf_counter() - t, 1)}
            table[g, name] = row
            if args.json:
                print(json.dumps(row), flush=True)
            else:
                print(f"{g:6s} {name:16s} SR {100 * rep.sr:5.1f}%  ({rep.trials} trials; "
                      f"collision {causes['collision']}, empty {causes['empty']}, slipped "
                      f"{causes['slipped']})", flush=True)
    if not args.json:
        print("\n| gripper | " + " | ".join(args.methods) + " |")
        print("|---|" + "---|" * len(args.methods))
        for g in args.grippers:
            print(f"| {g} | " + " | ".join(f"{100 * table[g, m]['sr']:.0f} %"
                                         for m in args.methods) + " |")


if __name__ == "__main__":
    main()
