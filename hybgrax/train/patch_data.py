"""Labelled patch sets in memory for GAdaNext's trainer: ``PatchData`` and ``load_patch_dirs``.

Split out of ``hybgrax.train.gadanext`` (which re-exports both). The files are read by the one
patch-set reader, ``hybgrax.data.shards.load_patch_set``; this module only lays several
grippers' sets side by side, sharing one copy of the images when the sets were cut from the
same patches.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from hybgrax.grids import CandidateGrid, named_grid
from hybgrax.grippers import gripper_from_dict

__all__ = ["PatchData", "load_patch_dirs"]


@dataclasses.dataclass
class PatchData:
    """Labelled patches in memory (NumPy); N patches, P labels each.

    Attributes:
      rgb: (N, S, S, 3) uint8. depth: (N, S, S) float32 metres.
      positives: (N, P) int32 flat indices into ``grid`` (row-major (A, W)).
      valid: (N, P) bool. gripper: (N,) int32 index into ``specs``.
      group: (N,) int64 source-image id (the validation split never splits a group).
      mask: (N, S, S) bool ground-truth object mask, or None (enables patch success).
      specs: the grippers. grid: the training grid (shared by all grippers).
      rows: (N,) int index into the first axis of rgb/depth/mask, or None (identity). Label
        sets of several grippers over the same images share one copy of them this way
        (five grippers' train sets: 2.6 GB instead of 13 GB).
    """

    rgb: np.ndarray
    depth: np.ndarray
    positives: np.ndarray
    valid: np.ndarray
    gripper: np.ndarray
    group: np.ndarray
    specs: list
    grid: CandidateGrid
    mask: np.ndarray | None = None
    rows: np.ndarray | None = None

    def __post_init__(self):
        n, m, s = self.positives.shape[0], self.rgb.shape[0], self.rgb.shape[1]
        shapes = {"rgb": (m, s, s, 3), "depth": (m, s, s), "positives": (n,
                  self.positives.shape[1]), "valid": self.positives.shape, "gripper": (n,),
                  "group": (n,)}
        if self.rows is None and m != n:
            raise ValueError(f"PatchData has {m} images for {n} label rows and no `rows` index")
        for k, shp in shapes.items():
            if np.shape(getattr(self, k)) != shp:
                raise ValueError(f"PatchData.{k} must be {shp}, got {np.shape(getattr(self, k))}")
        if self.mask is not None and np.shape(self.mask) != (m, s, s):
            raise ValueError(f"PatchData.mask must be {(m, s, s)}, got {np.shape(self.mask)}")
        if self.rows is not None:
            if np.shape(self.rows) != (n,):
                raise ValueError(f"PatchData.rows must be {(n,)}, got {np.shape(self.rows)}")
            if n and (self.rows.min() < 0 or self.rows.max() >= m):
                raise ValueError(f"PatchData.rows must index the {m} images")

    def __len__(self) -> int:
        return int(self.positives.shape[0])

    def image_rows(self, idx) -> np.ndarray:
        """Rows of rgb/depth/mask that the label rows ``idx`` refer to: (B,) int → (B,) int."""
        idx = np.asarray(idx)
        return idx if self.rows is None else self.rows[idx]

    def masks(self, idx) -> np.ndarray:
        """Object masks of label rows ``idx`` ((B,) int): (B, S, S) bool (``mask`` must be set)."""
        return np.asarray(self.mask[self.image_rows(idx)])

    def take(self, idx) -> dict:
        """A batch of label rows ``idx`` ((B,) int), NumPy arrays: rgb (B, S, S, 3) uint8, depth
        (B, S, S) float32 metres, positives (B, P) int32, valid (B, P) bool, gripper (B,) int32."""
        r = self.image_rows(idx)
        b = {"rgb": self.rgb[r], "depth": self.depth[r], "positives": self.positives[idx],
             "valid": self.valid[idx], "gripper": self.gripper[idx]}
        return {k: np.asarray(v) for k, v in b.items()}


def load_patch_dirs(dirs) -> PatchData:
    """Load patch sets written by ``hybgrax label`` (one per gripper) into one PatchData."""
    from hybgrax.data.shards import load_patch_set

    parts, own, rows, specs, grid = [], [], [], [], None
    first = None  # (source, centres/images) of the first set: later sets over the same patches
    offset = 0    # reuse its rgb/depth/mask, which are rows 0..n-1 of the images
    for gi, d in enumerate(dirs):
        ps = load_patch_set(d)
        cfg = ps.manifest["config"]
        spec = gripper_from_dict(cfg["gripper"], source=str(d))
        g = named_grid(cfg["grid"]["name"], spec)
        if grid is not None and g.shape != grid.shape:
            raise ValueError(f"{d}: grid {g.shape} differs from the first set's {grid.shape}")
        grid = g if grid is None else grid
        mfield = "mask_gt" if "mask_gt" in ps.fields else None
        n = len(ps)
        if n == 0:
            imgs = ps.manifest.get("counts", {}).get("images_labelled", "?")
            raise ValueError(f"{d}: the patch set holds no patches (its {imgs} labelled "
                             f"image(s) have no grasp to crop a patch at)")
        a = ps.get(np.arange(n), ["centre", "image", "label_index", "label_valid"])
        src = json.dumps(ps.manifest.get("source"), sort_keys=True)
        same = (first is not None and first[0] == src and
                all(np.array_equal(first[1][k], a[k]) for k in ("centre", "image")))
        if first is None:
            first = (src, {k: a[k] for k in ("centre", "image")})
        if same:
            rows.append(np.arange(n))
        else:
            own.append(ps.get(np.arange(n), ["rgb", "depth"] + ([mfield] if mfield else [])))
            rows.append(np.arange(offset, offset + n))
            offset += n
        a["gripper"] = np.full(n, gi, np.int32)
        a["image"] = a["image"].astype(np.int64) + gi * (1 << 32)
        parts.append(a)
        specs.append(spec)
    if not parts:
        raise ValueError("no patch sets given")
    cat = lambda k, ps=parts: np.concatenate([p[k] for p in ps])
    has_mask = all("mask_gt" in p for p in own)
    return PatchData(rgb=cat("rgb", own), depth=cat("depth", own).astype(np.float32),
                     positives=cat("label_index").astype(np.int32), valid=cat("label_valid"),
                     gripper=cat("gripper"), group=cat("image"), specs=specs, grid=grid,
                     mask=cat("mask_gt", own) if has_mask else None,
                     rows=None if len(own) == len(parts) else np.concatenate(rows))
