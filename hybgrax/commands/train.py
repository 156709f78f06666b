"""``hybgrax train MODEL``: the training group.

This module only creates the group. Every module ``hybgrax/commands/train_*.py`` that defines
``register_train(train_subparsers)`` adds its model there (``train_drlr.py``: ``drlr``; others
add ``grconvnet``, ``gadanext``). Those modules define no ``register``, so the top-level CLI
does not register them twice.
"""

from __future__ import annotations

import importlib
import pkgutil


def register(subparsers) -> None:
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
