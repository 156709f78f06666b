"""Test-split accuracy of trained GAdaNext and GR-ConvNet checkpoints (issue 5 targets).

    python experiments/eval_models.py --gadanext hybgrax/checkpoints/gadanext \\
        --patches DATA/patches/test --grippers 2f 3f-v1 3f-v2 4f-v1 4f-v2
    python experiments/eval_models.py --grconvnet hybgrax/checkpoints/grconvnet \\
        --jacquard DATA/synth/test --size 224

* GAdaNext: for every patch of ``PATCHES/<gripper>`` (a ``hybgrax label`` patch set of the test
  split), the coarse-to-fine pose (``hybgrax.models.inference.predict_pose``, for each ``--clearance``
  value: 5, predict_pose's default, and 0, the paper's argmax) and its *patch success*
  (DESIGN.md: open footprint clear of the ground-truth mask, closing sweep touching it), and
  the top-1 weak-label hit on the training grid; beside it, the same for the weak labels
  themselves (the heuristic's best label, scored on the mask from depth, checked against the
  ground-truth mask) as a reference point.
* GR-ConvNet: rectangle-metric top-1 accuracy (IoU > 0.25, |Δθ mod 180°| < 30°) on every image
  of a Jacquard-format test split, whole images resized to ``--size`` (224 for ours: the
  shipped model was trained on 112 px centre crops of the 224 px images, same scale).

* The pipeline on real images (issue 11): ``--real ../shared/data/jacquard-samples [--depth
  stereo] [--pipeline-gripper 2f] [--sheet sheet.png]`` runs ``HybGrasp.shipped`` (what
  ``hybgrax predict`` runs) on every sample of a folder in Jacquard's own layout at its
  native resolution and reports the top-1 grasp's rectangle metric, whether its centre is on
  the object's mask, and a contact sheet of every image with the grasp drawn. With
  ``--grconvnet DIR`` it runs that GR-ConvNet in the pipeline instead of the shipped one.
  Our own Jacquard-look test split is in the same layout, so ``--real DATA/synthj/test
  --min-grasps 1`` gives the same figures on 164 held-out images (a proxy that is not two
  objects; its per-family hits are in the summary).

``--clearance 0 1 2 3 --widen 2 4`` on ``DATA/patches/val`` compares rules on val; ``--widen``
scores the argmax pose opened a fixed number of px wider, the offset the clearance rule is
compared against. (The default clearance was chosen in physics on the val objects:
``experiments/eval_gadanext_sim.py``; this check cannot choose it, wider always scores
higher.) ``--json`` prints one JSON object per line. Targets (issue 5): GAdaNext patch success
≥ 80 % per paper gripper; GR-ConvNet rectangle accuracy ≥ 90 %.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from tablelib import parse_value


def _rules(clearances, widen):
    """(label, predict_pose clearance, px added to the width) of each selection rule scored."""
    return ([(f"clearance={c}", c, 0.0) for c in clearances]
            + [(f"argmax+{w:g}px", 0, w) for w in widen])


def eval_gadanext(ckpt, patches_root, grippers, limit, untrained=False, clearances=(5, 0),
                  widen=()):
    from hybgrax.data.shards import evenly_spaced, load_patch_set
    from hybgrax.train.gadanext import evaluate_patch_set, load_gadanext, load_patch_dirs, \
        patch_success

    config, params = load_gadanext(ckpt)
    nets = {"trained": params}
    if untrained:  # the same network with random weights: what the metric gives for free
        from hybgrax.models.gadanext import random_params
        nets["untrained"] = random_params(config)
    rows = []
    for g in grippers:
        d = os.path.join(patches_root, g)
        t = time.perf_counter()
        data = load_patch_dirs([d])
        row = {"gripper": g}
        for name, p in nets.items():
            for j, (label, c, w) in enumerate(_rules(clearances, widen)):
                first = name == "trained" and j == 0  # the rule-independent grid metrics once
                res = evaluate_patch_set(p, config, data, limit=limit, clearance=c, widen=w,
                                         grid_metrics=first)
                row[f"{name} {label}"] = {"patch_success": res.get("c2f_patch_success"),
                                          "mean_width": res.get("c2f_mean_width")}
                if first:
                    row["patches"], row["top1_label_hit"] = res["patches"], res["top1_label_hit"]
        # the heuristic's own best label (scored on the depth mask) on the ground-truth mask,
        # on the same patches evaluate_patch_set takes
        ps = load_patch_set(d)
        a = ps.get(evenly_spaced(len(ps), limit),
                   ["label_theta", "label_width", "label_valid", "mask_gt"])
        ok = np.asarray(patch_success(a["label_theta"][:, 0], a["label_width"][:, 0],
                                      a["mask_gt"], data.specs[0])) & a["label_valid"][:, 0]
        row["weak_label_patch_success"] = float(ok.mean())
        rows.append(dict(row, wall_s=round(time.perf_counter() - t, 1)))
    return rows


def eval_grconvnet(ckpt, root, limit, size=None, *, tilt: float = 0.0, level: bool = False,
                   min_grasps: int = 0):
    """GR-ConvNet's top-1 rectangle accuracy on a Jacquard-format split. ``tilt`` (m): add a
    table that recedes by that much from the bottom row to the top one, as Jacquard's tilted
    camera sees it (14.2 cm on the shared samples); ``level``: level the table's plane out
    first, as ``HybGrasp.localize`` does (``level_depth``); ``min_grasps``: leave out images
    with fewer ground-truth grasps."""
    import jax

    from hybgrax.depth import level_table
    from hybgrax.train import common
    from hybgrax.train.grconvnet import GraspData, evaluate_grasp_data, load_grconvnet, \
        load_jacquard

    _, variables = load_grconvnet(ckpt)
    if size is None:  # the training input side (a crop's side when trained with --crop)
        saved = common.Checkpointer(ckpt)
        size = saved.read_config()["image_size"]
        saved.close()
    t = time.perf_counter()
    skipped = []
    data = load_jacquard(root, size=size, limit=limit, min_grasps=min_grasps, skipped=skipped)
    depth = data.depth
    if tilt:
        depth = depth + np.float32(tilt) * (0.5 - np.arange(size, dtype=np.float32)
                                            / (size - 1))[None, :, None]
    if level:  # the pipeline's own levelling (HybGrasp.network_depth)
        depth = np.asarray(jax.jit(jax.vmap(level_table))(depth))
    data = GraspData(rgb=data.rgb, depth=depth.astype(np.float32), rects=data.rects,
                     valid=data.valid)
    res = evaluate_grasp_data(variables, data)
    return {"images": len(data), "skipped": dict(skipped), "size": size, "tilt_m": tilt,
            "level": level, **res,
            **angle_maps(variables, data), "wall_s": round(time.perf_counter() - t, 1)}


def angle_maps(variables, data, chunk: int = 8) -> dict:
    """Whether GR-ConvNet's angle maps learned: at the centre pixel of every ground-truth
    rectangle, the median magnitude of its (cos 2θ, sin 2θ) (1 when it is sure; the original's
    loss can leave it near 0) and the median angle error of 0.5·atan2(sin, cos) against that
    rectangle's θ, the closest of the labels centred within 3 px of it (a pixel often takes
    grasps at several angles; a parallel gripper's angle is mod 180°). And the width map's:
    the median ratio of its opening at each rectangle's centre to that rectangle's opening
    (what PM executes: above 1, wider than the labels)."""
    import jax

    from hybgrax.models.grconvnet import WIDTH_SCALE, GRConvNet, config_from_params
    from hybgrax.rectangles import parallel_angle_diff

    apply = jax.jit(lambda r, d: GRConvNet(config_from_params(variables)).apply(
        variables, r, d, train=False))
    mags, errs, ratios = [], [], []
    for i in range(0, len(data), chunk):
        b = data.take(np.arange(i, min(i + chunk, len(data))))
        maps = jax.device_get(apply(b["rgb"], b["depth"]))
        for j in range(len(b["rgb"])):
            r = b["rects"][j][b["valid"][j]]
            if not len(r):
                continue
            h, w = maps["cos"].shape[1:]
            row = np.clip(np.round(r[:, 1]).astype(int), 0, h - 1)
            col = np.clip(np.round(r[:, 0]).astype(int), 0, w - 1)
            c, s = maps["cos"][j][row, col], maps["sin"][j][row, col]
            mags.append(np.hypot(c, s))
            ratios.append(WIDTH_SCALE * maps["width"][j][row, col] / r[:, 3])
            near = np.hypot(*(r[:, None, :2] - r[None, :, :2]).transpose(2, 0, 1)) <= 3.0
            diff = parallel_angle_diff(0.5 * np.arctan2(s, c)[:, None], r[None, :, 2])
            errs.append(np.degrees(np.where(near, diff, np.inf).min(axis=1)))
    if not mags:
        return {}
    return {"angle_magnitude_median": float(np.median(np.concatenate(mags))),
            "angle_error_median_deg": float(np.median(np.concatenate(errs))),
            "width_ratio_median": float(np.median(np.concatenate(ratios)))}


def eval_real(root, gripper: str, depth: str, variant: str, sheet: str | None,
              strict: bool = False, grconvnet: str | None = None,
              options: dict | None = None, min_grasps: int = 0) -> dict:
    """The pipeline (``hybgrax predict``'s ``HybGrasp.shipped``) on every sample of a
    Jacquard-layout folder at its native resolution: the top-1 grasp's rectangle metric
    (IoU > 0.25 and < 30° against any ground-truth rectangle; the prediction's jaw is half its
    opening, GR-ConvNet's convention) and whether its centre is on the object's mask. Samples
    that cannot be read are named in ``skipped`` (``strict``: raise). ``sheet``: a PNG with
    every image, the grasp drawn (✓ / ✗ in the caption). ``grconvnet``: a GR-ConvNet workdir
    to use instead of the shipped one (the other stages stay the shipped ones). ``options``:
    ``HybGrasp`` fields to change (``--set table=local``). ``min_grasps``: samples with fewer
    ground-truth rectangles are left out of the rates and counted in ``unlabelled`` (every
    real Jacquard sample has some; 35 of the 199 scenes of our Jacquard-look test split have
    none, their object lifted by no jaw). ``by_object``: (images, rectangle hits, centres on
    the object) per object id, or per family for our synthetic ids (``mug_3`` → ``mug``)."""
    import cv2

    from hybgrax.data.jacquard import DatasetFormatError, read_sample, scan
    from hybgrax.pipeline import HybGrasp
    from hybgrax.rectangles import rectangle_match
    from hybgrax.viz.overlay import draw_grasp

    model = HybGrasp.shipped(gripper, variant=variant, **(options or {}))
    if grconvnet is not None:
        from hybgrax.train.grconvnet import load_grconvnet
        model = model.configured(grconvnet=load_grconvnet(grconvnet)[1])
    part = f"{depth}_depth"
    rows, skipped, tiles, unlabelled = [], {}, [], []
    t0 = time.perf_counter()
    for ref in scan(root):
        name = f"{ref.index}_{ref.object_id}"
        try:
            s = read_sample(root, ref, parts=("rgb", part, "mask"))
        except (FileNotFoundError, DatasetFormatError) as e:
            if strict:
                raise
            skipped[name] = str(e)
            continue
        if len(s.grasps.as_array()) < min_grasps:
            unlabelled.append(name)
            continue
        t = time.perf_counter()
        g = model(s.rgb, getattr(s, part)).to_list()
        ms = 1e3 * (time.perf_counter() - t)
        row = dict(sample=name, size=list(s.rgb.shape[:2]), found=bool(g), ms=round(ms, 1))
        if g:
            b = g[0]
            gts = s.grasps.as_array()
            row.update(x=b["x"], y=b["y"], theta_deg=b["theta_deg"], width=b["width"],
                       rect=bool(rectangle_match(
                           (b["x"], b["y"], np.radians(b["theta_deg"]), b["width"],
                            b["width"] / 2), gts)),
                       on_object=bool(s.mask[int(round(min(max(b["y"], 0), s.mask.shape[0] - 1))),
                                             int(round(min(max(b["x"], 0), s.mask.shape[1] - 1)))]))
        rows.append(row)
        if sheet:
            img = (draw_grasp(s.rgb, model.spec, b["x"], b["y"], np.radians(b["theta_deg"]),
                              b["width_px"], b["width"] / b["width_px"]) if g else
                   cv2.cvtColor(s.rgb, cv2.COLOR_RGB2BGR))
            img = cv2.resize(img, (256, 256), interpolation=cv2.INTER_AREA)
            mark = ("no grasp" if not g else
                    f"rect {'ok' if row['rect'] else 'miss'}, "
                    f"{'on' if row['on_object'] else 'OFF'} object")
            cv2.putText(img, f"{name[:14]} {mark}", (4, 250), cv2.FONT_HERSHEY_SIMPLEX, 0.38,
                        (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(img)
    if sheet and tiles:
        cols = min(4, len(tiles))
        tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % cols)
        grid = np.vstack([np.hstack(tiles[i:i + cols]) for i in range(0, len(tiles), cols)])
        cv2.imwrite(sheet, grid)
    n = len(rows)
    by_object: dict = {}
    for r in rows:
        obj = r["sample"].split("_", 1)[1]
        head, _, tail = obj.rpartition("_")
        fam = head if head and tail.isdigit() else obj
        c = by_object.setdefault(fam, [0, 0, 0])
        c[0] += 1
        c[1] += bool(r.get("rect", False))
        c[2] += bool(r.get("on_object", False))
    return {"images": n, "gripper": gripper, "variant": variant, "depth": depth,
            "unlabelled": len(unlabelled), "by_object": by_object,
            "rect_accuracy": sum(r.get("rect", False) for r in rows) / n if n else None,
            "on_object": sum(r.get("on_object", False) for r in rows) / n if n else None,
            "found": sum(r["found"] for r in rows), "skipped": skipped,
            "median_ms": float(np.median([r["ms"] for r in rows])) if n else None,
            "wall_s": round(time.perf_counter() - t0, 1), "samples": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gadanext", help="GAdaNext workdir (e.g. hybgrax/checkpoints/gadanext)")
    ap.add_argument("--patches", help="folder of test patch sets, one sub-folder per gripper")
    ap.add_argument("--grippers", nargs="+", default=["2f", "3f-v1", "3f-v2", "4f-v1", "4f-v2"])
    ap.add_argument("--grconvnet", help="GR-ConvNet workdir")
    ap.add_argument("--jacquard", help="Jacquard-format test split for GR-ConvNet")
    ap.add_argument("--size", type=int, default=None,
                    help="resize test images to this side (default: the checkpoint's training "
                         "input side; give the full side, e.g. 224, for a model trained with "
                         "--crop, which keeps the scale)")
    ap.add_argument("--limit", type=int, default=100_000,
                    help="at most N patches per gripper (evenly spaced) / the first N images")
    ap.add_argument("--untrained", action="store_true",
                    help="also score the same network with random weights (a control)")
    ap.add_argument("--clearance", type=int, nargs="+", default=[5, 0],
                    help="predict_pose clearance values to score (0 = the paper's argmax)")
    ap.add_argument("--widen", type=float, nargs="*", default=[],
                    help="also score the argmax pose opened this many px wider (a comparator)")
    ap.add_argument("--real", help="a folder in Jacquard's own layout (e.g. the official "
                                   "samples): the pipeline at native resolution, see eval_real")
    ap.add_argument("--pipeline-gripper", default="2f")
    ap.add_argument("--variant", default="hybgrasp")
    ap.add_argument("--depth", choices=("perfect", "stereo"), default="perfect")
    ap.add_argument("--sheet", help="contact sheet PNG for --real")
    ap.add_argument("--strict", action="store_true", help="--real: fail on an unreadable sample")
    ap.add_argument("--tilt", type=float, default=0.0, metavar="M",
                    help="--jacquard: add a table receding by M metres bottom to top (0.142: "
                         "Jacquard's camera)")
    ap.add_argument("--level", action="store_true",
                    help="--jacquard: level the table plane out first (the pipeline's "
                         "level_depth)")
    ap.add_argument("--min-grasps", type=int, default=0,
                    help="--jacquard, --real: leave out images with fewer ground-truth grasps")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
                    help="--real: a HybGrasp field to change (repeatable), e.g. table=local")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.jacquard and not args.grconvnet:
        ap.error("--jacquard DIR scores a GR-ConvNet's own rectangles: give --grconvnet WORKDIR "
                 "(e.g. hybgrax/checkpoints/grconvnet); the whole pipeline on a folder in "
                 "Jacquard's layout (rectangles, centres on the object, a contact sheet) is "
                 "--real DIR [--sheet PNG]")
    if not (args.gadanext or args.grconvnet or args.real):
        ap.error("give --gadanext, --grconvnet and/or --real")
    if args.grconvnet and not (args.jacquard or args.real):
        ap.error("--grconvnet needs --jacquard (its own accuracy) or --real (in the pipeline)")
    options = {}
    for kv in args.sets:
        key, eq, value = kv.partition("=")
        if not eq:
            ap.error(f"--set takes KEY=VALUE, got {kv!r}")
        options[key] = parse_value(value)
    if args.gadanext:
        if not args.patches:
            ap.error("--gadanext needs --patches")
        rows = eval_gadanext(args.gadanext, args.patches, args.grippers, args.limit,
                             args.untrained, args.clearance, args.widen)
        for r in rows:
            if args.json:
                print(json.dumps({"model": "gadanext", **r}), flush=True)
                continue
            print(f"GAdaNext {r['gripper']}, {r['patches']} patches: top-1 label hit "
                  f"{100 * r['top1_label_hit']:.1f}%, the weak label itself "
                  f"{100 * r['weak_label_patch_success']:.1f}%; c2f patch success (mean width):")
            for k, v in r.items():
                if isinstance(v, dict) and v["patch_success"] is not None:
                    print(f"    {k:28s} {100 * v['patch_success']:5.1f}%  "
                          f"({v['mean_width']:.1f} px)")
    if args.real:
        from hybgrax.data.jacquard import DatasetFormatError

        try:
            r = eval_real(args.real, args.pipeline_gripper, args.depth, args.variant,
                          args.sheet, args.strict, args.grconvnet, options, args.min_grasps)
        except (FileNotFoundError, DatasetFormatError) as e:  # only with --strict
            print(f"eval_models: error (--strict): {e}", file=sys.stderr)
            sys.exit(2)
        if args.json:
            print(json.dumps({"model": "pipeline", **r}))
        else:
            for s in r["samples"]:
                print(f"  {s['sample']:40s} " + (f"rect {'ok  ' if s['rect'] else 'miss'} "
                      f"{'on' if s['on_object'] else 'OFF'} object" if s["found"] else
                      "no grasp") + f"  {s['ms']:.0f} ms")
            for name, why in r["skipped"].items():
                print(f"  skipped {name}: {why}")
            if r["unlabelled"]:
                print(f"  left out {r['unlabelled']} samples with fewer than "
                      f"{args.min_grasps} rectangles")
            print("  per object (images, rectangle hits, on the object): " + ", ".join(
                f"{k} {v[0]}/{v[1]}/{v[2]}" for k, v in sorted(r["by_object"].items())))
            print(f"{r['variant']} {r['gripper']} on {r['images']} images of {args.real} "
                  f"({r['depth']} depth): rectangle accuracy {100 * r['rect_accuracy']:.1f}%, "
                  f"centre on the object {100 * r['on_object']:.1f}%, {r['found']} with a grasp")
    if args.grconvnet and args.jacquard:
        r = eval_grconvnet(args.grconvnet, args.jacquard, args.limit, args.size,
                           tilt=args.tilt, level=args.level, min_grasps=args.min_grasps)
        if args.json:
            print(json.dumps({"model": "grconvnet", **r}))
        else:
            for name, why in r["skipped"].items():
                print(f"  skipped {name}: {why}")
            print(f"GR-ConvNet {r['images']} images at {r['size']} px (tilt {r['tilt_m']} m, "
                  f"level {r['level']}): rectangle accuracy {100 * r['rect_accuracy']:.1f}%, "
                  f"angle maps at the labels' centres: magnitude "
                  f"{r.get('angle_magnitude_median', float('nan')):.2f}, error "
                  f"{r.get('angle_error_median_deg', float('nan')):.1f}°; width map / label "
                  f"{r.get('width_ratio_median', float('nan')):.2f} (medians)")


if __name__ == "__main__":
    main()
