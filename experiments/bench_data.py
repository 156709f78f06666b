"""Benchmark: scenes/s of ``hybgrax synth`` and labelled patches/s of ``hybgrax label``.

    python experiments/bench_data.py                       # synth 30 scenes; label 48 fixtures
    python experiments/bench_data.py --only label --images 96 --centres 20 --gripper 3f-v1
    python experiments/bench_data.py --only label --dataset DATA/synth/test   # a real dataset
    python experiments/bench_data.py --only synth --synth 60

``synth`` part: ``--synth`` N train-split scenes with physics-verified labels
(``hybgrax.data.synth.synthesize``) into a temp folder, on each worker count; wall time
includes process start-up. Target (issue 4): ≥ 1 scene/s, median ≥ 20 verified grasps/scene.

``label`` part:

It writes a Jacquard-format dataset of fixture scenes (``tests/data_fixtures.py``: boxes and
ellipses on a table, 1024×1024 like Jacquard, per-sample intrinsics so the metric scale rule
applies) with ``--centres`` distinct grasp centres per image (2 jaw sizes each), then runs the
``hybgrax label`` library call on it, timing everything: directory scan, PNG/TIFF decoding,
cropping, depth masks, Q on the training grid (36 × 11), weak labels and the shard writes.

Two figures per worker count:

* ``cold``: a fresh output folder, wall time from the call to the manifest, *including* the
  JAX compile of the labeller in every process (what a user sees on a small dataset);
* ``warm`` (1 worker only): the same call again into another folder in the same process, the
  labeller already compiled (what a long run converges to).

``--dataset DIR`` labels an existing Jacquard-format dataset instead of fixtures (e.g. our
synthetic test split: 224² images, ~40 grasp centres each).

Target (issue 4): ≥ 1000 labelled patches/s including I/O.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))


def make_dataset(root, n_images: int, size: int, centres: int, seed: int = 0) -> None:
    from data_fixtures import make_sample
    from hybgrax.data.jacquard import Grasps, JacquardSample
    from hybgrax.data.jacquard_writer import write_sample

    rng = np.random.default_rng(seed)
    for k in range(n_images):
        s = make_sample(f"obj{k // 4:04d}", k % 4, seed=seed + k, size=size, n_objects=4)
        ys, xs = np.nonzero(s.mask)
        pick = rng.choice(len(xs), centres, replace=False)
        rows = [(xs[i] + 0.25, ys[i] + 0.25, rng.uniform(-np.pi / 2, np.pi / 2),
                 rng.uniform(40, 150), jaw) for i in pick for jaw in (15.0, 30.0)]
        write_sample(root, JacquardSample(**{**s.__dict__, "grasps": Grasps.from_array(rows)}))


def bench_synth(n: int, workers) -> None:
    from hybgrax.data.synth import SynthConfig, synthesize

    for w in workers:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            r = synthesize(d, n, SynthConfig(split="train", seed=0), workers=w, progress=False)
            wall = time.perf_counter() - t0
        print(f"synth workers={w}: {r['scenes']} scenes in {wall:.1f} s wall incl. start-up, "
              f"{r['scenes'] / wall:.2f} scenes/s, median {r['median_grasps']:.0f} verified "
              f"grasps/scene, {r['zero_grasp_scenes']} with none, {r['trials']} trials, "
              f"{r['failed']} failed", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=48)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--centres", type=int, default=20)
    ap.add_argument("--gripper", default="2f")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--images-per-shard", type=int, default=8)
    ap.add_argument("--dataset", help="label this Jacquard-format dataset instead of fixtures")
    ap.add_argument("--synth", type=int, default=30, help="scenes for the synth part")
    ap.add_argument("--only", choices=("synth", "label"), help="run one part")
    args = ap.parse_args()
    if args.only != "label":
        bench_synth(args.synth, args.workers)
    if args.only == "synth":
        return

    from hybgrax.data.label import LabelConfig, label_dataset
    from hybgrax.grippers import resolve_gripper

    tmp = tempfile.mkdtemp(prefix="bench_data_")
    try:
        if args.dataset:
            ds = args.dataset
            from hybgrax.data.jacquard import scan
            args.images = sum(1 for _ in scan(ds))
            print(f"dataset: {ds}, {args.images} images")
        else:
            ds = os.path.join(tmp, "ds")
            t = time.perf_counter()
            make_dataset(ds, args.images, args.size, args.centres)
            print(f"dataset: {args.images} images {args.size}², {args.centres} centres each, "
                  f"written in {time.perf_counter() - t:.1f} s")
        cfg = LabelConfig(gripper=resolve_gripper(args.gripper),
                          images_per_shard=args.images_per_shard)
        print(f"gripper {args.gripper}, grid train 36×11, batch {cfg.batch_size}, "
              f"{args.images_per_shard} images per shard, {os.cpu_count()} CPUs")
        hashes = set()
        for w in args.workers:
            runs = [("cold", f"cold{w}")] + ([("warm", "warm1")] if w == 1 else [])
            for kind, name in runs:
                m = label_dataset(ds, os.path.join(tmp, name), cfg, workers=w, progress=False)
                n = m["counts"]["patches"]
                hashes.add(m["content_hash"])
                print(f"label workers={w} {kind}: {n} patches, {m['wall_s']:.2f} s, "
                      f"{n / m['wall_s']:.0f} patches/s, "
                      f"{args.images / m['wall_s']:.1f} images/s")
        print(f"content hashes identical across runs: {len(hashes) == 1}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
