"""``hybgrax sim trial`` (one pybullet grasp trial), ``hybgrax sim urdf`` (export a gripper's
URDF) and ``hybgrax eval sim`` (SR / CFR runs)."""

from __future__ import annotations

import math
import sys

from hybgrax.cli import json_line, number

# half the trial camera's field on the table, metres: ``sim.camera.Camera()``'s 160 px at
# 500 px/m (not imported here: it loads pybullet); a grasp outside it meets nothing
VIEW_M = 0.16


def _objects(args):
    from hybgrax.sim.objects import object_set

    return object_set(args.objects, mesh_scale=args.scale, mesh_mass=args.mass,
                      mesh_density=args.density or 0.0)


def _trial(args) -> int:
    import numpy as np

    from hybgrax.grippers import resolve_gripper
    from hybgrax.sim.objects import ObjectLoadError
    from hybgrax.sim.trials import Grasp, Scene

    spec = resolve_gripper(args.gripper)
    params = _params(args)  # before anything is loaded
    if args.out:
        from hybgrax.images import check_output

        check_output(args.out)
    lo_m, hi_m = (float(v) / float(spec.px_per_m) for v in (spec.width_min, spec.width_max))
    if not lo_m - 1e-9 <= args.width <= hi_m + 1e-9:
        raise ValueError(f"--width {args.width:g} m is outside {spec.name}'s range "
                         f"[{lo_m:.4f}, {hi_m:.4f}] m")
    objs = _objects(argparse_ns(args, objects=args.object))
    if len(objs) != 1:
        raise ValueError(f"--object must name one object, got {len(objs)} ({args.object})")
    scene = Scene(params)
    try:
        try:
            scene.setup(objs, args.seed, grippers=[spec])
        except ObjectLoadError as e:
            raise ValueError(str(e)) from None
        grasp = Grasp(args.x, args.y, math.radians(args.theta), args.width)
        frames = [] if args.out else None
        r = scene.trial(spec, grasp, frames=frames)
        if args.out:
            from hybgrax.images import write_image
            top = scene.obs.frame.rgb
            size = frames[0].shape[0]
            import cv2
            top = cv2.resize(top, (size, size), interpolation=cv2.INTER_AREA)
            img = np.concatenate([top] + frames, axis=1)
            write_image(args.out, img[..., ::-1])
    finally:
        scene.close()
    out = dict(gripper=spec.name, object=objs[0].name, seed=args.seed, success=r.success,
               cause=r.cause, hit=r.hit, z=round(r.z, 4), width=round(r.width, 4),
               rise=round(r.rise, 4), steps=r.steps,
               timings_ms={k: round(1000 * v, 2) for k, v in r.timings.items()},
               physics=list(args.physics))
    if args.json:
        print(json_line(out))
    else:
        what = "success" if r.success else f"failure ({r.cause}{': ' + r.hit if r.hit else ''})"
        print(f"{spec.name} on {objs[0].name} (seed {args.seed}): {what}; fingertips at "
              f"z = {r.z * 100:.1f} cm, width {r.width * 100:.1f} cm, object rose "
              f"{r.rise * 100:.1f} cm, {r.steps} steps, "
              f"{sum(r.timings.values()) * 1000:.1f} ms")
        if args.out:
            print(f"frames (top view, descended, closed, lifted) written to {args.out}")
    return 0


def _urdf(args) -> int:
    from hybgrax.grippers import resolve_gripper
    from hybgrax.sim.gripper_urdf import write_gripper_urdf

    spec = resolve_gripper(args.gripper)
    path = write_gripper_urdf(spec, args.out, finger_height=args.finger_height)
    print(f"{spec.name}: {spec.num_fingers} fingers, opening "
          f"{float(spec.width_min) / float(spec.px_per_m) * 100:.1f}–"
          f"{float(spec.width_max) / float(spec.px_per_m) * 100:.1f} cm → {path}")
    return 0


def argparse_ns(args, **kw):
    """A copy of the ``argparse.Namespace`` ``args`` with the attributes ``kw`` set."""
    import argparse

    d = dict(vars(args))
    d.update(kw)
    return argparse.Namespace(**d)


def _eval_sim(args) -> int:
    from hybgrax.grippers import resolve_gripper
    from hybgrax.eval.methods import get_method
    from hybgrax.eval.runner import evaluate

    spec = resolve_gripper(args.gripper)
    params = _params(args)  # before anything is loaded
    if args.records:
        from hybgrax.images import check_output

        check_output(args.records, image=False, flag="--records")
    objs = _objects(args)
    if args.mask is not None and args.method not in ("rule-oracle", "pm-oracle"):
        raise ValueError(f"--mask applies to rule-oracle and pm-oracle only, not "
                         f"{args.method!r} (the pipeline's methods see the RGB-D image)")
    opts = {} if args.mask is None else dict(mask_source=args.mask)
    if args.execute_all:
        from hybgrax.eval.rgbd import PIPELINE_METHODS
        if args.method not in PIPELINE_METHODS:
            raise ValueError(f"--execute-all applies to the pipeline's methods "
                             f"({', '.join(PIPELINE_METHODS)}), not {args.method!r}")
        opts["abstain"] = False
    if args.max_tilt is not None and args.look != "jacquard":
        raise ValueError("--max-tilt applies to --look jacquard (the plain look is top-down)")
    method = get_method(args.method, **opts)
    rep = evaluate(objs, spec, method, trials=args.trials, seed=args.seed, workers=args.workers,
                   clutter=args.clutter, progress=not args.no_progress, look=args.look,
                   max_tilt_deg=args.max_tilt, sensor=args.sensor, params=params)
    for name, msg in sorted(rep.broken.items()):
        print(f"skipped {name}: {msg}", file=sys.stderr)
    for name, msg in sorted(rep.unsettled.items()):
        print(f"skipped a scene with {name}: {msg}", file=sys.stderr)
    if rep.broken or rep.unsettled:
        print(f"skipped {len(rep.broken)} broken object(s) and {len(rep.unsettled)} unsettled "
              f"scene object(s); {rep.trials} trial(s) graded", file=sys.stderr)
    if rep.trials == 0:
        raise ValueError(f"--objects {args.objects}: no trial could be graded ({len(rep.broken)} "
                         f"broken object(s), {len(rep.unsettled)} unsettled; reasons above)")
    if not args.json:
        print(f"{method.name} / {spec.name} on {args.objects}: {rep.trials} trials, "
              f"SR {100 * rep.sr:.1f}%, CFR {100 * rep.cfr:.1f}% ({rep.seconds:.1f} s)")
        w = max([8] + [len(c) for c in rep.by_category])
        print(f"  {'category':<{w}}  trials     SR    CFR  collision empty slipped abstained")
        for c, v in rep.by_category.items():
            k = v["causes"]
            print(f"  {c:<{w}}  {v['trials']:6d} {100 * v['sr']:5.1f}% {100 * v['cfr']:5.1f}%"
                  f"  {k['collision']:9d} {k['empty']:5d} {k['slipped']:7d} {k['abstained']:9d}")
        n_abst = sum(v["causes"]["abstained"] for v in rep.by_category.values())
        if n_abst:
            ex = rep.executed
            print(f"  had the {n_abst} abstained grasp(s) been executed: SR "
                  f"{100 * ex['sr']:.1f}%, CFR {100 * ex['cfr']:.1f}%")
    if args.records:
        from hybgrax.eval.runner import write_records
        write_records(args.records, rep)
    if args.json:
        d = rep.to_json()
        d.update(method=method.name, gripper=spec.name, objects=args.objects, seed=args.seed,
                 clutter=args.clutter, look=args.look, max_tilt_deg=args.max_tilt,
                 sensor=args.sensor, physics=list(args.physics))
        print(json_line(d))
    return 0


def _object_args(p, *, flag: str, help_: str) -> None:
    p.add_argument(flag, required=True, help=help_)
    p.add_argument("--scale", type=number(0, 1000, open_lo=True), default=1.0,
                   help="scale of mesh files (OBJ/STL/PLY/OFF/glTF; 0.001 for millimetres); "
                        "URDF and MJCF models keep their own size")
    m = p.add_mutually_exclusive_group()
    m.add_argument("--mass", type=number(0, 1000, open_lo=True), default=0.1,
                   help="mass of mesh files, kg (default 0.1); URDF and MJCF models keep "
                        "their own")
    m.add_argument("--density", type=number(0, 100_000, open_lo=True), default=None,
                   help="mass of mesh files from their volume instead: kg/m³ (e.g. 1000 "
                        "water-like, 2700 aluminium; the volume is the convex decomposition's, "
                        "so a bowl weighs as if filled)")


def _physics_arg(p) -> None:
    p.add_argument("--physics", action="append", default=[], metavar="KEY=VALUE",
                   help="change a constant of the trial's physics or protocol (repeatable; "
                        "hybgrax.sim.trials.SimParams, whose docstring has the calibration), "
                        "e.g. finger_spinning_friction=0.001 (the finger pads' torsional "
                        "friction, m; default 0) or finger_force=10 (N per finger)")


def _params(args):
    from hybgrax.sim.trials import SimParams

    return SimParams().changed(args.physics)


def register(sub) -> None:
    """Add ``hybgrax sim trial``, ``hybgrax sim urdf`` and ``hybgrax eval sim``."""
    from hybgrax.commands.eval import eval_subparsers

    sim = sub.add_parser("sim", help="pybullet grasp trials")
    simsub = sim.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    simsub.required = True
    t = simsub.add_parser("trial", help="one grasp trial on one object")
    t.add_argument("--gripper", required=True, help="preset name or FILE.toml")
    _object_args(t, flag="--object", help_="a named object (e.g. duck_vhacd), a random object "
                 "(random_019) or a URDF/MJCF/OBJ/STL/PLY/OFF/GLB/glTF file")
    t.add_argument("--x", type=number(-VIEW_M, VIEW_M), default=0.0,
                   help=f"grasp centre x, metres (table centre 0; within the camera's view, "
                        f"±{VIEW_M:g})")
    t.add_argument("--y", type=number(-VIEW_M, VIEW_M), default=0.0,
                   help=f"grasp centre y, metres (±{VIEW_M:g})")
    t.add_argument("--theta", type=number(-3600, 3600), default=0.0,
                   help="closing-axis angle, degrees, counter-clockwise from +x seen from above")
    t.add_argument("--width", type=number(0, open_lo=True), required=True, help="opening width, metres")
    t.add_argument("--seed", type=number(0, integer=True), default=0, help="scene seed (object pose)")
    t.add_argument("--out", help="write frames (top view, descended, closed, lifted) as PNG")
    _physics_arg(t)
    t.add_argument("--json", action="store_true", help="print one JSON object")
    t.set_defaults(func=_trial)

    u = simsub.add_parser("urdf", help="write the URDF the trials build from a gripper spec")
    u.add_argument("--gripper", required=True, help="preset name or FILE.toml")
    u.add_argument("--out", required=True, help="URDF file to write")
    u.add_argument("--finger-height", type=number(0, 1, open_lo=True), default=0.05, help="metres")
    u.set_defaults(func=_urdf)

    e = eval_subparsers(sub).add_parser("sim", help="SR and CFR of a method in pybullet")
    _object_args(e, flag="--objects",
                 help_="random-test, random-val, random-train, random, household-dev, "
                       "household-test, household (a subset after a colon: "
                       "household-dev:frame, household-test:mug,bowl), named, a named "
                       "object, or a folder of URDF/MJCF/OBJ/STL/PLY/OFF/glTF files or of "
                       "per-object subfolders (YCB, ShapeNet)")
    e.add_argument("--gripper", required=True, help="preset name or FILE.toml")
    e.add_argument("--method", default="hybgrasp",
                   help="from the RGB-D image alone (hybgrax.eval.rgbd): hybgrasp (default), "
                        "gadanext, drlr, rule, pm; oracles that see the true mask or its "
                        "centroid (hybgrax.eval.methods): rule-oracle, rule-label, pm-oracle, "
                        "pm-antipodal, gadanext-oracle, gadanext-cN (N = 0…8), gadanext-random; "
                        "or a registered method")
    e.add_argument("--trials", type=number(1, 1_000_000, integer=True),
                   help="number of trials (default: one per object)")
    e.add_argument("--workers", type=number(1, 256, integer=True), default=1, help="worker processes")
    e.add_argument("--seed", type=number(0, integer=True), default=0)
    e.add_argument("--clutter", type=number(1, 16, integer=True), default=1,
                   help="objects per scene (the first is the target; any lifted one counts)")
    e.add_argument("--look", choices=("plain", "jacquard"), default="plain",
                   help="how the frame the method sees looks: the simulator's render, or "
                        "re-rendered Jacquard-like per trial, its depth tilted as a camera "
                        "tilted up to --max-tilt sees the table (hybgrax.data.looks; mask and "
                        "physics unchanged)")
    e.add_argument("--sensor", choices=("perfect", "stereo"), default="perfect",
                   help="the depth the method sees: as rendered, or through a stereo-like "
                        "sensor (noise, 1 mm steps, -1 holes on edges; hybgrax.eval.runner)")
    e.add_argument("--max-tilt", type=number(0, 89.9), default=None, metavar="DEG",
                   help="with --look jacquard: the camera tilt's range in degrees (default "
                        "25; 0: none)")
    e.add_argument("--mask", choices=("seg", "depth"),
                   help="object mask the rule-oracle/pm-oracle methods score on: rendered "
                        "segmentation (default) or depth heights > 5 mm")
    e.add_argument("--execute-all", action="store_true",
                   help="the pipeline's methods execute their best grasp even when it collides "
                        "on their own observed mask (default: they abstain, a failure that is "
                        "not a collision; hybgrax.eval.rgbd)")
    _physics_arg(e)
    e.add_argument("--records", help="write every trial's record as JSON lines to this file")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.add_argument("--json", action="store_true",
                   help="last line: one JSON object with sr, cfr, trials, by_category")
    e.set_defaults(func=_eval_sim)
