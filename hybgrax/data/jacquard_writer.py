"""Jacquard's on-disk layout (``hybgrax.data.jacquard``), written.

Writes are atomic per file (temporary file, then ``os.replace``) and ``grasps.txt`` is written
last, so ``sample_complete`` tells a finished sample from an interrupted one (resumable
generators skip finished samples).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np

from hybgrax.data.jacquard import FILES, Grasps, Intrinsics, JacquardSample, sample_path

__all__ = ["write_sample", "sample_complete", "write_camera", "write_grasps_file",
           "format_grasp_lines"]


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _imwrite(path: Path, img: np.ndarray) -> None:
    def w(tmp):
        # cv2 picks the codec from the extension: keep the real one at the end of the tmp name.
        if not cv2.imwrite(str(tmp), img):
            raise OSError(f"could not write {path}")
    _atomic_write(path, w)


def format_grasp_lines(grasps: Grasps) -> str:
    """``grasps.txt`` text for ``grasps`` (DESIGN θ converted to Jacquard degrees)."""
    a = grasps.as_array()
    if not np.all(np.isfinite(a)):
        raise ValueError("grasps must be finite")
    if np.any(a[:, 3] <= 0) or np.any(a[:, 4] <= 0):
        raise ValueError("grasp opening and jaw size must be positive")
    lines = []
    for x, y, t, o, j in a:
        tj = -np.degrees(t) + 0.0  # + 0.0: no "-0.0"
        lines.append(";".join(f"{v:.4f}" for v in (x, y, tj, o, j)))
    return "".join(ln + "\n" for ln in lines)


def write_grasps_file(path, grasps: Grasps) -> None:
    """Write ``grasps`` (DESIGN conventions) as a Jacquard ``grasps.txt`` (atomic)."""
    text = format_grasp_lines(grasps)
    _atomic_write(Path(path), lambda tmp: tmp.write_text(text))


def _check_image(name, a, shape, dtype):
    a = np.asarray(a)
    if a.shape != shape or a.dtype != dtype:
        raise ValueError(f"{name} must be {shape} {np.dtype(dtype).name}, got {a.shape} {a.dtype}")
    return a


def write_camera(root, camera: Intrinsics) -> Path:
    """Write the dataset-wide intrinsics ``<root>/camera.json`` (atomic)."""
    path = Path(root) / "camera.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(camera.to_dict(), indent=2, sort_keys=True)
    _atomic_write(path, lambda tmp: tmp.write_text(text + "\n"))
    return path


def write_sample(root, sample: JacquardSample) -> Path:
    """Write one sample in Jacquard's layout; returns its folder.

    Every file is written atomically and ``grasps.txt`` last (see ``sample_complete``). If
    ``sample.camera`` is set it is written as ``<i>_<id>_camera.json``. An existing sample of
    the same key is overwritten.

    Args:
      root: dataset folder (created if needed).
      sample: all images must be set: rgb (H, W, 3) uint8 RGB; perfect_depth and stereo_depth
        (H, W) float32 metres; mask (H, W) bool; grasps in DESIGN conventions.

    Raises:
      ValueError: on a bad object id, index, shape or dtype (message says what it got).
    """
    oid, idx = sample.object_id, sample.index
    if not oid or "/" in oid or "\\" in oid or oid.startswith("."):
        raise ValueError(f"object id must be a plain folder name, got {oid!r}")
    if not (isinstance(idx, (int, np.integer)) and idx >= 0):
        raise ValueError(f"sample index must be an int ≥ 0, got {idx!r}")
    if sample.rgb is None:
        raise ValueError("rgb is required")
    h, w = np.shape(sample.rgb)[:2]
    rgb = _check_image("rgb", sample.rgb, (h, w, 3), np.uint8)
    pd = _check_image("perfect_depth", sample.perfect_depth, (h, w), np.float32)
    sd = _check_image("stereo_depth", sample.stereo_depth, (h, w), np.float32)
    mask = _check_image("mask", sample.mask, (h, w), np.bool_)
    if not np.all(np.isfinite(pd)):
        raise ValueError("perfect_depth must be finite everywhere")
    text = format_grasp_lines(sample.grasps)
    folder = Path(root) / oid
    folder.mkdir(parents=True, exist_ok=True)
    gpath = sample_path(root, oid, idx, "grasps.txt")
    if gpath.exists():
        gpath.unlink()  # an overwrite is incomplete until grasps.txt is back
    _imwrite(sample_path(root, oid, idx, "RGB.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    _imwrite(sample_path(root, oid, idx, "perfect_depth.tiff"), pd)
    _imwrite(sample_path(root, oid, idx, "stereo_depth.tiff"), sd)
    _imwrite(sample_path(root, oid, idx, "mask.png"), mask.astype(np.uint8) * 255)
    if sample.camera is not None:
        ctext = json.dumps(sample.camera.to_dict(), indent=2, sort_keys=True) + "\n"
        _atomic_write(sample_path(root, oid, idx, "camera.json"),
                      lambda tmp: tmp.write_text(ctext))
    _atomic_write(gpath, lambda tmp: tmp.write_text(text))
    return folder


def sample_complete(root, object_id: str, index: int) -> bool:
    """True when all five files of the sample exist (a finished ``write_sample``)."""
    return all(sample_path(root, object_id, index, f).is_file() for f in FILES)
