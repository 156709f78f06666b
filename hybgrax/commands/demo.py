"""``hybgrax demo``: the shipped HybGrasp, from RGB-D alone, grasping household objects in
pybullet with every paper gripper; a picture and a small SR / latency table."""

from __future__ import annotations

import time

from hybgrax.cli import json_line


def register(subparsers) -> None:
    """Add ``hybgrax demo``."""
    from hybgrax.cli import number
    from hybgrax.grippers import PAPER_GRIPPERS

    p = subparsers.add_parser(
        "demo", help="HybGrasp grasps household objects in pybullet (every paper gripper)",
        description="Settle a few held-out household objects, run the shipped pipeline on "
                    "each rendered RGB-D image for each gripper, execute the grasps; print SR, "
                    "CFR and ms per grasp, draw one row per gripper (image + grasp, lifted).")
    p.add_argument("--out", default="demo.png", help="picture to write (default demo.png)")
    p.add_argument("--scenes", type=number(1, 6, integer=True), default=3,
                   help="objects per gripper (1–6, default 3)")
    p.add_argument("--gripper", action="append", choices=PAPER_GRIPPERS,
                   help="a gripper (repeatable; default: all five)")
    p.add_argument("--variant", default="hybgrasp",
                   choices=("hybgrasp", "gadanext", "drlr", "rule", "pm"))
    p.add_argument("--quick", action="store_true",
                   help="one scene, grippers 2f and 4f-v2 (a smoke run)")
    p.add_argument("--seed", type=number(0, integer=True), default=0)
    p.add_argument("--json", action="store_true", help="last line: the results as JSON")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_demo)


def _demo(args) -> int:
    from hybgrax.eval.demo import run_demo
    from hybgrax.grippers import PAPER_GRIPPERS
    from hybgrax.images import check_output, write_image

    check_output(args.out)  # before a minute of physics, not after
    grippers = args.gripper or (("2f", "4f-v2") if args.quick else PAPER_GRIPPERS)
    scenes = 1 if args.quick else args.scenes
    t0 = time.perf_counter()
    res, img = run_demo(grippers=grippers, scenes=scenes, seed=args.seed, variant=args.variant,
                        progress=not args.no_progress)
    write_image(args.out, img[..., ::-1])
    total = time.perf_counter() - t0
    if args.json:
        print(json_line(dict(results=res, seconds=round(total, 1), picture=args.out)))
        return 0
    print(f"{args.variant} from RGB-D, household test objects, {scenes} scene(s) per gripper:")
    print(f"  {'gripper':<8} {'SR':>6} {'CFR':>6} {'ms/grasp':>9}  trials")
    for g, r in res.items():
        detail = ", ".join(f"{t['object']} {t['cause']}" for t in r["trials_detail"])
        print(f"  {g:<8} {100 * r['sr']:5.0f}% {100 * r['cfr']:5.0f}% {r['ms_per_grasp']:9.1f}"
              f"  {detail}")
    print(f"picture: {args.out} (one row per gripper: grasp on the image, lifted frame); "
          f"{total:.0f} s in all")
    return 0
