"""``hybgrax train grconvnet``: train GR-ConvNet on a Jacquard-format dataset."""

from __future__ import annotations

import sys

from hybgrax.cli import json_line
from hybgrax.commands.train import add_schedule_arguments, schedule_kwargs


def register_train(sub) -> None:
    """Add ``hybgrax train grconvnet`` to the train group."""
    from hybgrax.cli import number

    p = sub.add_parser(
        "grconvnet", help="train GR-ConvNet (parallel-gripper grasp maps)",
        description="Train GR-ConvNet on a Jacquard-format dataset (images resized to --size). "
                    "Rerun the same command on the same --workdir to resume. Metrics (loss, "
                    "rectangle-metric accuracy on the validation split): WORKDIR/metrics.jsonl.")
    p.add_argument("--data", action="append", default=[], metavar="DIR",
                   help="Jacquard-format dataset folder (repeatable: several are trained on "
                        "together, e.g. both looks of hybgrax synth)")
    p.add_argument("--synthetic", type=number(0, integer=True), default=0, metavar="N",
                   help="instead of --data: N generated box images (smoke runs)")
    p.add_argument("--workdir", required=True)
    p.add_argument("--size", type=number(16, 2048, integer=True), default=224, help="input side, px (multiple of 4)")
    p.add_argument("--crop", type=number(16, integer=True), default=None, metavar="PX",
                   help="train on the central PX×PX of each resized image (same scale; "
                        "the fully convolutional model still runs on whole images)")
    p.add_argument("--depth", choices=("perfect", "stereo"), default="perfect")
    p.add_argument("--limit", type=number(1, integer=True), default=None, help="use the first N images only")
    p.add_argument("--min-grasps", type=number(0, integer=True), default=0, metavar="N",
                   help="leave out images with fewer than N ground-truth grasps (1: the scenes "
                        "of synth --look jacquard whose object nothing could lift)")
    p.add_argument("--strict", action="store_true",
                   help="fail on the first sample that lacks a file or does not parse "
                        "(default: skip it and name it on stderr)")
    p.add_argument("--steps", type=number(1, integer=True), default=5000)
    p.add_argument("--batch-size", type=number(1, 4096, integer=True), default=8)
    p.add_argument("--lr", type=number(0, 1, open_lo=True), default=1e-3)
    p.add_argument("--lr-schedule", choices=("constant", "cosine"), default="constant",
                   help="cosine: decay the rate to zero over --steps (hybgrax.train.grconvnet)")
    p.add_argument("--channels", type=number(1, 256, integer=True), default=8, help="channel width C (original: 32)")
    p.add_argument("--init", metavar="CKPT", default=None,
                   help="start from this GR-ConvNet workdir's weights (fine-tune; e.g. "
                        "hybgrax/checkpoints/grconvnet); --channels must match")
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--masked-loss", action="store_true",
                   help="score the angle and width maps on grasp pixels only, not on every "
                        "pixel as the original does (hybgrax.train.grconvnet's docstring)")
    p.add_argument("--angle-weight", type=number(0, open_lo=True), default=1.0, metavar="W",
                   help="with --masked-loss: the weight of the angle and width terms")
    add_schedule_arguments(p, ckpt_every=500, log_every=50, eval_every=500)
    p.set_defaults(func=_run)


def _run(args) -> int:
    from hybgrax.cli import CLIError
    from hybgrax.models.grconvnet import GRConvNetConfig
    from hybgrax.train import common
    from hybgrax.train import grconvnet as tr

    if bool(args.data) == bool(args.synthetic):
        raise CLIError("give either --data DIR or --synthetic N")
    if args.size % 4:
        raise CLIError(f"--size must be a multiple of 4, got {args.size}")
    if args.distributed:
        common.init_distributed()
    skipped = []  # (sample, reason) of the --data samples left out
    if args.synthetic:
        from hybgrax.train.toy_data import synthetic_grasp_images
        data = synthetic_grasp_images(args.synthetic, size=args.size, seed=args.seed)
    else:
        parts = []
        try:
            for d in args.data:
                here = []
                parts.append(tr.load_jacquard(
                    d, size=args.size, depth=args.depth, limit=args.limit, crop=args.crop,
                    min_grasps=args.min_grasps, strict=args.strict, skipped=here))
                skipped += [(f"{d}/{k}" if len(args.data) > 1 else k, why) for k, why in here]
        except (FileNotFoundError, ValueError) as e:
            raise CLIError(str(e)) from None
        data = tr.GraspData.concat(parts)
        for key, why in skipped:
            print(f"skipped {key}: {why}", file=sys.stderr)
        if skipped:
            print(f"train grconvnet: {len(skipped)} samples skipped, {len(data)} images kept",
                  file=sys.stderr)
    cfg = tr.GRConvNetTrainConfig(
        model=GRConvNetConfig(channels=args.channels), lr=args.lr, batch_size=args.batch_size,
        num_steps=args.steps, augment=not args.no_augment, masked_loss=args.masked_loss,
        angle_weight=args.angle_weight, lr_schedule=args.lr_schedule, **schedule_kwargs(args))
    try:
        out = tr.train_grconvnet(cfg, data, args.workdir, progress=not args.no_progress,
                                 init=args.init)
    except ValueError as e:
        raise CLIError(str(e)) from None
    last = [r for r in out["log"].read() if r["split"] == "val"][-1:]
    print(json_line({"workdir": args.workdir, "steps": cfg.num_steps,
                     "val": last[0] if last else None,
                     "skipped": len(skipped)}))
    return 0
