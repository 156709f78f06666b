"""Q ablation: many Q settings label a patch set in one compiled call, then physics grades each.

    python experiments/ablate_q.py --patches DATA/patches/val --trials 40
    python experiments/ablate_q.py --patches DATA/patches/val --trials 0   # labels only

The settings (``settings()``, 19): the collision margin m ∈ {0, 0.5, 1, 1.5, 2, 2.5, 3, 4} px;
the through check (``through = 10``) at the authors' ±2.9 px lines (m = 0, 2) and at ±6 px
(m = 0, 1, 2, 3); λ2 = 0.01 instead of 0.002 (m = 0, 2, 3); the authors' labeller
(``Q_PRESETS["authors"]``) on our gripper and grid, as is and with m = 2. λ1 and r1 are not
varied: a label must be feasible (collision-free), and among feasible candidates R1 is the
same constant, so they cannot move a label.

1. **Labels, one call.** Every setting labels every patch of ``--patches DIR/<gripper>``
   (``hybgrax label`` output; its stored depth-derived object masks, at most ``--limit``
   evenly spaced) on the training grid: ``jax.vmap`` over the stacked settings (each renders
   its own candidate bank, since the margin changes the footprint) of ``jax.vmap`` over
   patches, one jitted call per gripper. Printed per setting: the share of patches with a
   feasible label, the best label's mean width, the share whose best label differs from the
   default's. ``experiments/bench_ablate_q.py`` times this call against one labelling per
   setting.
2. **Physics.** ``--trials`` single-object scenes of ``--objects`` (default ``random-val``,
   never the test objects) per gripper. In each scene the patch around the target's mask
   centroid is cropped from the rendered depth at the gripper's scale and its object mask
   made by the labels' own rule (``object_mask_from_depth``, 1 cm); every setting's best label
   there is executed in pybullet (identical poses once). SR per setting = lifted / scenes; a
   setting with no feasible label on a scene scores a failure ("none").

Writes ``--out`` (default ``experiments/results/ablate_q``): ``.json`` (every figure), ``.md``
(the table) and ``.png`` (SR against margin, one panel per gripper, through check off / on).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

GRIPPERS = ("2f", "3f-v1", "3f-v2", "4f-v1", "4f-v2")
MARGINS = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0)
CODE = {"success": "s", "collision": "c", "empty": "e", "slipped": "l"}


def settings():
    """[(name, QParams)]: the grid of the module docstring; index 0 is the default Q."""
    from hybgrax.quality import Q_PRESETS, QParams

    out = [(f"m={m:g}", QParams(margin=m)) for m in MARGINS]
    for o, ms in ((10 / 3.5, (0.0, 2.0)), (6.0, (0.0, 1.0, 2.0, 3.0))):
        out += [(f"m={m:g} through@{o:.1f}", QParams(margin=m, through=10.0, through_offset=o))
                for m in ms]
    out += [(f"m={m:g} lam2=0.01", QParams(margin=m, lam2=0.01)) for m in (0.0, 2.0, 3.0)]
    out += [("authors", Q_PRESETS["authors"]),
            ("authors m=2", Q_PRESETS["authors"].replace(margin=2.0))]
    return out


def make_label_all(spec, grid, size: int = 64):
    """jit(f(stacked QParams, masks (N, S, S)) -> WeakLabels of (K, N, 10)): every setting's
    labels for every mask, in one call."""
    import jax

    from hybgrax.quality import make_candidate_bank, score_bank, weak_labels

    def per_setting(params, masks):
        bank = make_candidate_bank(spec, grid, size, params.margin)

        def one(m):
            t = score_bank(m, bank, params)
            return weak_labels(t.q, t.feasible, grid)

        return jax.vmap(one)(masks)

    return jax.jit(jax.vmap(per_setting, in_axes=(0, None)))


def label_stats(labels, names) -> list[dict]:
    """Per setting: share of patches with a feasible label, mean best width, share of
    best labels unlike the default's (setting 0)."""
    valid = np.asarray(labels.valid[:, :, 0])
    idx = np.asarray(labels.index[:, :, 0])
    width = np.asarray(labels.widths[:, :, 0])
    out = []
    for k, name in enumerate(names):
        both = valid[k] & valid[0]
        out.append(dict(setting=name, labelled=float(valid[k].mean()),
                        mean_width_px=float(width[k][valid[k]].mean()) if valid[k].any() else None,
                        differs_from_default=float((idx[k] != idx[0])[both].mean())
                        if both.any() else None))
    return out


class AblationMethod:
    """At the target's centroid, every setting's best label on the depth-derived patch mask,
    each executed (``verify``); the graded grasp is the default setting's. Picklable (JAX state
    is built lazily in each worker)."""

    name = "q-ablation"

    def __init__(self, n_settings: int):
        self.n = n_settings
        self._fn = None

    def __getstate__(self):
        return {"n": self.n, "_fn": None}

    def extra_grippers(self, spec):
        return ()

    def _labels(self, spec, mask):
        import jax.numpy as jnp

        from hybgrax.grids import training_grid
        from hybgrax.quality import stack_q_params

        if self._fn is None or self._fn[0] != spec.name:
            stacked = stack_q_params([p for _, p in settings()])
            self._fn = (spec.name, make_label_all(spec, training_grid(spec)), stacked)
        _, fn, stacked = self._fn
        lab = fn(stacked, jnp.asarray(mask[None]))
        return (np.asarray(lab.thetas[:, 0, 0]), np.asarray(lab.widths[:, 0, 0]),
                np.asarray(lab.valid[:, 0, 0]))

    def propose(self, obs, spec, verify):
        from hybgrax.depth import object_mask_from_depth
        from hybgrax.eval.methods import Proposal
        from hybgrax.sim.camera import crop_world_patch
        from hybgrax.sim.trials import Grasp

        x, y = obs.target_centroid()
        ppm = float(spec.px_per_m)
        depth = crop_world_patch(obs.frame.depth, obs.camera, x, y, ppm, 64, nearest=True)
        mask = np.asarray(object_mask_from_depth(depth.astype(np.float32), min_height=0.01))
        th, wd, ok = self._labels(spec, mask)
        done: dict = {}
        codes = []
        for k in range(self.n):
            if not ok[k]:
                codes.append("n")
                continue
            key = (round(float(th[k]), 5), round(float(wd[k]), 4))
            if key not in done:
                r = verify(spec, Grasp(x, y, float(th[k]), float(wd[k]) / ppm))
                done[key] = "s" if r.success else CODE.get(r.cause, "f")
            codes.append(done[key])
        g = Grasp(x, y, float(th[0]), float(wd[0]) / ppm) if ok[0] else Grasp(x, y, 0.0, 0.0)
        return Proposal(g, {"codes": "".join(codes), "poses": len(done)})


def physics(objects, spec, trials: int, workers: int, n_settings: int) -> dict:
    from hybgrax.eval.runner import evaluate

    rep = evaluate(objects, spec, AblationMethod(n_settings), trials=trials, seed=0,
                   workers=workers, progress=True)
    codes = [r["info"]["codes"] for r in rep.records if "info" in r]
    arr = np.array([list(c) for c in codes]) if codes else np.zeros((0, n_settings), str)
    out = {"scenes": len(codes), "unsettled": len(rep.unsettled), "broken": len(rep.broken),
           "poses_per_scene": float(np.mean([r["info"]["poses"] for r in rep.records
                                             if "info" in r])) if codes else 0.0}
    out["sr"] = [float((arr[:, k] == "s").mean()) if len(arr) else None
                 for k in range(n_settings)]
    out["causes"] = [{c: int((arr[:, k] == c).sum()) for c in "celnf"}
                     for k in range(n_settings)]
    return out


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grippers = [g for g in result["grippers"] if result["grippers"][g].get("physics")]
    if not grippers:
        return
    names = result["settings"]
    fig, axes = plt.subplots(1, len(grippers), figsize=(3.2 * len(grippers), 3), sharey=True,
                             squeeze=False)
    for ax, g in zip(axes[0], grippers):
        sr = result["grippers"][g]["physics"]["sr"]
        for suffix, style, label in (("", "C0o-", "Q, margin m"),
                                     (" through@6.0", "C1s--", "+ through check, ±6 px"),
                                     (" through@2.9", "C2^:", "+ through check, ±2.9 px"),
                                     (" lam2=0.01", "C3d-.", "λ2 = 0.01")):
            pts = [(m, 100 * sr[names.index(f"m={m:g}{suffix}")]) for m in MARGINS
                   if f"m={m:g}{suffix}" in names]
            if pts:
                ax.plot(*zip(*pts), style, ms=4, label=label)
        for name, mk in (("authors", "kx"), ("authors m=2", "k+")):
            ax.plot([0.0 if name == "authors" else 2.0], [100 * sr[names.index(name)]], mk,
                    ms=7, label=name)
        ax.set_title(g)
        ax.set_xlabel("margin (px)")
    axes[0][0].set_ylabel("SR of the best label (%)")
    axes[0][-1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def table(result: dict) -> str:
    names = result["settings"]
    gs = list(result["grippers"])
    lines = ["| setting | " + " | ".join(f"{g} SR (labelled)" for g in gs) + " |",
             "|---|" + "---|" * len(gs)]
    for k, name in enumerate(names):
        cells = []
        for g in gs:
            r = result["grippers"][g]
            lab = r["labels"][k]["labelled"]
            ph = r.get("physics")
            sr = f"{100 * ph['sr'][k]:.0f} %" if ph and ph["sr"][k] is not None else "–"
            cells.append(f"{sr} ({100 * lab:.0f} %)")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patches", required=True, help="folder of <gripper>/ patch sets")
    ap.add_argument("--grippers", nargs="+", default=list(GRIPPERS))
    ap.add_argument("--limit", type=int, default=2048, help="patches per gripper (evenly spaced)")
    ap.add_argument("--trials", type=int, default=40, help="physics scenes per gripper (0: none)")
    ap.add_argument("--objects", default="random-val")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "ablate_q"))
    args = ap.parse_args()

    import jax

    from hybgrax.data.shards import evenly_spaced, load_patch_set
    from hybgrax.grids import training_grid
    from hybgrax.grippers import get_gripper
    from hybgrax.quality import stack_q_params
    from hybgrax.sim.objects import object_set

    named = settings()
    names = [n for n, _ in named]
    stacked = stack_q_params([p for _, p in named])
    result = {"settings": names, "objects": args.objects, "trials": args.trials,
              "patches": args.patches, "grippers": {}}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    objs = object_set(args.objects) if args.trials else None
    for g in args.grippers:
        spec = get_gripper(g)
        ps = load_patch_set(Path(args.patches) / g)
        masks = ps.get(evenly_spaced(len(ps), args.limit), ["mask"])["mask"]
        fn = make_label_all(spec, training_grid(spec))
        t0 = time.perf_counter()
        labels = jax.block_until_ready(fn(stacked, masks))
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        jax.block_until_ready(fn(stacked, masks))
        t_call = time.perf_counter() - t0
        r = {"patches": int(len(masks)), "label_call_s": round(t_call, 2),
             "label_first_call_s": round(t_first, 2), "labels": label_stats(labels, names)}
        print(f"{g}: {len(names)} settings × {len(masks)} patches labelled in one call, "
              f"{t_call:.2f} s ({t_first:.1f} s with compilation)", flush=True)
        if args.trials:
            r["physics"] = physics(objs, spec, args.trials, args.workers, len(names))
            best = int(np.nanargmax([v if v is not None else np.nan for v in r["physics"]["sr"]]))
            print(f"{g}: physics over {r['physics']['scenes']} scenes; default "
                  f"{100 * r['physics']['sr'][0]:.0f} %, best {names[best]} "
                  f"{100 * r['physics']['sr'][best]:.0f} %", flush=True)
        result["grippers"][g] = r
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(result, indent=1))
        os.replace(tmp, out.with_suffix(".json"))  # atomic: a partial run keeps what it did
    md = table(result)
    out.with_suffix(".md").write_text(md + "\n")
    plot(result, out.with_suffix(".png"))
    print(md)


if __name__ == "__main__":
    main()
