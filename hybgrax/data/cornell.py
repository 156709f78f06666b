"""Cornell grasping dataset (Jiang, Moseson & Saxena 2011): reader.

Layout: any folder tree holding, per image ``pcdXXXX``::

    pcdXXXXr.png      (480, 640, 3) colour image
    pcdXXXXcpos.txt   positive grasp rectangles: 4 lines "x y" per rectangle (image px)
    pcdXXXXd.tiff     (optional) float32 depth image, metres (as GG-CNN's preprocessing writes)
    pcdXXXX.txt       point cloud, PCD v0.7 ASCII with fields ``x y z rgb index``, mm

Depth comes from ``pcdXXXXd.tiff`` when present, otherwise from the point cloud: point ``k``
with ``index`` i lands at row ``i // W``, column ``i % W`` and its depth is the Euclidean norm
of (x, y, z), converted from millimetres to metres (GG-CNN / GR-ConvNet do the same). Pixels
without a point are 0 (= a hole for ``hybgrax.depth``).

Rectangles: the corners are given in order around the rectangle; as in GG-CNN and GR-ConvNet,
the edge from the first to the second corner is the closing axis (its length the opening) and
the second edge is the jaw size. A rectangle with a NaN coordinate (a few Cornell files have
them) is skipped and counted. A line that is not two numbers is an error naming file and line.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from hybgrax.data.jacquard import (Intrinsics, DatasetFormatError, Grasps, read_rgb,
                                   read_tiff_depth)
from hybgrax.rectangles import corners_to_grasp

__all__ = ["CornellRef", "CornellSample", "scan", "read_rectangles", "read_pcd_depth",
           "read_sample", "CORNELL_SHAPE"]

CORNELL_SHAPE = (480, 640)
_RGB = re.compile(r"^pcd(\d+)r\.png$")


class CornellRef(NamedTuple):
    """An image found by ``scan``: ``stem`` is the path without suffix (``.../pcd0100``)."""

    key: str
    stem: Path
    missing: tuple[str, ...]

    def path(self, suffix: str) -> Path:
        """The image's file with ``suffix`` (``"r.png"``, ``"cpos.txt"``, …)."""
        return self.stem.with_name(self.stem.name + suffix)


@dataclasses.dataclass(frozen=True)
class CornellSample:
    """One Cornell image.

    Attributes:
      key: path of the image relative to the root, without suffix ("01/pcd0100").
      rgb: (H, W, 3) uint8 RGB. depth: (H, W) float32 metres (0 = no measurement).
      grasps: Grasps (DESIGN conventions). n_skipped: rectangles skipped for NaN.
      camera: always None (Cornell ships no intrinsics).
    """

    key: str
    rgb: np.ndarray | None
    depth: np.ndarray | None
    grasps: Grasps
    n_skipped: int
    camera: Intrinsics | None = None


def _depth_path(stem: Path) -> Path | None:
    for suffix in ("d.tiff", ".txt"):
        p = stem.with_name(stem.name + suffix)
        if p.is_file():
            return p
    return None


def scan(root) -> list[CornellRef]:
    """Every ``pcdXXXXr.png`` under ``root`` (recursively), sorted by key.

    ``missing`` lists what the image lacks: ``"cpos.txt"`` and/or ``"depth"`` (neither a
    ``d.tiff`` nor a ``.txt`` point cloud). Raises ``FileNotFoundError`` for a missing root.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset folder {root} does not exist")
    refs = []
    for p in sorted(root.rglob("pcd*r.png")):
        m = _RGB.match(p.name)
        if not m:
            continue
        stem = p.with_name(f"pcd{m.group(1)}")
        missing = []
        if not stem.with_name(stem.name + "cpos.txt").is_file():
            missing.append("cpos.txt")
        if _depth_path(stem) is None:
            missing.append("depth")
        refs.append(CornellRef(stem.relative_to(root).as_posix(), stem, tuple(missing)))
    return sorted(refs, key=lambda r: r.key)


def read_rectangles(path) -> tuple[Grasps, int]:
    """Parse a ``cpos.txt`` file.

    Returns:
      grasps: the rectangles without NaN, in DESIGN conventions. n_skipped: NaN rectangles.

    Raises:
      DatasetFormatError: a line that is not two numbers, or a line count not a multiple of 4.
    """
    path = Path(path)
    pts, linenos = [], []
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            s = line.strip()
            if not s:
                continue
            parts = s.split()
            try:
                if len(parts) != 2:
                    raise ValueError
                pts.append([float(parts[0]), float(parts[1])])
            except ValueError:
                raise DatasetFormatError(f"{path}:{lineno}: expected 'x y' (two numbers), "
                                         f"got {s[:80]!r}") from None
            linenos.append(lineno)
    if len(pts) % 4:
        raise DatasetFormatError(f"{path}:{linenos[-1]}: {len(pts)} corner lines, not a "
                                 f"multiple of 4 (4 corners per rectangle)")
    if not pts:
        return Grasps.empty(), 0
    rects = np.asarray(pts, np.float64).reshape(-1, 4, 2)
    ok = np.all(np.isfinite(rects), axis=(1, 2))
    x, y, t, o, j = corners_to_grasp(rects[ok])
    return Grasps(x, y, t, o, j), int(np.sum(~ok))


def read_pcd_depth(path, shape=CORNELL_SHAPE) -> np.ndarray:
    """(H, W) float32 depth in metres from a Cornell ASCII PCD file (see module docstring)."""
    path = Path(path)
    fields, data_line = None, None
    with open(path, encoding="utf-8", errors="replace") as f:
        header = []
        for lineno, line in enumerate(f, start=1):
            header.append(line)
            if line.startswith("FIELDS"):
                fields = line.split()[1:]
            if line.startswith("DATA"):
                if line.split()[1:2] != ["ascii"]:
                    raise DatasetFormatError(f"{path}:{lineno}: only 'DATA ascii' is supported")
                data_line = lineno
                break
        if fields is None or data_line is None:
            raise DatasetFormatError(f"{path}: not a PCD file (no FIELDS / DATA header)")
        need = [k for k in ("x", "y", "z", "index") if k not in fields]
        if need:
            raise DatasetFormatError(f"{path}: PCD fields {fields} lack {need}")
        try:
            a = np.loadtxt(f, dtype=np.float64, ndmin=2)
        except ValueError as e:
            raise DatasetFormatError(f"{path}: bad point line after line {data_line} ({e})") \
                from None
    h, w = shape
    depth = np.zeros(h * w, np.float32)
    if a.size:
        if a.shape[1] != len(fields):
            raise DatasetFormatError(f"{path}: points have {a.shape[1]} values, header names "
                                     f"{len(fields)} fields")
        xyz = a[:, [fields.index("x"), fields.index("y"), fields.index("z")]]
        idx = a[:, fields.index("index")].astype(np.int64)
        if idx.min() < 0 or idx.max() >= h * w:
            raise DatasetFormatError(f"{path}: point index outside a {h}×{w} image")
        depth[idx] = (np.linalg.norm(xyz, axis=1) / 1000.0).astype(np.float32)
    return depth.reshape(h, w)


def read_sample(ref: CornellRef, *, parts=("rgb", "depth")) -> CornellSample:
    """Read one Cornell image; ``parts`` picks which images to load (others None).

    Raises:
      FileNotFoundError: naming the missing rectangles file or depth source, when needed.
    """
    cpos = ref.path("cpos.txt")
    if not cpos.is_file():
        raise FileNotFoundError(f"missing file {cpos}")
    grasps, skipped = read_rectangles(cpos)
    rgb = read_rgb(ref.path("r.png")) if "rgb" in parts else None
    depth = None
    if "depth" in parts:
        dp = _depth_path(ref.stem)
        if dp is None:
            raise FileNotFoundError(f"missing depth for {ref.stem}: neither "
                                    f"{ref.path('d.tiff')} nor {ref.path('.txt')}")
        shape = rgb.shape[:2] if rgb is not None else CORNELL_SHAPE
        depth = read_tiff_depth(dp) if dp.suffix == ".tiff" else read_pcd_depth(dp, shape)
    return CornellSample(key=ref.key, rgb=rgb, depth=depth, grasps=grasps, n_skipped=skipped)
