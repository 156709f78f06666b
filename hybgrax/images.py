"""Reading and writing the images the CLI takes and makes (OpenCV), with one-line errors."""

from __future__ import annotations

import os
from importlib import resources

import cv2
import numpy as np

__all__ = ["read_mask", "read_image", "write_image", "sample_mask_path", "sample_scene_paths"]


def sample_mask_path() -> str:
    """The packaged 64×64 sample object mask (a hammer-like shape; non-zero = object)."""
    return str(resources.files("hybgrax") / "assets" / "sample_mask.png")


def sample_scene_paths() -> tuple[str, str, str]:
    """(RGB.png, depth.tiff in metres, mask.png) of the packaged 224×224 sample scene.

    It is scene 0 of object random_009 in our synthetic test split (``hybgrax synth --split
    test --seed 2``), chosen by that rule, not by how well the models do on it.
    """
    root = resources.files("hybgrax") / "assets"
    return tuple(str(root / f"sample_scene_{k}") for k in ("rgb.png", "depth.tiff", "mask.png"))


def read_image(path: str | os.PathLike, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """cv2.imread that raises ``ValueError`` for a missing file or one that is not an image."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"file not found: {path}")
    img = cv2.imread(path, flags)
    if img is None:
        raise ValueError(f"not an image (or an unsupported format): {path}")
    return img


def read_mask(path: str | os.PathLike) -> np.ndarray:
    """A binary mask image: (S, S) bool, non-zero (in any channel) = object.

    Raises:
      ValueError: missing file, not an image, or not square.
    """
    img = read_image(path)
    mask = img.reshape(img.shape[0], img.shape[1], -1)
    if img.ndim == 3 and img.shape[2] == 4:  # ignore alpha
        mask = mask[..., :3]
    mask = np.any(mask != 0, axis=-1)
    if mask.shape[0] != mask.shape[1]:
        raise ValueError(f"mask must be square (its centre is the grasp point), got {mask.shape}: "
                         f"{os.fspath(path)}")
    return mask


def write_image(path: str | os.PathLike, img: np.ndarray) -> None:
    """Write an image atomically; raise ValueError if OpenCV cannot encode it there."""
    path = os.fspath(path)
    root, ext = os.path.splitext(path)
    tmp = f"{root}.tmp{ext or '.png'}"
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise ValueError(f"output directory does not exist: {d}")
    if not cv2.imwrite(tmp, img):
        raise ValueError(f"could not write image {path} (unsupported extension?)")
    os.replace(tmp, path)
