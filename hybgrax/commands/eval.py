"""``hybgrax eval ...``: the evaluation group. Subcommands are added by other modules.

A module adds ``hybgrax eval NAME`` from its own ``register(subparsers)`` with::

    from hybgrax.commands.eval import eval_subparsers
    p = eval_subparsers(subparsers).add_parser("NAME", help=...)

``eval_subparsers`` creates the group the first time it is called (whatever the discovery order
of the command modules) and returns the same subparsers object afterwards.
"""

from __future__ import annotations

_ATTR = "_hybgrax_eval_subparsers"


def eval_subparsers(subparsers):
    """The ``eval`` group's subparsers action, created on first use."""
    existing = getattr(subparsers, _ATTR, None)
    if existing is not None:
        return existing
    parser = subparsers.add_parser("eval", help="evaluate methods (physics trials, patches, ...)")
    sub = parser.add_subparsers(dest="eval_command", metavar="EVAL_COMMAND")
    sub.required = True
    setattr(subparsers, _ATTR, sub)
    return sub


def register(subparsers) -> None:
    """Add the ``hybgrax eval`` group (its subcommands come from other modules)."""
    eval_subparsers(subparsers)
