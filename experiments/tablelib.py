"""Shared by the table scripts: cached physics runs, Markdown / CSV writers, bar figures.

A physics run is one ``hybgrax.eval.runner.evaluate`` call (objects, gripper, method, trials,
seed); its summary is cached as JSON under ``experiments/results/runs/`` (atomic write), so a
table script that is interrupted resumes where it stopped and a finished table is re-rendered
without re-running. ``--fresh`` in the scripts ignores the cache.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import os
import sys
import time

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def _atomic(path: str, text: str) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = f"{path}.tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


@functools.lru_cache(maxsize=None)
def _code_digest() -> str:
    """SHA-256 of the package's files (sources, shipped checkpoints, assets): a cached run is
    reused only by the code that made it."""
    import hybgrax
    from hybgrax.cache import tree_digest

    return tree_digest(os.path.dirname(hybgrax.__file__))


def physics_run(objects: str, gripper: str, method: str, trials: int, seed: int = 0,
                workers: int = 2, fresh: bool = False, records: bool = False,
                sim: dict | None = None, look: str = "plain", max_tilt_deg: float | None = None,
                sensor: str = "perfect", **options) -> dict:
    """SR, CFR, per-category rates and time per grasp of one run (cached); ``options`` go to
    the method (e.g. the pipeline's ``min_height=0.005``); ``sim`` replaces ``SimParams``
    fields of the trial protocol (e.g. ``{"grasp_depth": 0.04}``); ``look`` is how the frame
    the method sees looks (``hybgrax.eval.runner``), ``max_tilt_deg`` its camera tilt's range
    (None: the look's default), ``sensor`` the depth's sensor; ``records`` keeps every
    trial."""
    import dataclasses
    import hashlib

    from hybgrax.eval.methods import get_method
    from hybgrax.sim.objects import object_set
    from hybgrax.sim.trials import SimParams

    m = get_method(method, **options)
    conf = m.config() if hasattr(m, "config") else {}  # a default that changes, a new key
    files = [o.path for o in object_set(objects)]  # household paths carry their URDF's digest
    sim = dict(sim or {})
    params = dataclasses.replace(SimParams(), **sim)  # an unknown field: TypeError, early
    key_parts = ([conf, files, _code_digest()] + ([sim] if sim else [])
                 + ([look] if look != "plain" else [])
                 + ([max_tilt_deg] if max_tilt_deg is not None else [])
                 + ([sensor] if sensor != "perfect" else []))  # old keys unchanged
    tag = hashlib.sha256(json.dumps(key_parts, sort_keys=True,
                                    default=str).encode()).hexdigest()
    # a value that is a path (``grconvnet=runs/gr``) must not make folders of the file name
    opt = "".join(f"__{k}={str(v).replace(os.sep, '%')}" for k, v in sorted(options.items()))
    opt += "".join(f"__sim.{k}={v}" for k, v in sorted(sim.items()))
    opt += f"__look={look}" if look != "plain" else ""
    opt += f"__tilt={max_tilt_deg:g}" if max_tilt_deg is not None else ""
    opt += f"__sensor={sensor}" if sensor != "perfect" else ""
    key = f"{objects}__{gripper}__{method}__n{trials}__s{seed}{opt}__{tag[:8]}"
    path = os.path.join(RESULTS, "runs", key + ".json")
    if not fresh and os.path.isfile(path):
        with open(path) as fh:
            return json.load(fh)
    from hybgrax.eval.runner import evaluate
    from hybgrax.grippers import get_gripper

    t0 = time.perf_counter()
    rep = evaluate(object_set(objects), get_gripper(gripper), m, trials=trials,
                   seed=seed, workers=workers, params=params, progress=sys.stderr.isatty(),
                   look=look, max_tilt_deg=max_tilt_deg, sensor=sensor)
    graded = [r for r in rep.records if "error" not in r]
    propose = sorted(r["seconds"]["propose"] for r in graded)
    out = dict(rep.to_json(), objects=objects, gripper=gripper, method=method, seed=seed,
               propose_ms_median=1e3 * propose[len(propose) // 2] if propose else None,
               options=options, sim=sim, look=look, max_tilt_deg=max_tilt_deg, sensor=sensor,
               config=conf,
               wall_s=round(time.perf_counter() - t0, 1))
    if records:
        out["records"] = rep.records
    _atomic(path, json.dumps(out, indent=1) + "\n")
    return out


def abstentions(run: dict) -> str:
    """"n (SR / CFR had they been executed)" of a run's abstained trials, or "0"."""
    n = sum(v["causes"].get("abstained", 0) for v in run["by_category"].values())
    ex = run.get("executed")
    if not n or not ex:
        return str(n)
    return f"{n} ({pct(ex['sr'])} / {pct(ex['cfr'])})"


def write_table(name: str, header: list[str], rows: list[list], notes: str) -> str:
    """Write ``results/<name>.md`` and ``results/<name>.csv``; return the Markdown."""
    md = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    text = notes.rstrip() + "\n\n" + "\n".join(md) + "\n"
    _atomic(os.path.join(RESULTS, f"{name}.md"), text)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    _atomic(os.path.join(RESULTS, f"{name}.csv"), buf.getvalue())
    return text


def bar_figure(name: str, groups: list[str], series: dict[str, list[float]], ylabel: str,
               title: str) -> str:
    """A grouped bar chart ``results/<name>.png`` (series: label → one value per group)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(groups), 3.4))
    n = len(series)
    x = np.arange(len(groups))
    for i, (label, vals) in enumerate(series.items()):
        ax.bar(x + (i - (n - 1) / 2) * 0.8 / n, vals, 0.8 / n, label=label)
    ax.set_xticks(x, groups)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = os.path.join(RESULTS, f"{name}.png")
    os.makedirs(RESULTS, exist_ok=True)
    fig.savefig(path + ".tmp.png", dpi=110)
    plt.close(fig)
    os.replace(path + ".tmp.png", path)
    return path


def parse_value(v: str):
    """A command-line value for a ``HybGrasp`` field: int, float, true/false, else the string."""
    for cast in (int, float):
        try:
            return cast(v)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(v.lower(), v)


def pct(v) -> str:
    return "–" if v is None else f"{100 * v:.1f}"
