"""``hybgrax train MODEL``: the training group.

This module only creates the group. Every module ``hybgrax/commands/train_*.py`` that defines
``register_train(train_subparsers)`` adds its model there (``train_drlr.py``: ``drlr``; others
add ``grconvnet``, ``gadanext``). Those modules define no ``register``, so the top-level CLI
does not register them twice.
Also here: the arguments the supervised trainers share (``add_schedule_arguments``).
"""

from __future__ import annotations

import importlib
import pkgutil


def register(subparsers) -> None:
    """Add ``hybgrax train`` and every ``train_*`` module's model under it."""
    import hybgrax.commands as commands

    p = subparsers.add_parser("train", help="train a model (see `hybgrax train -h`)",
                              description="Train a model.")
    sub = p.add_subparsers(dest="model", metavar="MODEL")
    sub.required = True
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if not info.name.startswith("train_"):
            continue
        module = importlib.import_module(f"hybgrax.commands.{info.name}")
        if hasattr(module, "register_train"):
            module.register_train(sub)


def add_schedule_arguments(p, *, ckpt_every: int, log_every: int, eval_every: int) -> None:
    """The arguments GR-ConvNet's and GAdaNext's trainers share (``hybgrax.train.common``'s
    split, seed, checkpoint / log / eval intervals, multi-host start, progress bar), with each
    trainer's default intervals."""
    from hybgrax.cli import number

    p.add_argument("--val-fraction", type=number(0, 0.9), default=0.1)
    p.add_argument("--seed", type=number(0, integer=True), default=0)
    p.add_argument("--ckpt-every", type=number(1, integer=True), default=ckpt_every)
    p.add_argument("--log-every", type=number(1, integer=True), default=log_every)
    p.add_argument("--eval-every", type=number(0, integer=True), default=eval_every,
                   help="0: no validation during training")
    p.add_argument("--distributed", action="store_true",
                   help="multi-host: jax.distributed.initialize() from the environment")
    p.add_argument("--no-progress", action="store_true")


def schedule_kwargs(args) -> dict:
    """``add_schedule_arguments``' values as the trainers' config fields."""
    return dict(val_fraction=args.val_fraction, seed=args.seed, ckpt_every=args.ckpt_every,
                log_every=args.log_every, eval_every=args.eval_every)
