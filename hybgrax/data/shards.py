"""Labelled patch sets on disk: shards of memory-mappable ``.npy`` files, a manifest, a loader.

Format (chosen so that training reads patches straight from the page cache, no decoding)::

    <out>/manifest.json              source, gripper, Q params, grid, counts, content hash
    <out>/label_config.json          the labelling config (checked when resuming)
    <out>/shard-00000/<field>.npy    one uncompressed .npy per field, first axis = patch
    <out>/shard-00000/shard.json     its images, patch count, per-file SHA-256

Uncompressed ``.npy`` per field per shard: ``np.load(mmap_mode="r")`` maps it without reading
(a 64×64 RGB-D patch with masks and labels is ≈ 34 KB, so a full Jacquard set is tens of GB and
must stream), any subset of fields can be loaded, and a shard is small enough (tens of images)
to be written atomically: it is assembled in a temporary folder and moved in place with
``os.replace``, so an interrupted run leaves only finished shards and resumes from them.

The content hash is SHA-256 over the canonical JSON of the labelling config (no paths, no
times, no worker count) followed by every shard's field names and file hashes in order; the
same dataset labelled with the same config gives the same hash on any run and worker count.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np

__all__ = ["evenly_spaced", "shard_dir", "write_shard", "read_shard_info", "shard_damage",
           "config_hash",
           "write_manifest", "PatchSet", "load_patch_set", "MANIFEST", "FORMAT_VERSION"]

MANIFEST = "manifest.json"
FORMAT_VERSION = 1


def evenly_spaced(total: int, n: int | None) -> np.ndarray:
    """Indices of at most ``n`` of ``total`` items, evenly spaced (all of them when
    ``n`` is None or ≥ total). Patch sets keep an image's ~40 patches together, so this covers
    many images where a prefix would cover few.

    Returns (min(n, total),) int, increasing (first and last item included when n ≥ 2).
    """
    if n is None or n >= total:
        return np.arange(total)
    return np.linspace(0, total - 1, n).round().astype(int)


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def config_hash(config: dict) -> str:
    """SHA-256 hex of the canonical JSON of ``config``."""
    return hashlib.sha256(_canonical(config).encode()).hexdigest()


def _file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


def shard_dir(out, index: int) -> Path:
    """The folder of shard ``index``: ``<out>/shard-<index:05d>``."""
    return Path(out) / f"shard-{index:05d}"


def write_shard(out, index: int, arrays: dict[str, np.ndarray], info: dict) -> dict:
    """Write one shard atomically; returns its ``shard.json`` content.

    Args:
      out: the patch-set folder. index: shard number.
      arrays: field name → (N, ...) array, all with the same N.
      info: extra JSON-able metadata (e.g. the images it covers); must include "config_hash".
    """
    counts = {k: int(np.shape(v)[0]) for k, v in arrays.items()}
    if len(set(counts.values())) > 1:
        raise ValueError(f"shard fields have different lengths: {counts}")
    final = shard_dir(out, index)
    tmp = Path(out) / f".tmp-{os.getpid()}-{final.name}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    files = {}
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        np.save(tmp / f"{name}.npy", a, allow_pickle=False)
        files[name] = {"sha256": _file_hash(tmp / f"{name}.npy"), "dtype": a.dtype.str,
                       "shape": list(a.shape)}
    meta = dict(info, index=index, count=next(iter(counts.values()), 0), files=files)
    _write_json(tmp / "shard.json", meta)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return meta


def _open_field(path: Path, want: dict | None):
    """(memory-mapped array, None) or (None, why not): unreadable, or not the shape (and
    dtype) ``want`` — a ``shard.json`` files entry — describes."""
    try:
        a = np.load(path, mmap_mode="r")
    except (ValueError, OSError, EOFError) as e:
        return None, f"unreadable, truncated? ({str(e).split('.')[0]})"
    if want is not None and (list(a.shape) != want["shape"] or a.dtype.str != want["dtype"]):
        return None, f"shape {list(a.shape)}, shard.json says {want['shape']} (truncated?)"
    return a, None


def shard_damage(out, index: int, info: dict) -> str | None:
    """Why a written shard cannot be trusted (a file missing, truncated or changed since it was
    written: its size, then its SHA-256 against ``shard.json``), or None when it is intact."""
    d = shard_dir(out, index)
    for name, f in sorted(info.get("files", {}).items()):
        path = d / f"{name}.npy"
        if not path.is_file():
            return f"{path} is missing"
        if _open_field(path, f)[1] is not None:
            return f"{path} is truncated or not the array shard.json describes"
        if _file_hash(path) != f["sha256"]:
            return f"{path} has changed since it was written (SHA-256 differs)"
    return None


def read_shard_info(out, index: int) -> dict | None:
    """The shard's metadata, or None when it is not (completely) written."""
    p = shard_dir(out, index) / "shard.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError:
        return None


def write_manifest(out, config: dict, shards: list[dict], extra: dict) -> dict:
    """Write ``manifest.json`` from the config and the shards' metadata (in shard order).

    ``extra`` holds counts and anything run-specific; the content hash covers ``config`` and
    the shard files only.
    """
    h = hashlib.sha256(_canonical(config).encode())
    for s in shards:
        for name in sorted(s["files"]):
            h.update(f"{s['index']}:{name}:{s['files'][name]['sha256']}\n".encode())
    manifest = dict(extra, format_version=FORMAT_VERSION, config=config,
                    content_hash=h.hexdigest(),
                    shards=[{"dir": shard_dir("", s["index"]).name, "count": s["count"]}
                            for s in shards],
                    fields={n: {"dtype": f["dtype"], "shape": f["shape"][1:]}
                            for n, f in (shards[0]["files"].items() if shards else [])})
    _write_json(Path(out) / MANIFEST, manifest)
    return manifest


class PatchSet:
    """A labelled patch set, memory-mapped.

    Attributes:
      root: its folder. manifest: the parsed manifest. fields: field names.
    """

    def __init__(self, root):
        self.root = Path(root)
        path = self.root / MANIFEST
        if self.root.is_file():
            raise FileNotFoundError(f"patch set folder {root} is a file, not a folder (hybgrax "
                                    f"label --out writes one)")
        if not path.is_file():
            raise FileNotFoundError(f"{path} not found (is {root} a finished patch set?)")
        self.manifest = json.loads(path.read_text())
        self.fields = sorted(self.manifest["fields"])
        self._counts = np.asarray([s["count"] for s in self.manifest["shards"]], np.int64)
        self._starts = np.concatenate([[0], np.cumsum(self._counts)])
        self._maps: dict[tuple[int, str], np.ndarray] = {}

    def __len__(self) -> int:
        return int(self._starts[-1])

    def shard_array(self, shard: int, field: str) -> np.ndarray:
        """The memory-mapped (count, ...) array of one field of one shard.

        ``count`` is the shard's patch count; the per-patch shape and dtype are the manifest's
        for ``field`` (e.g. ``rgb`` (S, S, 3) uint8, ``depth`` (S, S) float32, ``feasible``
        (A, W) bool). A KeyError for an unknown field, a ValueError for a damaged file.
        """
        if field not in self.manifest["fields"]:
            raise KeyError(f"no field {field!r}; fields are {self.fields}")
        key = (shard, field)
        if key not in self._maps:
            d = self.root / self.manifest["shards"][shard]["dir"]
            path = d / f"{field}.npy"
            a, why = _open_field(path, self.manifest["shards"][shard].get("files", {}).get(field))
            if why is not None:
                raise ValueError(f"{path}: patch-set file {why}; relabel with the same --out "
                                 f"to rebuild it")
            self._maps[key] = a
        return self._maps[key]

    def get(self, indices, fields=None) -> dict[str, np.ndarray]:
        """Patches at global ``indices`` (any order, (N,) int or a scalar).

        Returns a dict field → (N, ...) array (per-patch shape and dtype from the manifest),
        in the order of ``indices``, for ``fields`` (default: all).
        """
        idx = np.asarray(indices, np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= len(self)):
            raise IndexError(f"patch index out of range [0, {len(self)})")
        fields = self.fields if fields is None else list(fields)
        shard = np.searchsorted(self._starts, idx, side="right") - 1
        out = {}
        for f in fields:
            spec = self.manifest["fields"][f]
            arr = np.empty((idx.size, *spec["shape"]), np.dtype(spec["dtype"]))
            for s in np.unique(shard):
                sel = shard == s
                local = idx[sel] - self._starts[s]
                order = np.argsort(local, kind="stable")  # sorted reads from the map
                arr[np.flatnonzero(sel)[order]] = self.shard_array(int(s), f)[local[order]]
            out[f] = arr
        return out

    def batches(self, batch_size: int, *, fields=None, seed: int | None = None,
                drop_last: bool = False) -> Iterator[dict[str, np.ndarray]]:
        """One epoch of batches; shuffled by ``np.random.default_rng(seed)`` unless seed is None.

        Yields:
          dicts of (B, ...) numpy arrays (the last one smaller unless ``drop_last``).
        """
        if batch_size < 1:
            raise ValueError(f"batch_size must be ≥ 1, got {batch_size}")
        n = len(self)
        order = np.arange(n) if seed is None else np.random.default_rng(seed).permutation(n)
        stop = n - n % batch_size if drop_last else n
        for i in range(0, stop, batch_size):
            yield self.get(order[i:i + batch_size], fields)


def load_patch_set(root) -> PatchSet:
    """Open a patch set written by ``hybgrax label``."""
    return PatchSet(root)
