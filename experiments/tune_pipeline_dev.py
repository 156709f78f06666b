"""Choose the pipeline's free parameters in physics on the *dev* objects only (random-val and
household-dev; never the test objects): SR, CFR and failure causes per setting, five paper
grippers, from RGB-D alone.

Each ``--set`` is ``name:key=value,key=value`` of ``HybGrasp`` fields (``min_height``,
``margin_px``, ``k``, ``threshold``, ``steps``, …) and, prefixed ``sim.``, of the trial
protocol's ``SimParams`` (``sim.grasp_depth``, ``sim.finger_force``, …); ``base`` (the
defaults) is run unless ``--no-base``.

    python experiments/tune_pipeline_dev.py --trials 60 --set mh5:min_height=0.005
    python experiments/tune_pipeline_dev.py --trials 100 --set gd4:grasp_depth=0.04,sim.grasp_depth=0.04
    python experiments/tune_pipeline_dev.py --trials 100 --look jacquard
    python experiments/tune_pipeline_dev.py --trials 100 --look jacquard --max-tilt 0
    python experiments/tune_pipeline_dev.py --trials 100 --sensor stereo
    python experiments/tune_pipeline_dev.py --trials 100 --set new:grconvnet=runs/gr-new

(``grconvnet=WORKDIR`` runs a GR-ConvNet training workdir in place of the shipped one:
``hybgrax.eval.rgbd.PipelineMethod``.)

Results: one line per (set, objects, gripper), then the mean SR / CFR per set; runs are cached
in ``results/runs/`` like the tables'.
"""

from __future__ import annotations

import argparse
import collections

from tablelib import parse_value, physics_run

GRIPPERS = ("2f", "3f-v1", "3f-v2", "4f-v1", "4f-v2")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--objects", nargs="+", default=["random-val", "household-dev"])
    ap.add_argument("--grippers", nargs="+", default=list(GRIPPERS))
    ap.add_argument("--method", default="hybgrasp")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--look", choices=("plain", "jacquard"), default="plain",
                    help="how the frames the methods see look (hybgrax.eval.runner)")
    ap.add_argument("--sensor", choices=("perfect", "stereo"), default="perfect",
                    help="the depth the methods see (hybgrax.eval.runner.with_sensor)")
    ap.add_argument("--max-tilt", type=float, default=None, metavar="DEG",
                    help="the jacquard look's camera tilt range (default: the look's, 25°; "
                         "0: none)")
    ap.add_argument("--no-base", action="store_true",
                    help="skip the defaults' run (when it is known, e.g. a change that leaves "
                         "the defaults' behaviour alone: any package edit changes the cache key)")
    args = ap.parse_args()

    sets = {} if args.no_base else {"base": {}}
    for s in args.sets:
        name, _, kv = s.partition(":")
        sets[name] = {k: parse_value(v) for k, v in (p.split("=") for p in kv.split(",") if p)}
    sim = {name: {k[4:]: opts.pop(k) for k in list(opts) if k.startswith("sim.")}
           for name, opts in sets.items()}
    summary = collections.defaultdict(list)
    for name, opts in sets.items():
        for objs in args.objects:
            for g in args.grippers:
                r = physics_run(objs, g, args.method, args.trials, 0, args.workers,
                                records=True, sim=sim[name], look=args.look,
                                max_tilt_deg=args.max_tilt, sensor=args.sensor, **opts)
                causes = collections.Counter(x.get("cause") for x in r["records"]
                                             if "error" not in x)
                print(f"{name:10s} {objs:14s} {g:6s} SR {100 * r['sr']:5.1f} CFR "
                      f"{100 * r['cfr']:5.1f}  {dict(causes)}", flush=True)
                summary[name, objs].append((r["sr"], r["cfr"]))
    print("\nmean over grippers: SR / CFR (%)")
    for (name, objs), v in summary.items():
        sr = sum(a for a, _ in v) / len(v)
        cfr = sum(b for _, b in v) / len(v)
        print(f"  {name:10s} {objs:14s} {100 * sr:5.1f} / {100 * cfr:5.1f}")


if __name__ == "__main__":
    main()
