"""``hybgrax predict``: GR-ConvNet finds where to grasp, GAdaNext picks (θ, w) for a gripper.

The 64×64 patch is cut from the image at the GR-ConvNet grasp point without rescaling, so a
patch pixel is an image pixel here (``width_px`` is in image pixels); the full pipeline with a
metric patch scale is ``hybgrax.pipeline``.
"""

from __future__ import annotations

import json
import math
import os
from importlib import resources


def _default_ckpt(name: str) -> str:
    return str(resources.files("hybgrax") / "checkpoints" / name)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "predict", help="predict a grasp for a gripper on an RGB-D image",
        description="Run GR-ConvNet (where) and GAdaNext coarse-to-fine (angle, width) on one "
                    "RGB-D image and print the grasp; optionally draw it.")
    p.add_argument("--rgb", help="colour image (PNG/JPEG); default with --depth: the packaged "
                                 "sample scene (the first scene of our synthetic test split)")
    p.add_argument("--depth", help="depth in metres: .tiff (float) or .npy")
    p.add_argument("--gripper", required=True, help="preset name or gripper .toml")
    p.add_argument("--out", help="write an overlay image with the gripper footprint")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--clearance", type=int, default=None,
                   help="narrower fine widths (2 px each) GAdaNext must also accept for the "
                        "chosen pose (hybgrax.predict); 0 = the paper's argmax (default: "
                        "hybgrax.predict.DEFAULT_CLEARANCE, 5)")
    p.add_argument("--grconvnet-ckpt", default=None,
                   help="GR-ConvNet training workdir (default: the shipped checkpoint)")
    p.add_argument("--gadanext-ckpt", default=None,
                   help="GAdaNext training workdir (default: the shipped checkpoint)")
    p.set_defaults(func=_predict)


def _load(kind: str, path: str | None):
    from hybgrax.cli import CLIError

    shipped = path is None
    path = path or _default_ckpt(kind)
    if not os.path.isdir(os.path.join(path, "checkpoints")) and not (
            os.path.basename(os.path.normpath(path)) == "checkpoints" and os.path.isdir(path)):
        what = "shipped " if shipped else ""
        hint = (f"; train one with `hybgrax train {kind}` and pass --{kind}-ckpt WORKDIR"
                if shipped else "")
        raise CLIError(f"{what}{'GR-ConvNet' if kind == 'grconvnet' else 'GAdaNext'} "
                       f"checkpoint missing: {path}{hint}")
    if kind == "grconvnet":
        from hybgrax.train.grconvnet import load_grconvnet
        return load_grconvnet(path)
    from hybgrax.train.gadanext import load_gadanext
    return load_gadanext(path)


def _read_depth(path: str):
    import numpy as np

    if path.endswith(".npy"):
        if not os.path.isfile(path):
            raise ValueError(f"file not found: {path}")
        d = np.load(path)
    else:
        import cv2

        from hybgrax.imageio import read_image
        d = read_image(path, cv2.IMREAD_UNCHANGED)
    if d.ndim != 2:
        raise ValueError(f"depth must be a single-channel image, got shape {d.shape}: {path}")
    return np.nan_to_num(d.astype(np.float32), nan=float(np.nanmax(d)))


def _overlay(rgb, spec, x, y, theta, width, size=64):
    import cv2
    import numpy as np

    from hybgrax.render import render_pose

    o, s = (np.asarray(m) for m in render_pose(spec, theta, width, size))
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR).copy()
    h, w = img.shape[:2]
    x0, y0 = int(round(x - (size - 1) / 2)), int(round(y - (size - 1) / 2))
    for mask, colour in ((s & ~o, (0, 200, 255)), (o, (255, 60, 0))):
        rr, cc = np.nonzero(mask)
        rr, cc = rr + y0, cc + x0
        ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        img[rr[ok], cc[ok]] = (0.4 * img[rr[ok], cc[ok]] + 0.6 * np.array(colour)).astype(
            np.uint8)
    cv2.drawMarker(img, (int(round(x)), int(round(y))), (0, 0, 255), cv2.MARKER_CROSS, 8, 1)
    return img


def _predict(args) -> int:
    import cv2
    import numpy as np

    from hybgrax.cli import CLIError
    from hybgrax.grippers import resolve_gripper
    from hybgrax.imageio import read_image, sample_scene_paths, write_image
    from hybgrax.predict import DEFAULT_CLEARANCE, crop_patch, localize, predict_pose

    if (args.rgb is None) != (args.depth is None):
        raise CLIError("give both --rgb and --depth, or neither (the packaged sample scene)")
    if args.rgb is None:
        args.rgb, args.depth, _ = sample_scene_paths()
    spec = resolve_gripper(args.gripper)
    rgb = cv2.cvtColor(read_image(args.rgb, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    depth = _read_depth(args.depth)
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth {depth.shape} and rgb {rgb.shape[:2]} sizes differ")
    _, gr = _load("grconvnet", args.grconvnet_ckpt)
    ga_cfg, ga = _load("gadanext", args.gadanext_ckpt)
    h, w = rgb.shape[:2]
    ph, pw = -h % 4, -w % 4  # GR-ConvNet needs multiples of 4: pad at the bottom/right
    g = localize(gr, np.pad(rgb, ((0, ph), (0, pw), (0, 0)), mode="edge"),
                 np.pad(depth, ((0, ph), (0, pw)), mode="edge"), n=1, threshold=0.0)
    x, y = float(g.x[0]), float(g.y[0])
    prgb, pdep = crop_patch(rgb, depth, x, y, ga_cfg.size)
    clearance = DEFAULT_CLEARANCE if args.clearance is None else args.clearance
    pose = predict_pose(ga, prgb, pdep, spec, config=ga_cfg, clearance=clearance)
    theta, width = float(pose.theta), float(pose.width)
    res = {"x": x, "y": y, "theta_deg": round(math.degrees(theta), 4),
           "width_px": round(width, 4), "score": round(float(pose.score), 6)}
    if args.out:
        write_image(args.out, _overlay(rgb, spec, x, y, theta, width, ga_cfg.size))
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{spec.name}: grasp at (x={x:.0f}, y={y:.0f}) px, θ = {res['theta_deg']:.1f}°, "
              f"w = {width:.1f} px, score {res['score']:.3f}"
              + (f"; overlay written to {args.out}" if args.out else ""))
    return 0
