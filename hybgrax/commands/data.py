"""``hybgrax label``: labelled patch sets from a Jacquard- or Cornell-format dataset."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hybgrax.cli import add_q_arguments, json_line, number, q_from_args

__all__ = ["register", "run_label"]


def register(subparsers) -> None:
    """Add ``hybgrax label``."""
    p = subparsers.add_parser(
        "label", help="crop patches at grasp centres and weak-label them for a gripper",
        description="Crop 64×64 RGB-D patches at every grasp centre of a dataset, derive the "
                    "object mask from depth, score every (θ, w) candidate of the gripper with Q "
                    "and keep the best feasible ones as weak labels. Writes memory-mappable "
                    "shards and a manifest; rerunning resumes. Exit code 3 when every image "
                    "was skipped (the reasons are listed) and no patch written.")
    p.add_argument("--dataset", required=True, help="dataset folder")
    p.add_argument("--format", choices=("jacquard", "cornell"), default="jacquard")
    p.add_argument("--gripper", required=True, help="preset name or TOML file")
    p.add_argument("--out", required=True, help="output folder of the patch set")
    p.add_argument("--workers", type=number(1, 256, integer=True), default=1, help="processes (default 1)")
    add_q_arguments(p)
    p.add_argument("--grid", choices=("train", "coarse", "exhaustive", "authors"), default="train",
                   help="candidate grid (default: train, 10° × 4 px)")
    p.add_argument("--depth", choices=("perfect", "stereo"), default="perfect",
                   help="Jacquard depth image for the patches (default perfect)")
    p.add_argument("--label-mask", choices=("depth", "gt"), default="depth",
                   help="mask the labels are scored on: from depth (paper) or ground truth")
    p.add_argument("--scale", choices=("auto", "metric", "span"), default="auto",
                   help="patch scale rule: metric needs camera.json (auto: metric if present)")
    p.add_argument("--no-level", action="store_true",
                   help="cut the depth patches from the depth as measured, not with the "
                        "table's plane levelled out as the pipeline does (the patch sets "
                        "made before 2026-12-17)")
    p.add_argument("--span", type=number(1, 8192), default=None,
                   help="image px a patch spans for --scale span (default: per format)")
    p.add_argument("--images-per-shard", type=number(1, 100_000, integer=True), default=32)
    p.add_argument("--strict", action="store_true",
                   help="fail on the first image with a missing or malformed file")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run_label)


def run_label(args: argparse.Namespace) -> int:
    """Run ``hybgrax label``: label the dataset, print a summary; returns the exit code."""
    from hybgrax.data.label import LabelConfig, label_dataset
    from hybgrax.data.patches import ScaleRule, default_span
    from hybgrax.grippers import resolve_gripper

    if args.workers < 1:
        raise ValueError(f"--workers must be ≥ 1, got {args.workers}")
    from hybgrax.images import folder_problem

    if folder_problem(args.dataset):
        raise FileNotFoundError(folder_problem(args.dataset))
    spec = resolve_gripper(args.gripper)
    scale = None
    if args.scale == "metric":
        scale = ScaleRule("metric", px_per_m=float(spec.px_per_m))
    elif args.scale == "span" or args.span is not None:
        scale = ScaleRule("span", span=args.span or default_span(args.format))
    cfg = LabelConfig(gripper=spec, fmt=args.format, grid=args.grid, depth=args.depth,
                      label_mask=args.label_mask, scale=scale, params=q_from_args(args),
                      images_per_shard=args.images_per_shard, level=not args.no_level)
    m = label_dataset(args.dataset, args.out, cfg, workers=args.workers,
                      progress=not (args.no_progress or args.json), strict=args.strict)
    c = m["counts"]
    rate = m["new_patches"] / m["wall_s"] if m["wall_s"] > 0 else 0.0
    summary = {"out": str(Path(args.out) / "manifest.json"), "gripper": spec.name,
               **c, "shards": len(m["shards"]), "new_shards": m["new_shards"],
               "new_patches": m["new_patches"],
               "wall_s": round(m["wall_s"], 3), "patches_per_s": round(rate, 1),
               "content_hash": m["content_hash"], "scale": m["config"]["scale"],
               "skipped": [{"image": k, "why": why} for k, why in m["problems"]]}
    if args.json:
        print(json_line(summary, sort_keys=True))
    else:
        for key, why in m["problems"][:5]:
            print(f"skipped {key}: {why}")
        if len(m["problems"]) > 5:
            print(f"... and {len(m['problems']) - 5} more (see manifest 'problems')")
        print(f"label {spec.name}: {c['patches']} patches from {c['images_labelled']} images "
              f"({c['images_skipped']} skipped, {c['patches_no_feasible']} patches with no "
              f"feasible candidate) in {m['wall_s']:.1f} s ({rate:.0f} patches/s), "
              f"{len(m['shards'])} shards → {summary['out']} [{m['content_hash'][:12]}]")
    if c["patches"] == 0 and c["images_labelled"] == 0 and c["images_skipped"]:
        # nothing could be read: say so, and exit 3 (as predict's "no grasp found")
        print(f"hybgrax label: no patch written: all {c['images_skipped']} image(s) of "
              f"{args.dataset} were skipped (reasons under 'skipped')", file=sys.stderr)
        return 3
    return 0
