"""Jacquard's on-disk layout and its reader (the writer: ``hybgrax.data.jacquard_writer``).

Layout (Depierre et al. 2018), one folder per object::

    <root>/<object id>/<i>_<object id>_RGB.png            (H, W, 3) colour image
    <root>/<object id>/<i>_<object id>_perfect_depth.tiff (H, W) float32 depth, metres
    <root>/<object id>/<i>_<object id>_stereo_depth.tiff  (H, W) float32 noisy depth, metres
    <root>/<object id>/<i>_<object id>_mask.png           (H, W) object mask, 0 / 255
    <root>/<object id>/<i>_<object id>_grasps.txt         one grasp per line: x;y;theta;opening;jaws size

``i`` is the scene (image) index of that object. Our writer may add two optional files that
Jacquard itself does not have: ``<i>_<object id>_camera.json`` (the sample's intrinsics) or a
dataset-wide ``<root>/camera.json``; the reader takes the per-sample one first.

``grasps.txt`` convention and its conversion
-------------------------------------------
x, y are pixel coordinates of the image (x = column, y = row, y pointing down); theta is in
degrees measured in that y-down frame, i.e. the closing axis is ``(cos θJ, sin θJ)`` in (x, y)
pixels, which is *clockwise* as seen in the image. DESIGN.md's θ is counter-clockwise as seen,
so ``θ = −radians(θJ)`` (GR-ConvNet's Jacquard loader does the same negation). ``opening`` is
the rectangle's extent along the closing axis and ``jaws size`` its extent across it, both in
image pixels. Several lines with the same (x, y, θ) are one grasp at several jaw sizes
(``group_jaw_sizes``). ``tests/test_data_jacquard.py`` checks the sign with a drawn rectangle.

"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from hybgrax.images import as_stored, folder_problem, integer_depth_hint

__all__ = [
    "Intrinsics", "Grasps", "JacquardSample", "SampleRef", "DatasetFormatError", "FILES",
    "sample_path", "read_camera", "read_grasps_file", "group_jaw_sizes",
    "scan", "read_sample", "read_rgb", "read_tiff_depth", "read_jacquard_mask",
]

FILES = ("RGB.png", "perfect_depth.tiff", "stereo_depth.tiff", "mask.png", "grasps.txt")
_NAME = re.compile(r"^(\d+)_(.+)_(" + "|".join(re.escape(f) for f in FILES + ("camera.json",))
                   + r")$")


class DatasetFormatError(ValueError):
    """A file of a dataset does not follow its format (message names the file and line)."""


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a top-down camera, in pixels of the image they describe.

    Attributes:
      fx, fy: focal lengths, px. cx, cy: principal point (x = column, y = row), px.
      width, height: image size, px.
      extra: anything else a generator wants to record (e.g. camera height, noise model).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    extra: dict = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        """A JSON-able dict (the inverse of ``from_dict``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict, source: str = "camera") -> "Intrinsics":
        """From a ``to_dict`` dict; a DatasetFormatError naming ``source`` when it is bad."""
        try:
            return cls(fx=float(d["fx"]), fy=float(d["fy"]), cx=float(d["cx"]), cy=float(d["cy"]),
                       width=int(d["width"]), height=int(d["height"]),
                       extra=dict(d.get("extra", {})))
        except (KeyError, TypeError, ValueError) as e:
            raise DatasetFormatError(f"{source}: bad camera intrinsics ({e!r}); need fx, fy, "
                                     f"cx, cy, width, height") from None


class Grasps(NamedTuple):
    """Parallel-gripper grasp rectangles in DESIGN.md's conventions; all (N,) float64.

    x, y: centre, image px (column, row). theta: radians, CCW as seen in the image.
    opening: extent along the closing axis, px. jaw: jaw size (extent across it), px.
    """

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    opening: np.ndarray
    jaw: np.ndarray

    @classmethod
    def empty(cls) -> "Grasps":
        """No grasps: five (0,) float64 arrays."""
        return cls(*(np.zeros(0) for _ in range(5)))

    @classmethod
    def from_array(cls, a) -> "Grasps":
        """From an (N, 5) array of (x, y, theta, opening, jaw) rows."""
        a = np.asarray(a, np.float64).reshape(-1, 5)
        return cls(*(a[:, k].copy() for k in range(5)))

    def as_array(self) -> np.ndarray:
        """(N, 5) float64 rows (x, y, theta, opening, jaw)."""
        return np.stack([np.asarray(v, np.float64) for v in self], axis=1).reshape(-1, 5)

    def __len__(self) -> int:  # number of lines, not of fields
        return int(np.shape(self.x)[0])


@dataclasses.dataclass(frozen=True)
class JacquardSample:
    """One image of a Jacquard-format dataset.

    Attributes:
      object_id: the object folder name (no path separators). index: the image index i ≥ 0.
      rgb: (H, W, 3) uint8, RGB order. perfect_depth: (H, W) float32 metres.
      stereo_depth: (H, W) float32 metres (NaN / ≤ 0 = no measurement). mask: (H, W) bool.
      grasps: Grasps. camera: Intrinsics or None.
      Readers leave the images they were not asked for as None.
    """

    object_id: str
    index: int
    rgb: np.ndarray | None
    perfect_depth: np.ndarray | None
    stereo_depth: np.ndarray | None
    mask: np.ndarray | None
    grasps: Grasps
    camera: Intrinsics | None = None


class SampleRef(NamedTuple):
    """A sample found by ``scan``: its key, folder, and which of ``FILES`` are missing."""

    object_id: str
    index: int
    folder: Path
    missing: tuple[str, ...]

    @property
    def key(self) -> str:
        """``"<object id>/<index>"``."""
        return f"{self.object_id}/{self.index}"

    def path(self, suffix: str) -> Path:
        """The sample's file ``<folder>/<i>_<object id>_<suffix>``."""
        return self.folder / f"{self.index}_{self.object_id}_{suffix}"

    def lacking(self, need) -> list[str]:
        """Those of the files ``need`` (names from ``FILES``) that this sample lacks, in
        ``FILES`` order."""
        return [f for f in self.missing if f in need]


def sample_path(root, object_id: str, index: int, suffix: str) -> Path:
    """``<root>/<object id>/<i>_<object id>_<suffix>``."""
    return Path(root) / object_id / f"{int(index)}_{object_id}_{suffix}"


# ----------------------------------------------------------------------------- reading

def read_grasps_file(path) -> Grasps:
    """Parse a Jacquard ``grasps.txt`` into DESIGN conventions (θ = −radians(θJ)).

    Blank lines are ignored. Raises ``DatasetFormatError`` naming the file and line number for
    a line that is not five finite ';'-separated numbers with positive opening and jaw size.
    """
    path = Path(path)
    rows = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            s = line.strip()
            if not s:
                continue
            parts = s.split(";")
            try:
                if len(parts) != 5:
                    raise ValueError
                vals = [float(p) for p in parts]
                if not all(np.isfinite(vals)) or vals[3] <= 0 or vals[4] <= 0:
                    raise ValueError
            except ValueError:
                raise DatasetFormatError(
                    f"{path}:{lineno}: expected 'x;y;theta;opening;jaws size' (5 finite numbers,"
                    f" opening and jaws size > 0), got {s[:80]!r}") from None
            rows.append(vals)
    if not rows:
        return Grasps.empty()
    a = np.asarray(rows, np.float64)
    a[:, 2] = -np.radians(a[:, 2])
    return Grasps.from_array(a)


def group_jaw_sizes(grasps: Grasps, decimals: int = 3):
    """Group lines at the same (x, y, θ): one grasp at several jaw sizes.

    Returns:
      first: Grasps, the first line of each group, in order of first appearance.
      groups: list of (n_g,) int arrays, the line indices of each group (jaws = grasps.jaw[g]).
    """
    key = np.round(np.stack([grasps.x, grasps.y, grasps.theta], axis=1), decimals)
    _, first_idx, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first_idx, kind="stable")
    groups = [np.flatnonzero(inverse == u) for u in order]
    firsts = np.asarray([g[0] for g in groups], np.int64)
    return Grasps(*(np.asarray(v)[firsts] for v in grasps)), groups


def scan(root) -> list[SampleRef]:
    """Every sample under ``root`` (any file of the layout present), sorted by key.

    A sample that lacks some of ``FILES`` is returned with them in ``missing``: callers report
    it. Raises ``FileNotFoundError`` if ``root`` is not a folder.
    """
    root = Path(root)
    if folder_problem(root):
        raise FileNotFoundError(folder_problem(root))
    found: dict[tuple[str, int], set[str]] = {}
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for f in folder.iterdir():
            m = _NAME.match(f.name)
            if m and m.group(2) == folder.name:
                found.setdefault((folder.name, int(m.group(1))), set()).add(m.group(3))
    return [SampleRef(oid, idx, root / oid, tuple(f for f in FILES if f not in have))
            for (oid, idx), have in sorted(found.items())]


def _need(path: Path) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"missing file {path}")
    return path


def _imread(path, flags) -> np.ndarray:
    """The image as stored (an EXIF orientation is not applied: the depth has none)."""
    img = cv2.imread(str(_need(Path(path))), as_stored(flags))
    if img is None:
        raise DatasetFormatError(f"{path}: not a readable image")
    return img


def read_rgb(path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from a colour image file."""
    return cv2.cvtColor(_imread(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def read_tiff_depth(path) -> np.ndarray:
    """(H, W) float32 depth (metres) from a single-channel float TIFF; NaN, ±inf and ≤ 0 (the
    stereo depth's −1) are kept as holes. Integer depth is refused: the format stores float
    metres, and millimetres read as metres would move every label. (``hybgrax.images.
    read_depth`` is the prediction CLI's reader of any depth file, with a unit scale.)"""
    img = _imread(path, cv2.IMREAD_UNCHANGED)
    if img.ndim != 2:
        raise DatasetFormatError(f"{path}: depth must be single-channel, got shape {img.shape}")
    if not np.issubdtype(img.dtype, np.floating):
        raise DatasetFormatError(f"{path}: depth must be float metres, got {img.dtype} ("
                                 + integer_depth_hint(img, "multiply by {unit} and save as "
                                                      "float TIFF") + ")")
    img = img.astype(np.float32, copy=False)
    if not (np.isfinite(img) & (img > 0)).any():
        raise DatasetFormatError(f"{path}: depth has no valid reading (all NaN, ±inf or ≤ 0)")
    return img


def read_jacquard_mask(path) -> np.ndarray:
    """(H, W) bool mask: pixels > 127 of a grayscale (or colour) image, as Jacquard's
    ``_mask.png`` files store it. (``hybgrax.images.read_mask``, the CLI's reader of a user's
    mask, counts any non-zero pixel.)"""
    return _imread(path, cv2.IMREAD_GRAYSCALE) > 127


def read_camera(root, object_id: str | None = None, index: int | None = None) -> Intrinsics | None:
    """The sample's ``<i>_<id>_camera.json``, else ``<root>/camera.json``, else None."""
    paths = []
    if object_id is not None and index is not None:
        paths.append(sample_path(root, object_id, index, "camera.json"))
    paths.append(Path(root) / "camera.json")
    for p in paths:
        if p.is_file():
            try:
                d = json.loads(p.read_text())
            except json.JSONDecodeError as e:
                raise DatasetFormatError(f"{p}: invalid JSON ({e})") from None
            return Intrinsics.from_dict(d, str(p))
    return None


def read_sample(root, ref: SampleRef | tuple[str, int], *,
                parts=("rgb", "perfect_depth", "stereo_depth", "mask")) -> JacquardSample:
    """Read one sample; ``parts`` says which images to load (the others are None).

    Raises:
      FileNotFoundError: naming the first missing file that is needed.
      DatasetFormatError: for an unreadable image or a malformed grasps line.
    """
    oid, idx = (ref.object_id, ref.index) if isinstance(ref, SampleRef) else ref
    unknown = set(parts) - {"rgb", "perfect_depth", "stereo_depth", "mask"}
    if unknown:
        raise ValueError(f"unknown sample parts {sorted(unknown)}")

    def p(s):
        return sample_path(root, oid, idx, s)

    grasps = read_grasps_file(_need(p("grasps.txt")))
    files = dict(zip(("rgb", "perfect_depth", "stereo_depth", "mask"), FILES))
    readers = dict(rgb=read_rgb, perfect_depth=read_tiff_depth,
                   stereo_depth=read_tiff_depth, mask=read_jacquard_mask)
    images = {k: readers[k](p(f)) if k in parts else None for k, f in files.items()}
    shapes = {k: v.shape[:2] for k, v in images.items() if v is not None}
    if len(set(shapes.values())) > 1:
        first = next(iter(shapes))
        odd = next(k for k, v in shapes.items() if v != shapes[first])
        raise DatasetFormatError(f"{p(files[odd])}: {odd} is {shapes[odd][1]}×{shapes[odd][0]} px "
                                 f"but {files[first]} is {shapes[first][1]}×{shapes[first][0]}")
    g = grasps.as_array()
    if len(g) and shapes:
        h, w = next(iter(shapes.values()))
        out = (g[:, 0] < -0.5) | (g[:, 0] > w - 0.5) | (g[:, 1] < -0.5) | (g[:, 1] > h - 0.5)
        if out.any():
            k = int(np.argmax(out))
            raise DatasetFormatError(f"{p('grasps.txt')}: grasp {k + 1} has its centre "
                                     f"({g[k, 0]:g}, {g[k, 1]:g}) outside the {w}×{h} px image")
    return JacquardSample(object_id=oid, index=idx, grasps=grasps,
                          camera=read_camera(root, oid, idx), **images)
