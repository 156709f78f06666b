"""``hybgrax train drlr``: train the DRLR refinement policy for one gripper (hybgrax.rl.recipe)."""

from __future__ import annotations

import shlex
import sys

from hybgrax.cli import add_q_arguments, json_line, number, q_from_args


def register_train(sub) -> None:
    """Add ``hybgrax train drlr`` to the train group."""
    p = sub.add_parser(
        "drlr", help="train the DRLR refinement policy (in-JAX PPO)",
        description="Train DRLR with PPO entirely in JAX, in chunks that are checkpointed; "
                    "rerun the same command on the same --workdir to resume. Prints patch "
                    "success on held-out masks before/after refinement and writes "
                    "WORKDIR/policy (policy.msgpack + policy.json).")
    p.add_argument("--data", default="shapes",
                   help="directory (or file) of object-mask .npy/.npz files, or 'shapes[:N]' "
                        "for N generated masks (development; default: shapes = 4096 masks)")
    p.add_argument("--max-masks", type=number(1, integer=True), default=None, metavar="N",
                   help="use at most N masks of --data, evenly spaced (the 9:1 split follows)")
    p.add_argument("--gripper", required=True, help="preset name or gripper .toml")
    p.add_argument("--workdir", required=True, help="output directory (resumes if it has one)")
    p.add_argument("--seeds", type=number(1, 1024, integer=True), default=1, help="parallel runs in one compiled call")
    p.add_argument("--seed", type=number(0, integer=True), default=0)
    p.add_argument("--updates", type=number(1, integer=True), default=200, help="PPO updates (default 200)")
    p.add_argument("--num-envs", type=number(1, 65536, integer=True), default=64)
    p.add_argument("--num-steps", type=number(1, 65536, integer=True), default=64, help="rollout length per update")
    p.add_argument("--epochs", type=number(1, 1024, integer=True), default=4)
    p.add_argument("--minibatches", type=number(1, 65536, integer=True), default=4)
    p.add_argument("--chunk", type=number(1, integer=True), default=10, help="updates per jitted call")
    p.add_argument("--lr", type=number(0, 1, open_lo=True), default=3e-4)
    p.add_argument("--ent-coef", type=number(0, 10), default=0.01)
    p.add_argument("--embed", type=number(1, 4096, integer=True), default=32, help="patch-embedding width")
    p.add_argument("--hidden", type=number(1, 65536, integer=True), default=256, help="last dense layer width")
    p.add_argument("--init", choices=("weak", "uniform"), default="weak",
                   help="initial poses: perturbed weak labels (default) or uniform "
                        "('Only DRLR')")
    p.add_argument("--eval-starts", type=number(1, 4096, integer=True), default=4, help="starts per held-out mask")
    add_q_arguments(p, default="paper")  # the shipped policies' reward: their cards reproduce
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (policy, patch success, wall time) and no text")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``hybgrax train drlr``: train, print the held-out patch success; returns 0."""
    from hybgrax.cli import CLIError
    from hybgrax.grippers import resolve_gripper
    from hybgrax.rl.ppo import PPOConfig, PPOHParams
    from hybgrax.rl.recipe import load_masks, train_drlr

    if args.seeds < 1:
        raise CLIError(f"--seeds must be ≥ 1, got {args.seeds}")
    spec = resolve_gripper(args.gripper)
    masks = load_masks(args.data, spec.name, seed=args.seed).subsample(args.max_masks)
    config = PPOConfig(num_envs=args.num_envs, num_steps=args.num_steps,
                       num_updates=args.updates, update_epochs=args.epochs,
                       num_minibatches=args.minibatches,
                       net_kwargs=(("embed", args.embed), ("hidden", args.hidden)))
    hp = PPOHParams(lr=args.lr, ent_coef=args.ent_coef)
    print(f"drlr: {len(masks.masks)} masks from {masks.source}, gripper {spec.name}, "
          f"{args.seeds} seed(s) × {config.num_updates} updates × "
          f"{config.steps_per_update} env steps", file=sys.stderr)
    card = train_drlr(masks, spec, args.workdir, config, hparams=hp, seeds=args.seeds,
                      seed=args.seed, chunk=args.chunk,
                      uniform_prob=1.0 if args.init == "uniform" else 0.0,
                      eval_starts=args.eval_starts, progress=not args.no_progress,
                      q_params=q_from_args(args),
                      command="hybgrax " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    w, u = card["eval"]["weak_labels"], card["eval"]["uniform"]
    if args.json:
        print(json_line({"policy": f"{args.workdir}/policy", "gripper": spec.name,
                         "eval": card["eval"], "wall_s": card["total_s"]}))
        return 0
    print(f"held-out patch success ({w['n']} starts): weak labels {100 * w['success_before']:.1f}%"
          f" → {100 * w['success_after']:.1f}% refined; uniform {100 * u['success_before']:.1f}%"
          f" → {100 * u['success_after']:.1f}%")
    print(f"policy: {args.workdir}/policy ({card['total_s']:.0f} s)")
    return 0
