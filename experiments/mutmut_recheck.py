"""Re-check mutmut's survivors by hand: apply each mutant to a clean checkout and run a whole
test file (README, "Mutation testing").

Why: mutmut runs, for each mutant, only the tests its map says call the mutated function, and
that map misses calls made only inside ``jax.jit(jax.vmap(...))`` and charges a module-scoped
fixture's calls to the first test that builds it. So a "survived" can be a mutant that no
relevant test ever saw. This script takes the mutant's diff from ``mutmut show``, applies it
to a file in ``--checkout`` (a ``git worktree`` of the same commit, not the tree mutmut runs
in), runs ``pytest -x`` on ``--tests`` there and restores the file: "killed" if the tests fail.

    git worktree add /tmp/recheck HEAD
    mutmut results | grep survived | cut -d: -f1 > survivors.txt      # in the mutmut tree
    python experiments/mutmut_recheck.py survivors.txt --mutmut-dir . \\
        --checkout /tmp/recheck --tests tests/test_rl_env.py

Used for ``rl/env`` + ``rl/mdp`` (85 survivors: 30 killed) and for ``rl/ppo``'s full run (72
survivors and timeouts: 52 killed, 20 equivalent) on 2026-12-17; one mutant takes 10–90 s (a
survivor runs the whole file).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import re
import signal
import subprocess
import sys


def mutant_edit(show: str) -> tuple[str, str, str, list[str], list[str]]:
    """(path, old text, new text, removed lines, added lines) from ``mutmut show``'s diff of
    one function: the texts with their context, for ``apply_edit``; the changed lines alone,
    for ``apply_lines``."""
    lines = show.splitlines()
    path = next(ln[4:].strip() for ln in lines if ln.startswith("--- "))
    body = [ln for ln in lines if ln[:1] in "-+ " and not ln.startswith(("---", "+++"))]
    old = "\n".join(ln[1:] for ln in body if ln[:1] in "- ")
    new = "\n".join(ln[1:] for ln in body if ln[:1] in "+ ")
    minus = [ln[1:] for ln in body if ln[:1] == "-"]
    plus = [ln[1:] for ln in body if ln[:1] == "+"]
    return path, old, new, minus, plus


def apply_edit(src: str, name: str, old: str, new: str) -> str | None:
    """``src`` with the mutant applied inside its function, or None if it cannot be found.
    A method's body is shown one level less indented than it is in the file."""
    fn = re.split(r"__mutmut_\d+$", name)[0].split(".")[-1]
    fn = fn.split("ǁ")[-1] if "ǁ" in fn else fn[2:]  # xǁClassǁmethod or x_function
    m = re.search(rf"\n\s*def {re.escape(fn)}\(", src)
    start = m.start() if m else 0
    for indent in ("", "    "):
        o = "\n".join(indent + ln if ln else ln for ln in old.split("\n"))
        i = src.find(o, start)
        if i >= 0:
            n = "\n".join(indent + ln if ln else ln for ln in new.split("\n"))
            return src[:i] + n + src[i + len(o):]
    return None


def apply_lines(src: str, minus: list[str], plus: list[str]) -> str | None:
    """Fallback when the function has since been refactored (its diff's context is gone, or
    its lines moved to a helper at another indentation): a one-line mutant is applied to the
    one source line that reads the same, stripped, keeping that line's indentation."""
    if len(minus) != 1 or len(plus) != 1:
        return None
    lines = src.split("\n")
    hits = [i for i, ln in enumerate(lines) if ln.strip() == minus[0].strip()]
    if len(hits) != 1:
        return None
    i = hits[0]
    lines[i] = lines[i][:len(lines[i]) - len(lines[i].lstrip())] + plus[0].strip()
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", help="file with one mutant name per line")
    ap.add_argument("--mutmut-dir", required=True, help="where mutmut ran (for mutmut show)")
    ap.add_argument("--checkout", required=True, help="a clean checkout to apply mutants in")
    ap.add_argument("--tests", required=True, help="test file to run, relative to --checkout")
    ap.add_argument("--timeout", type=float, default=900.0,
                    help="seconds one mutant's test run may take; longer is \"timeout\" (a hang "
                         "the tests detect, which mutmut also counts as killed)")
    args = ap.parse_args()
    # stopped early (SIGTERM), the file being mutated is still restored by ``finally``
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    root = pathlib.Path(args.checkout)
    names = [ln.strip() for ln in open(args.names) if ln.strip()]
    counts = {"killed": 0, "timeout": 0, "survived": 0, "not applied": 0}
    for name in names:
        show = subprocess.run(["mutmut", "show", name], cwd=args.mutmut_dir,
                              capture_output=True, text=True).stdout
        path, old, new, minus, plus = mutant_edit(show)
        f = root / path
        src = f.read_text()
        mutated = apply_edit(src, name, old, new)
        if mutated is None:
            mutated = apply_lines(src, minus, plus)
        if mutated is None:
            result = "not applied"
        else:
            f.write_text(mutated)
            try:
                r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-n", "0", "-p",
                                    "no:cacheprovider", "-o", "addopts=", args.tests], cwd=root,
                                   capture_output=True, text=True, env=dict(os.environ),
                                   timeout=args.timeout)
                result = "killed" if r.returncode else "survived"
            except subprocess.TimeoutExpired:  # pytest is killed; the file is restored below
                result = "timeout"
            finally:
                f.write_text(src)
        counts[result] += 1
        print(f"{name}: {result}", flush=True)
    print(", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
