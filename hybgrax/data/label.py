"""Label a Jacquard- or Cornell-format dataset for a gripper: the library side of ``hybgrax label``.

Images are taken in key order and cut into shards of ``images_per_shard`` images; each shard
is read, cropped (``hybgrax.data.patches``), labelled in fixed-size batches (one candidate bank
per process) and written atomically (``hybgrax.data.shards``). Finished shards with the same
config are skipped, so an interrupted run resumes; shards are independent, so ``workers``
processes share them without changing any output byte.

Images that lack a needed file, or whose files do not parse, are skipped and *reported*: in the
summary (count and the first few) and in the manifest's ``problems`` list; ``strict=True``
turns the first one into an error instead.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from hybgrax.data import cornell, jacquard
from hybgrax.data.patches import ImageRecord, ScaleRule, default_span, extract_patches
from hybgrax.data.shards import (config_hash, read_shard_info, shard_damage, write_manifest,
                                  write_shard)
from hybgrax.grids import named_grid
from hybgrax.grippers import GripperSpec, gripper_to_dict
from hybgrax.images import MIN_IMAGE_SIDE, folder_problem
from hybgrax.quality import LABEL_Q, N_LABELS, QParams, q_params_dict

__all__ = ["LabelConfig", "find_images", "label_dataset", "resolve_scale"]

_DEPTH_FILE = {"perfect": "perfect_depth.tiff", "stereo": "stereo_depth.tiff"}


@dataclasses.dataclass(frozen=True)
class LabelConfig:
    """How to label. ``scale=None`` means auto (``resolve_scale``)."""

    gripper: GripperSpec
    fmt: str = "jacquard"
    grid: str = "train"
    params: QParams = LABEL_Q
    size: int = 64
    n_labels: int = N_LABELS
    depth: str = "perfect"
    label_mask: str = "depth"
    min_height: float = 0.01
    level: bool = True  # depth patches cut from the levelled image (patches.extract_patches)
    scale: ScaleRule | None = None
    images_per_shard: int = 32
    batch_size: int = 256

    def __post_init__(self):
        if self.fmt not in ("jacquard", "cornell"):
            raise ValueError(f"format must be 'jacquard' or 'cornell', got {self.fmt!r}")
        if self.depth not in _DEPTH_FILE:
            raise ValueError(f"depth must be 'perfect' or 'stereo', got {self.depth!r}")
        if self.label_mask not in ("depth", "gt"):
            raise ValueError(f"label mask must be 'depth' or 'gt', got {self.label_mask!r}")
        if self.fmt == "cornell" and self.label_mask == "gt":
            raise ValueError("Cornell has no ground-truth masks: use --label-mask depth")
        if self.images_per_shard < 1 or self.batch_size < 1:
            raise ValueError("images_per_shard and batch_size must be ≥ 1")

    def to_json(self) -> dict:
        """The config as hashed into the manifest (no paths, no worker count)."""
        g = named_grid(self.grid, self.gripper)
        return {
            "format": self.fmt, "gripper": gripper_to_dict(self.gripper),
            "grid": {"name": self.grid,
                     "thetas_deg": [round(float(v), 4) for v in np.degrees(g.thetas)],
                     "widths_px": [float(v) for v in np.asarray(g.widths)]},
            "q_params": q_params_dict(self.params),
            "patch_size": self.size, "n_labels": self.n_labels,
            "depth": self.depth if self.fmt == "jacquard" else "sensor",
            "label_mask": self.label_mask, "min_height_m": self.min_height,
            # only when on: --no-level keeps the hash of the sets made before it existed
            **({"level_depth": True} if self.level else {}),
            "scale": dataclasses.asdict(self.scale) if self.scale else None,
            "images_per_shard": self.images_per_shard,
        }


def resolve_scale(root, cfg: LabelConfig, first_ref=None) -> ScaleRule:
    """Metric when the dataset has intrinsics (``camera.json``), else the format's span."""
    if cfg.scale is not None:
        return cfg.scale
    has_cam = (Path(root) / "camera.json").is_file() or (
        cfg.fmt == "jacquard" and first_ref is not None
        and first_ref.path("camera.json").is_file())
    if has_cam:
        return ScaleRule("metric", px_per_m=float(cfg.gripper.px_per_m))
    return ScaleRule("span", span=default_span(cfg.fmt) * cfg.size / 64)


def find_images(root, cfg: LabelConfig):
    """(refs to label, problems) — problems are (key, reason) for images lacking files."""
    if cfg.fmt == "jacquard":
        need = {"RGB.png", _DEPTH_FILE[cfg.depth], "mask.png", "grasps.txt"}
        refs, problems = [], []
        for r in jacquard.scan(root):
            miss = r.lacking(need)
            (problems.append((r.key, "missing " + ", ".join(miss))) if miss else refs.append(r))
        return refs, problems
    refs, problems = [], []
    for r in cornell.scan(root):
        (problems.append((r.key, "missing " + ", ".join(r.missing))) if r.missing
         else refs.append(r))
    return refs, problems


def _read_record(root, ref, cfg: LabelConfig) -> ImageRecord:
    if cfg.fmt == "jacquard":
        part = "perfect_depth" if cfg.depth == "perfect" else "stereo_depth"
        s = jacquard.read_sample(root, ref, parts=("rgb", part, "mask"))
        return ImageRecord(ref.key, s.rgb, getattr(s, part), s.mask, s.grasps, s.camera)
    s = cornell.read_sample(ref)
    return ImageRecord(ref.key, s.rgb, s.depth, None, s.grasps, None)


_LABELLERS: dict = {}


def _labeller(cfg: LabelConfig):
    key = config_hash(cfg.to_json())
    if key not in _LABELLERS:
        from hybgrax.data.patches import make_labeller
        _LABELLERS.clear()
        _LABELLERS[key] = make_labeller(cfg.gripper, named_grid(cfg.grid, cfg.gripper),
                                        cfg.params, size=cfg.size, n_labels=cfg.n_labels,
                                        label_mask=cfg.label_mask, min_height=cfg.min_height)
    return _LABELLERS[key]


def _batches(n: int, b: int):
    """(start, padded size): full batches of b, the rest in batches of max(b // 8, 1)."""
    small = max(b // 8, 1)
    full = n - n % b
    out = [(i, b) for i in range(0, full, b)]
    return out + [(i, small) for i in range(full, n, small)]


def _read_patches(root, ref, cfg: LabelConfig):
    try:
        rec = _read_record(root, ref, cfg)
        h, w = rec.rgb.shape[:2]
        if min(h, w) < MIN_IMAGE_SIDE:  # its patches would be all padding
            return None, f"image too small: {w}×{h} px (need ≥ {MIN_IMAGE_SIDE} px a side)"
        return extract_patches(rec, cfg.scale, cfg.size, level=cfg.level,
                               min_height=cfg.min_height), None
    except (OSError, ValueError) as e:  # DatasetFormatError is a ValueError
        return None, str(e)


def _label_shard(root, out, cfg: LabelConfig, chash: str, index: int, refs, first: int,
                 io_threads: int = 1):
    """Read, crop, label and write one shard; returns its metadata.

    ``io_threads`` threads decode and crop images concurrently (cv2 releases the GIL); the
    results are used in image order, so the output does not depend on it.
    """
    parts, problems, keys = [], [], [r.key for r in refs]
    if io_threads > 1:
        with ThreadPoolExecutor(io_threads) as pool:
            read = list(pool.map(lambda r: _read_patches(root, r, cfg), refs))
    else:
        read = [_read_patches(root, r, cfg) for r in refs]
    for k, (ref, (p, err)) in enumerate(zip(refs, read)):
        if err is not None:
            problems.append((ref.key, err))
            continue
        p["image"] = np.full(len(p["centre"]), first + k, np.int32)
        parts.append(p)
    names = ["rgb", "depth", "centre", "scale", "pm_theta", "pm_width", "n_parallel", "image"]
    if cfg.fmt == "jacquard":
        names.append("mask_gt")
    s = cfg.size
    empty = {"rgb": ((0, s, s, 3), np.uint8), "depth": ((0, s, s), np.float32),
             "mask_gt": ((0, s, s), bool), "centre": ((0, 2), np.float32),
             "scale": ((0,), np.float32), "pm_theta": ((0,), np.float32),
             "pm_width": ((0,), np.float32), "n_parallel": ((0,), np.int32),
             "image": ((0,), np.int32)}
    arrays = {n: (np.concatenate([p[n] for p in parts]) if parts
                  else np.zeros(*empty[n])) for n in names}
    n = len(arrays["image"])
    label = _labeller(cfg)
    chunks = []
    for i, b in _batches(n, cfg.batch_size):
        d = arrays["depth"][i:i + b]
        m = arrays["mask_gt"][i:i + b] if "mask_gt" in arrays else np.zeros(d.shape, bool)
        pad = b - len(d)
        if pad:
            d = np.concatenate([d, np.repeat(d[-1:], pad, 0)])
            m = np.concatenate([m, np.repeat(m[-1:], pad, 0)])
        res = label(d, m)
        chunks.append({k: v[:b - pad] for k, v in res.items()})
    if chunks:
        arrays.update({k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]})
    else:
        a, w = named_grid(cfg.grid, cfg.gripper).shape
        nl = cfg.n_labels
        arrays.update(mask=np.zeros((0, s, s), bool), feasible=np.zeros((0, a, w), bool),
                      label_theta=np.zeros((0, nl), np.float32),
                      label_width=np.zeros((0, nl), np.float32),
                      label_q=np.zeros((0, nl), np.float32),
                      label_index=np.zeros((0, nl), np.int32),
                      label_valid=np.zeros((0, nl), bool))
    no_feasible = int(np.sum(~arrays["label_valid"][:, 0])) if n else 0
    info = {"config_hash": chash, "images": keys, "problems": problems,
            "no_feasible": no_feasible, "n_valid_labels": int(arrays["label_valid"].sum())}
    return write_shard(out, index, arrays, info)


def _init_worker():
    import cv2

    from hybgrax.workers import die_with_parent

    die_with_parent()
    cv2.setNumThreads(1)


def label_dataset(root, out, cfg: LabelConfig, *, workers: int = 1, progress: bool = True,
                  strict: bool = False) -> dict:
    """Label every image of the dataset at ``root`` into a patch set at ``out``.

    Returns:
      the manifest (also written to ``<out>/manifest.json``) plus "wall_s", "new_shards" and
      "new_patches" (those labelled by this call, not resumed).

    Raises:
      ValueError: a bad config, an ``out`` labelled with another config, or (``strict``) the
        first image with a problem.
    """
    t0 = time.perf_counter()
    if folder_problem(root):
        raise ValueError(folder_problem(root))
    refs, problems = find_images(root, cfg)
    if strict and problems:
        raise ValueError(f"{problems[0][0]}: {problems[0][1]}")
    if not refs:
        other = "cornell" if cfg.fmt == "jacquard" else "jacquard"
        hint = ("it is a labelled patch set, with a manifest.json, not images"
                if os.path.isfile(os.path.join(root, "manifest.json")) else
                f"{len(problems)} incomplete, e.g. {problems[0][0]}: {problems[0][1]}"
                if problems else f"wrong --format? this is {cfg.fmt}, the other is {other}")
        raise ValueError(f"{root}: no complete {cfg.fmt} images to label ({hint})")
    cfg = dataclasses.replace(cfg, scale=resolve_scale(root, cfg, refs[0] if refs else None))
    keys = [r.key for r in refs]
    config = dict(cfg.to_json(), images_sha256=hashlib.sha256(
        "\n".join(keys).encode()).hexdigest(), n_images=len(keys))
    chash = config_hash(config)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / "label_config.json"
    if cfg_path.is_file():
        old = json.loads(cfg_path.read_text()).get("config_hash")
        if old != chash:
            raise ValueError(f"{out} holds a patch set labelled with another config or "
                             f"dataset (hash {old[:12] if old else None} ≠ {chash[:12]}); "
                             f"use a new --out")
    else:
        tmp = cfg_path.with_name(".tmp-label_config.json")
        tmp.write_text(json.dumps({"config_hash": chash, "config": config}, indent=1,
                                  sort_keys=True) + "\n")
        os.replace(tmp, cfg_path)
    step = cfg.images_per_shard
    tasks = [(i, refs[s:s + step], s) for i, s in enumerate(range(0, len(refs), step))]
    metas: dict[int, dict] = {}
    todo = []
    for i, chunk, s in tasks:
        info = read_shard_info(out, i)
        damage = None
        if info is not None and info.get("config_hash") == chash:
            damage = shard_damage(out, i, info)  # a truncated shard is relabelled, not trusted
            if damage is None:
                metas[i] = info
                continue
            print(f"label: relabelling shard {i}: {damage}", file=sys.stderr)
        todo.append((i, chunk, s))
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(refs), initial=sum(len(c) for i, c, _ in tasks if i in metas),
                   unit="img", desc="label", dynamic_ncols=True)

    def done(meta):
        metas[meta["index"]] = meta
        if strict and meta["problems"]:
            k, why = meta["problems"][0]
            raise ValueError(f"{k}: {why}")
        if bar is not None:
            bar.update(len(meta["images"]))
            bar.set_postfix(patches=sum(m["count"] for m in metas.values()))

    try:
        if workers <= 1 or len(todo) <= 1:
            for i, chunk, s in todo:
                done(_label_shard(root, out, cfg, chash, i, chunk, s, io_threads=2))
        else:
            env = {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false "
                                "intra_op_parallelism_threads=1"}
            saved = {k: os.environ.get(k) for k in env}
            os.environ.update(env)  # inherited by the spawned workers only
            try:
                with ProcessPoolExecutor(workers, mp_context=get_context("spawn"),
                                         initializer=_init_worker) as pool:
                    futs = [pool.submit(_label_shard, root, out, cfg, chash, i, chunk, s)
                            for i, chunk, s in todo]
                    for f in futs:
                        done(f.result())
            finally:
                for k, v in saved.items():
                    os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
    finally:
        if bar is not None:
            bar.close()
    shards = [metas[i] for i, _, _ in tasks]
    all_problems = [list(p) for p in problems] + [p for m in shards for p in m["problems"]]
    extra = {
        "source": {"path": str(Path(root).resolve()), "format": cfg.fmt},
        "images": keys,
        "counts": {"images_found": len(keys) + len(problems), "images_labelled":
                   len(keys) - sum(len(m["problems"]) for m in shards),
                   "images_skipped": len(all_problems),
                   "patches": sum(m["count"] for m in shards),
                   "patches_no_feasible": sum(m["no_feasible"] for m in shards),
                   "valid_labels": sum(m["n_valid_labels"] for m in shards)},
        "problems": all_problems,
    }
    manifest = write_manifest(out, config, shards, extra)
    new = {i for i, _, _ in todo}
    return dict(manifest, wall_s=time.perf_counter() - t0, new_shards=len(todo),
                new_patches=sum(metas[i]["count"] for i in new))
