"""``hybgrax predict``: the HybGrasp pipeline on one RGB-D image (parse → ``HybGrasp`` → print).

Exit codes: 0 with a grasp; 3 when GR-ConvNet finds no graspable point above its threshold
("no grasp found", JSON ``"grasps": []``); 2 for a user error (one line on stderr).
"""

from __future__ import annotations

import os
from importlib import resources

from hybgrax.cli import json_line, number

NO_GRASP = 3


def register(subparsers) -> None:
    """Add ``hybgrax predict``."""
    from hybgrax.images import MAX_DEPTH_SCALE
    from hybgrax.pipeline import VARIANTS

    p = subparsers.add_parser(
        "predict", help="predict a grasp for a gripper on an RGB-D image",
        description="HybGrasp on one RGB-D image: GR-ConvNet (where), GAdaNext (angle, width), "
                    "DRLR (refine); print the ranked grasps, optionally draw the best.")
    p.add_argument("--rgb", help="colour image (PNG/JPEG); default with --depth: the packaged "
                                 "sample scene (the first scene of our synthetic test split)")
    p.add_argument("--depth", help="depth in metres: .tiff (float) or .npy; NaN, inf, ≤ 0 "
                                   "(Jacquard's −1) are holes")
    p.add_argument("--depth-scale", type=number(0, MAX_DEPTH_SCALE, open_lo=True), default=None,
                   help="metres per stored depth unit, for integer depth (0.001: a uint16 PNG "
                        "in millimetres); default: the file must hold float metres")
    p.add_argument("--gripper", required=True, help="preset name or gripper .toml")
    p.add_argument("--variant", default="hybgrasp", choices=VARIANTS,
                   help="hybgrasp (GAdaNext + DRLR), gadanext, drlr (uniform start), rule "
                        "(exhaustive Q on the depth mask), pm (GR-ConvNet's rectangle as-is)")
    p.add_argument("--k", type=number(1, 64, integer=True), default=5, help="GR-ConvNet points tried (default 5)")
    p.add_argument("--px-per-m", type=number(0, open_lo=True), default=None,
                   help="image pixels per metre on the table, if known (default: the image's "
                        "shorter side is brought to 224 px, Jacquard's scale)")
    p.add_argument("--out", help="write an overlay image with the best grasp")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--clearance", type=number(0, 8, integer=True), default=None,
                   help="narrower fine widths (2 px each) GAdaNext must also accept for the "
                        "chosen pose (hybgrax.models.inference); 0 = the paper's argmax "
                        "(default: DEFAULT_CLEARANCE, 5)")
    p.add_argument("--grconvnet-ckpt", default=None,
                   help="GR-ConvNet training workdir (default: the shipped checkpoint)")
    p.add_argument("--gadanext-ckpt", default=None,
                   help="GAdaNext training workdir (default: the shipped checkpoint)")
    p.add_argument("--drlr-ckpt", default=None,
                   help="DRLR policy directory (default: the shipped policy of the gripper)")
    p.set_defaults(func=_predict)


def _ckpt(kind: str, path: str | None, gripper: str) -> str:
    """The checkpoint directory to load, checked before anything heavy is imported."""
    from hybgrax.cli import CLIError

    names = {"grconvnet": "GR-ConvNet", "gadanext": "GAdaNext", "drlr": "DRLR"}
    shipped = path is None
    root = resources.files("hybgrax") / "checkpoints"
    if shipped:
        path = str(root / "drlr" / gripper) if kind == "drlr" else str(root / kind)
    ok = (os.path.isfile(os.path.join(path, "policy.json")) if kind == "drlr" else
          os.path.isdir(os.path.join(path, "checkpoints")) or (
              os.path.basename(os.path.normpath(path)) == "checkpoints" and os.path.isdir(path)))
    if not ok:
        hint = (f"; train one with `hybgrax train {kind}` and pass --{kind}-ckpt "
                f"{'DIR' if kind == 'drlr' else 'WORKDIR'}" if shipped else "")
        if not shipped and kind != "drlr" and os.path.isfile(os.path.join(path, "policy.json")):
            hint = " (it is a DRLR policy folder: give it as --drlr-ckpt)"
        elif not shipped and kind == "drlr" and os.path.isdir(os.path.join(path, "checkpoints")):
            hint = (" (it is a training workdir: a DRLR policy folder holds policy.json, "
                    "in `hybgrax train drlr`'s WORKDIR/policy)")
        raise CLIError(f"{'shipped ' if shipped else ''}{names[kind]} checkpoint missing: "
                       f"{path}{hint}")
    return path


def _predict(args) -> int:
    import cv2

    from hybgrax.cli import CLIError
    from hybgrax.grippers import resolve_gripper
    from hybgrax.images import (MIN_IMAGE_SIDE, check_output, read_depth, read_image,
                                sample_scene_paths, write_image)
    from hybgrax.models.inference import DEFAULT_CLEARANCE
    from hybgrax.pipeline import HybGrasp

    if (args.rgb is None) != (args.depth is None):
        raise CLIError("give both --rgb and --depth, or neither (the packaged sample scene)")
    if args.rgb is None:
        args.rgb, args.depth, _ = sample_scene_paths()
    spec = resolve_gripper(args.gripper)
    if args.out:
        check_output(args.out)
    rgb = cv2.cvtColor(read_image(args.rgb, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    depth = read_depth(args.depth, scale=args.depth_scale)
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth {depth.shape} and rgb {rgb.shape[:2]} sizes differ: "
                         f"{args.depth}, {args.rgb}")
    if min(rgb.shape[:2]) < MIN_IMAGE_SIDE:
        raise CLIError(f"image too small: {args.rgb} is {rgb.shape[1]}×{rgb.shape[0]} px "
                       f"(need ≥ {MIN_IMAGE_SIDE} px a side)")
    ckpts = {k: _ckpt(k, getattr(args, f"{k}_ckpt"), spec.name)
             for k in ("grconvnet", "gadanext", "drlr")}
    clearance = DEFAULT_CLEARANCE if args.clearance is None else args.clearance
    model = HybGrasp.load(spec, variant=args.variant, k=args.k, clearance=clearance,
                          input_px_per_m=args.px_per_m, **ckpts)
    grasps = model(rgb, depth).to_list()
    if not grasps:
        print(json_line({"gripper": spec.name, "variant": args.variant, "grasps": []})
              if args.json else f"{spec.name}: no grasp found (no GR-ConvNet peak above "
                                f"{model.threshold})")
        return NO_GRASP
    best = grasps[0]
    if args.out:
        write_image(args.out, _draw(rgb, spec, best))
    if args.json:
        print(json_line({"gripper": spec.name, "variant": args.variant, **best,
                         "grasps": grasps}))
    else:
        print(f"{spec.name} ({args.variant}): grasp at (x={best['x']:.0f}, y={best['y']:.0f}) "
              f"px, θ = {best['theta_deg']:.1f}°, w = {best['width']:.1f} px "
              f"({best['width_px']:.1f} gripper px), fingertips lowered to "
              f"{100 * best['height_m']:.1f} cm above the table (depth "
              f"{best['tip_depth_m']:.3f} m), quality {best['quality']:.3f}, "
              f"{'feasible' if best['feasible'] else 'NOT feasible'} on the depth mask"
              + (f"; overlay written to {args.out}" if args.out else ""))
    return 0


def _draw(rgb, spec, g: dict):
    import math

    from hybgrax.viz.overlay import draw_grasp

    return draw_grasp(rgb, spec, g["x"], g["y"], math.radians(g["theta_deg"]), g["width_px"],
                      g["width"] / g["width_px"])
