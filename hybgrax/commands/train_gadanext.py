"""``hybgrax train gadanext``: train GAdaNext on labelled patch sets (hybgrax.train.gadanext)."""

from __future__ import annotations

from hybgrax.cli import json_line
from hybgrax.commands.train import add_schedule_arguments, schedule_kwargs


def register_train(sub) -> None:
    from hybgrax.cli import number

    """Add ``hybgrax train gadanext`` to the train group."""
    p = sub.add_parser(
        "gadanext", help="train GAdaNext (angle-width candidate scorer)",
        description="Train GAdaNext on patch sets written by `hybgrax label` (one --data per "
                    "gripper; several train one model for all of them). Rerun the same command "
                    "on the same --workdir to resume. Metrics: WORKDIR/metrics.jsonl.")
    p.add_argument("--data", action="append", default=[], metavar="PATCHES_DIR",
                   help="labelled patch set (repeat for several grippers)")
    p.add_argument("--test-data", action="append", default=[], metavar="PATCHES_DIR",
                   help="patch set evaluated after training (e.g. a gripper left out); "
                        "coarse-to-fine patch success per set goes to metrics.jsonl")
    p.add_argument("--synthetic", type=number(0, integer=True), default=0, metavar="N",
                   help="instead of --data: N generated patches per --gripper (smoke runs)")
    p.add_argument("--gripper", action="append", default=[],
                   help="with --synthetic: preset name or .toml (repeatable; default 2f)")
    p.add_argument("--workdir", required=True)
    p.add_argument("--steps", type=number(1, integer=True), default=2000)
    p.add_argument("--batch-size", type=number(1, 65536, integer=True), default=128)
    p.add_argument("--lr", type=number(0, 1, open_lo=True), default=2e-4)
    p.add_argument("--n-neg", type=number(1, 256, integer=True), default=32, help="sampled negatives per patch")
    p.add_argument("--dim", type=number(1, 1024, integer=True), default=32, help="GAdaNext channel width C")
    p.add_argument("--arch", choices=("head", "paper"), default="head",
                   help="head (default: the trunk once per patch, a small head per candidate) "
                        "or paper (the whole ConvNeXt per candidate on RGB-D + mask, as the "
                        "paper's Fig. 4a; K times the cost)")
    p.add_argument("--no-rotate", action="store_true", help="no quarter-turn augmentation")
    add_schedule_arguments(p, ckpt_every=200, log_every=20, eval_every=200)
    p.set_defaults(func=_run)


def _run(args) -> int:
    from hybgrax.cli import CLIError
    from hybgrax.grippers import resolve_gripper
    from hybgrax.models.gadanext import GAdaNextConfig
    from hybgrax.train import common
    from hybgrax.train import gadanext as tg

    if bool(args.data) == bool(args.synthetic):
        raise CLIError("give either --data PATCHES_DIR (repeatable) or --synthetic N")
    if args.distributed:
        common.init_distributed()
    if args.synthetic:
        from hybgrax.train.toy_data import synthetic_patches
        data = synthetic_patches(args.synthetic, [resolve_gripper(g) for g in
                                                  (args.gripper or ["2f"])], seed=args.seed)
    else:
        data = tg.load_patch_dirs(args.data)
    cfg = tg.GAdaNextTrainConfig(
        model=GAdaNextConfig(dim=args.dim, arch=args.arch), lr=args.lr, batch_size=args.batch_size,
        num_steps=args.steps, n_neg=args.n_neg, rotate=not args.no_rotate,
        **schedule_kwargs(args))
    out = tg.train_gadanext(cfg, data, args.workdir, progress=not args.no_progress)
    last = [r for r in out["log"].read() if r["split"] == "val"][-1:]
    tests = []
    for d in args.test_data:
        res = tg.evaluate_patch_set(out["state"].params, cfg.model, d)
        out["log"].write({"step": cfg.num_steps, "split": "test", "data": d, **res})
        tests.append({"data": d, **res})
    # one JSON object on the last line, the --test-data results in it (one per set)
    print(json_line({"workdir": args.workdir, "steps": cfg.num_steps,
                     "val": last[0] if last else None, "test": tests}))
    return 0
