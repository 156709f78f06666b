"""The ``hybgrax`` command line. Thin: parse, then call a library function.

Each subcommand group lives in ``hybgrax/commands/<name>.py`` and exposes
``register(subparsers)``, which adds its parsers and sets ``func`` (a callable taking the parsed
``argparse.Namespace`` and returning an exit code). Modules are discovered automatically.

Errors a user can fix (bad file, unknown gripper, bad value) are raised as ``CLIError`` or
``ValueError`` and printed as one line, exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

__all__ = ["main", "CLIError", "build_parser"]


class CLIError(Exception):
    """A user error: printed as one line, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    import hybgrax.commands as commands

    parser = argparse.ArgumentParser(prog="hybgrax", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"hybgrax.commands.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CLIError, ValueError, FileNotFoundError) as e:
        print(f"hybgrax {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # Run the imported module's main, so CLIError is the class commands raise (not __main__'s).
    from hybgrax.cli import main as _main

    sys.exit(_main())
