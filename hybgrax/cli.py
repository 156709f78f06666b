"""The ``hybgrax`` command line. Thin: parse, then call a library function.

Each subcommand group lives in ``hybgrax/commands/<name>.py`` and exposes
``register(subparsers)``, which adds its parsers and sets ``func`` (a callable taking the parsed
``argparse.Namespace`` and returning an exit code). Modules are discovered automatically.

Errors a user can fix (bad file, unknown gripper, bad value) are raised as ``CLIError`` or
``ValueError`` and printed as one line, exit code 2.
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import os
import pkgutil
import sys

from hybgrax.jsonio import json_line  # the commands' --json writer, re-exported

__all__ = ["main", "CLIError", "build_parser", "number", "add_q_arguments", "q_from_args",
           "json_line"]

Q_PRESET_NAMES = ("labels", "paper", "authors")  # hybgrax.quality.Q_PRESETS (not imported: fast --help)


class CLIError(Exception):
    """A user error: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (the usage is one ``--help`` away)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def number(lo: float | None = None, hi: float | None = None, *, integer: bool = False,
           open_lo: bool = False):
    """An argparse ``type``: a finite float (an int with ``integer``) within [lo, hi] (lo
    excluded with ``open_lo``); anything else is a one-line error saying what was expected."""
    import math

    want = "an integer" if integer else "a finite number"
    if lo is not None or hi is not None:
        want += (f" {'>' if open_lo else '≥'} {lo:g}" if hi is None else
                 f" ≤ {hi:g}" if lo is None else
                 f" in {'(' if open_lo else '['}{lo:g}, {hi:g}]")

    def parse(text: str):
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {want}") from None
        if not math.isfinite(v) or (lo is not None and (v <= lo if open_lo else v < lo)) or (
                hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{text!r} is not {want}")
        return v

    parse.__name__ = "integer" if integer else "number"
    return parse


def add_q_arguments(p: argparse.ArgumentParser, default: str = "labels") -> None:
    """``--q PRESET`` and ``--margin PX``: the heuristic Q a command scores with."""
    p.add_argument("--q", choices=Q_PRESET_NAMES, default=default,
                   help=f"Q's weights and terms (default {default}): labels (the paper's Q "
                        f"with a 2 px collision margin, chosen in physics), paper (no margin) "
                        f"or authors (the authors' public labeller); see hybgrax.quality")
    p.add_argument("--margin", type=number(0, 8), default=None,
                   help="collision clearance in patch px (default: the preset's)")


def q_from_args(args: argparse.Namespace):
    """The QParams that ``--q`` and ``--margin`` select."""
    from hybgrax.quality import q_preset

    params = q_preset(args.q)
    return params if args.margin is None else params.replace(margin=float(args.margin))


def build_parser() -> argparse.ArgumentParser:
    """The ``hybgrax`` parser, with every ``hybgrax.commands`` module's subcommands."""
    import hybgrax.commands as commands

    parser = _Parser(prog="hybgrax", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"hybgrax.commands.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def keep_stdout_ours() -> None:
    """From now on, what C code writes to file descriptor 1 goes to stderr; Python's
    ``sys.stdout`` keeps the real standard output.

    pybullet prints from C to descriptor 1, also outside the loads that ``hybgrax.sim.bullet.
    quiet`` guards: a destructor's ``Error: InMemoryFile…`` line after a URDF that failed to
    load, at disconnect or at exit. Moved for the rest of the process, none of it can precede
    or follow a ``--json`` object. Only done when ``sys.stdout`` is descriptor 1 itself (not
    under a test's capture, nor when a caller has redirected it)."""
    try:
        if sys.stdout.fileno() != 1:
            return
        sys.stdout.flush()
        real = os.dup(1)
    except (AttributeError, ValueError, OSError, io.UnsupportedOperation):
        return
    os.dup2(2, 1)
    sys.stdout = io.TextIOWrapper(os.fdopen(real, "wb", buffering=0), write_through=True,
                                  encoding=sys.stdout.encoding, errors=sys.stdout.errors,
                                  line_buffering=True)


def quiet_opencv() -> None:
    """OpenCV's own log lines (libtiff's "TIFF_Error …" before a truncated file, "can not
    handle images with 32-bit samples") off for the command: every read that fails raises
    our one-line error naming the file, and the log lines came before it, unasked."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")  # read when cv2 is first imported
    if "cv2" in sys.modules:
        import cv2.utils.logging as cvlog

        cvlog.setLogLevel(cvlog.LOG_LEVEL_SILENT)


COMPILE_CACHE_BYTES = 1 << 30  # the on-disk compilation cache's bound (jax evicts the oldest)


def compile_cache() -> None:
    """A persistent XLA compilation cache for the command, so that a second ``hybgrax
    predict`` (or demo, eval) loads its programs instead of compiling them: the first
    prediction of a fresh process spends ~12 s compiling, a cached one ~3 s.

    ``hybgrax.cache.cache_dir("jax")`` (``~/.cache/hybgrax/jax``), at most
    ``COMPILE_CACHE_BYTES``.
    A cache already chosen (``JAX_COMPILATION_CACHE_DIR``, or ``jax_compilation_cache_dir`` set
    by a program that calls ``main``) is used as it is; ``HYBGRAX_NO_COMPILE_CACHE=1`` turns
    it off. jax keys entries by the program, its version and flags, so a cached program is
    the one that would have been compiled."""
    import jax  # already imported with the package

    if (os.environ.get("HYBGRAX_NO_COMPILE_CACHE") or os.environ.get("JAX_COMPILATION_CACHE_DIR")
            or jax.config.jax_compilation_cache_dir):
        return
    if importlib.util.find_spec("filelock") is None:  # jax's bounded cache locks with it; a
        return  # dependency, and without it the bound would make every compile fail
    from hybgrax.cache import cache_dir

    path = cache_dir("jax")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return  # a read-only home: no cache (only speed is lost), rather than a warning a compile
    if not os.access(path, os.W_OK | os.X_OK):
        return
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_compilation_cache_max_size", COMPILE_CACHE_BYTES)


def main(argv: list[str] | None = None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    keep_stdout_ours()
    quiet_opencv()
    compile_cache()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: --help (0) or a usage error (2), already printed
        return int(e.code or 0) if isinstance(e.code, (int, type(None))) else 2
    import warnings

    # warnings (a damaged checkpoint skipped, V-HACD slow) as one line each, not with the
    # line of source Python prints under them
    warnings.formatwarning = lambda message, category, *_a, **_k: (
        f"hybgrax {args.command}: warning: {message}\n")
    try:
        return int(args.func(args) or 0)
    except (CLIError, ValueError, FileNotFoundError) as e:
        print(f"hybgrax {args.command}: error: {e}", file=sys.stderr)
        return 2
    except (FileExistsError, NotADirectoryError, IsADirectoryError) as e:  # an --out clash
        print(f"hybgrax {args.command}: error: {e.strerror}: {e.filename} (expected a folder "
              f"that does not exist yet or an existing folder)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # Run the imported module's main, so CLIError is the class commands raise (not __main__'s).
    from hybgrax.cli import main as _main

    sys.exit(_main())
