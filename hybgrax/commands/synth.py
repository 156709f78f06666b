"""``hybgrax synth``: Jacquard-format pybullet scenes with physics-verified parallel labels."""

from __future__ import annotations

from hybgrax.cli import json_line, number


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard must be I/N (e.g. 0/4), got {text!r}") from None
    return i, n


def _synth(args) -> int:
    from hybgrax.data.synth import SynthConfig, synthesize

    cfg = SynthConfig(split=args.split, seed=args.seed, image_size=args.size,
                      named=not args.no_named, candidates=args.candidates, look=args.look,
                      opening_margin=args.opening_margin)
    s = synthesize(args.out, args.scenes, cfg, workers=args.workers, shard=_shard(args.shard),
                   progress=not (args.no_progress or args.json))
    if args.json:
        print(json_line({k: (round(v, 3) if isinstance(v, float) else v)
                         for k, v in s.items()}, sort_keys=True))
        return 0
    for name, why in sorted(s["failures"].items()):
        print(f"failed {name}: {why}")
    print(f"synth {s['split']}: {s['scenes']} scenes written, {s['skipped']} already complete, "
          f"{s['failed']} failed; median {s['median_grasps']:.0f} verified grasps per scene "
          f"({s['zero_grasp_scenes']} scenes with none), {s['lines']} grasps.txt lines from "
          f"{s['trials']} trials in {s['wall_s']:.1f} s ({s['scenes_per_s']:.2f} scenes/s) "
          f"→ {s['out']}")
    return 0


def register(sub) -> None:
    """Add ``hybgrax synth``."""
    p = sub.add_parser("synth", help="generate a Jacquard-format dataset in pybullet",
                       description="One object per scene (random_urdfs split by id % 10, plus "
                                   "named objects), settled, rendered top-down (RGB, perfect "
                                   "and stereo-like depth, mask) and labelled with parallel "
                                   "grasps verified in physics trials. Rerunning resumes.")
    p.add_argument("--out", required=True, help="dataset folder")
    p.add_argument("--scenes", type=number(1, integer=True), required=True, help="number of scenes (all shards)")
    p.add_argument("--split", choices=("train", "val", "test"), default="train")
    p.add_argument("--seed", type=number(0, integer=True), default=0)
    p.add_argument("--workers", type=number(1, 256, integer=True), default=1)
    p.add_argument("--shard", default="0/1", help="I/N: do the scenes with index %% N == I")
    p.add_argument("--size", type=number(32, 4096, integer=True), default=224, help="image size, px (2 mm/px on the table)")
    p.add_argument("--candidates", type=number(1, 4096, integer=True), default=48,
                   help="antipodal candidates verified per scene")
    p.add_argument("--opening-margin", type=number(0, 0.1), default=0.02, metavar="M",
                   help="each candidate's opening = its chord + M metres, verified in physics "
                        "at that opening and written as the label's (default 0.02; "
                        "hybgrax.data.synth.SynthConfig)")
    p.add_argument("--no-named", action="store_true", help="random_urdfs objects only")
    p.add_argument("--look", choices=("plain", "jacquard"), default="plain",
                   help="plain: half-scale objects on the simulator's checkerboard; jacquard: "
                        "full-size objects (household set included) with randomized floor, "
                        "colours, light and shadow, stereo invalid pixels as -1 "
                        "(hybgrax.data.looks)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_synth)
