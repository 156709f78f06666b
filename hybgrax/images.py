"""Reading and writing the images the CLI takes and makes (OpenCV), with one-line errors."""

from __future__ import annotations

import os
from importlib import resources

import cv2
import numpy as np

__all__ = ["read_mask", "read_image", "read_depth", "write_image", "sample_mask_path",
           "sample_scene_paths"]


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


def as_stored(flags: int) -> int:
    """cv2.imread ``flags`` that keep the pixels as stored: EXIF orientation not applied
    (``IMREAD_UNCHANGED`` already ignores it)."""
    return flags if flags == cv2.IMREAD_UNCHANGED else flags | cv2.IMREAD_IGNORE_ORIENTATION


def read_image(path: str | os.PathLike, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """cv2.imread that raises ``ValueError`` for a missing file or one that is not an image.

    Returns (H, W) or (H, W, C) as ``flags`` reads it (colour in OpenCV's BGR(A) order; the
    file's dtype with the default ``IMREAD_UNCHANGED``, e.g. uint8, uint16 or float32).
    Pixels as stored: a JPEG's EXIF orientation is not applied (the depth image it pairs with
    has none, so turning the colour image alone would misalign the two).
    """
    path = os.fspath(path)
    if (why := file_problem(path)) is not None:
        raise ValueError(why)
    img = cv2.imread(path, as_stored(flags))
    if img is None:
        raw = None if flags == cv2.IMREAD_UNCHANGED else cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if raw is not None:  # e.g. a float depth TIFF given as the colour image
            what = "a colour image" if flags == cv2.IMREAD_COLOR else f"with flags {flags}"
            ch = 1 if raw.ndim == 2 else raw.shape[2]
            raise ValueError(f"{path}: holds {ch}-channel {raw.dtype} pixels, which cannot be "
                             f"read as {what} (a depth image given in its place?)")
        hint = (" (a NumPy .npz archive: save the array with numpy.save as .npy)"
                if path.lower().endswith(".npz") else "")
        raise ValueError(f"not an image (or an unsupported format, or truncated): {path}"
                         + hint)
    return img


def read_mask(path: str | os.PathLike) -> np.ndarray:
    """A binary mask image: (S, S) bool, non-zero (in any channel) = object.

    Raises:
      ValueError: missing file, not an image, a float image with NaN or inf, or not square.
    """
    img = read_image(path)
    if np.issubdtype(img.dtype, np.floating) and not np.isfinite(img).all():
        raise ValueError(f"mask holds NaN or inf (a float mask must be 0 = free, non-zero = "
                         f"object): {os.fspath(path)}")
    mask = img.reshape(img.shape[0], img.shape[1], -1)
    if img.ndim == 3 and img.shape[2] == 4:  # ignore alpha
        mask = mask[..., :3]
    mask = np.any(mask != 0, axis=-1)
    if mask.shape[0] != mask.shape[1]:
        raise ValueError(f"mask must be square (its centre is the grasp point), got {mask.shape}: "
                         f"{os.fspath(path)}")
    return mask


def read_depth(path: str | os.PathLike, scale: float | None = None) -> np.ndarray:
    """A depth image in float metres: ``.npy`` or an image file (TIFF, as Jacquard's), (H, W)
    float32. Holes (NaN, ±inf, ≤ 0) are kept for the pipeline to fill.

    ``scale``: metres per stored unit (0.001 for a uint16 PNG in millimetres); the readings are
    multiplied by it, whatever their type. Without it the file must hold float metres: integer
    depth is refused, never guessed (a millimetre PNG read as metres moves every grasp).

    Raises:
      ValueError: naming the file: missing, not a NumPy array / image, not single-channel,
        integer without ``scale``, without a single valid reading, or with a median reading
        outside ``DEPTH_RANGE_M`` (0.05–20 m: float millimetres read as metres, say).
    """
    if scale is not None and not (np.isfinite(scale) and 0 < scale <= MAX_DEPTH_SCALE):
        raise ValueError(f"depth scale must be a positive number of metres per unit, at most "
                         f"{MAX_DEPTH_SCALE:g}, got {scale}")
    path = os.fspath(path)
    if path.lower().endswith(".npy"):
        if (why := file_problem(path)) is not None:
            raise ValueError(why)
        with open(path, "rb") as fh:
            magic = fh.read(6)
        if magic != b"\x93NUMPY":
            raise ValueError(f"not a NumPy array file ("
                             f"{'empty file' if not magic else 'no .npy header'}): {path}")
        try:
            d = np.load(path, allow_pickle=False)
        except (EOFError, ValueError, OSError) as e:
            raise ValueError(f"not a readable NumPy array ({str(e).split('.')[0]}): "
                             f"{path}") from None
    else:
        d = read_image(path, cv2.IMREAD_UNCHANGED)
    if d.ndim != 2:
        raise ValueError(f"depth must be a single-channel (H, W) image, got shape {d.shape}: "
                         f"{path}")
    if not (np.issubdtype(d.dtype, np.floating) or np.issubdtype(d.dtype, np.integer)):
        raise ValueError(f"depth must be numeric, got {d.dtype}: {path}")
    if scale is None and not np.issubdtype(d.dtype, np.floating):
        raise ValueError(f"depth must be float metres, got {d.dtype} "
                         f"({integer_depth_hint(d)}): {path}")
    raw = d
    d = d.astype(np.float32) * np.float32(1.0 if scale is None else scale)
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        raise ValueError(f"depth has no valid reading (all NaN, ±inf or ≤ 0): {path}")
    med = float(np.median(d[valid]))
    if not DEPTH_RANGE_M[0] <= med <= DEPTH_RANGE_M[1]:  # float millimetres read as metres
        hint = (integer_depth_hint(np.where(np.isfinite(raw), raw, 0)) if scale is None
                else "check --depth-scale")
        raise ValueError(f"depth's median reading is {med:g} m, not a camera's distance to "
                         f"a table ({DEPTH_RANGE_M[0]:g}–{DEPTH_RANGE_M[1]:g} m; {hint}): "
                         f"{path}")
    return d


MAX_DEPTH_SCALE = 1000.0  # metres per stored unit: beyond it float32 readings overflow to inf
DEPTH_RANGE_M = (0.05, 20.0)  # the median depth ``read_depth`` takes for a tabletop camera


MIN_IMAGE_SIDE = 16  # px: the smallest image side the pipeline and the labeller take


def file_problem(path) -> str | None:
    """Why ``path`` cannot be read as a file ("file not found: …", "… is a directory", "… is
    not a regular file (a FIFO, socket or device)", "… cannot be read (too many levels of
    symbolic links)"), or None when it is a regular file. Checked before opening: a FIFO
    would block the open until something writes to it."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return f"file not found: {path}"
    except OSError as e:
        return f"{path} cannot be read ({e.strerror.lower() if e.strerror else e})"
    if stat.S_ISDIR(mode):
        return f"{path} is a directory, not a file"
    if not stat.S_ISREG(mode):
        return f"{path} is not a regular file (a FIFO, socket or device)"
    return None


def folder_problem(path) -> str | None:
    """Why ``path`` cannot be read as a dataset folder ("… is a file, not a folder", "… does
    not exist"), or None when it is a folder."""
    if os.path.isdir(path):
        return None
    return (f"dataset folder {path} "
            + ("is a file, not a folder" if os.path.exists(path) else "does not exist"))


# stored units of integer depth images in use, metres per unit: what ``integer_depth_hint``
# suggests (RealSense's default unit is 1 mm; Kinect v2 and most PNG datasets store mm too)
DEPTH_UNITS = ((0.001, "millimetres"), (0.0001, "tenths of a millimetre"), (0.01, "centimetres"))


def guess_depth_unit(d: np.ndarray):
    """(metres per unit, its name, the median positive reading) for integer depth ``d``: the
    first of ``DEPTH_UNITS`` under which that median is a tabletop camera's distance
    (0.2–3 m), millimetres first; None if no unit gives that (or no reading is positive).
    ``d``: an integer array of any shape, e.g. (H, W) uint16."""
    pos = d[d > 0]
    if not pos.size:
        return None
    med = float(np.median(pos))
    for unit, name in DEPTH_UNITS:
        if 0.2 <= med * unit <= 3.0:
            return unit, name, med
    return None


def integer_depth_hint(d: np.ndarray, how: str = "give --depth-scale {unit}") -> str:
    """What to tell a user whose depth is integer (``guess_depth_unit``; ``d`` an integer
    array, e.g. (H, W) uint16); ``how`` says what to do with the unit (``{unit}``: metres per
    stored unit)."""
    g = guess_depth_unit(d)
    if g is None:
        return ("no unit among millimetres, 0.1 mm and centimetres makes its readings a "
                "tabletop distance; " + how.format(unit="METRES_PER_UNIT"))
    unit, name, med = g
    return f"median reading {med:g}: in {name} that is {med * unit:.3g} m; " + how.format(
        unit=f"{unit:g}")


def check_output(path, *, image: bool = True, flag: str | None = None) -> None:
    """A ValueError when a file cannot be written at ``path``: its folder missing or not
    writable, the path a folder, or (``image``) an extension OpenCV cannot write. ``flag``
    (e.g. ``"--records"``) starts the message. Commands check their outputs with it before
    the work, not after."""
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        why = f"output directory does not exist: {d} (for {path})"
    elif os.path.isdir(path):
        why = f"output is a directory, not {'an image ' if image else 'a '}file: {path}"
    elif not os.access(d, os.W_OK):
        why = f"output directory is not writable: {d} (for {path})"
    elif image and not cv2.haveImageWriter(path):
        why = f"could not write image {path} (unsupported extension?)"
    else:
        return
    raise ValueError(why if flag is None else f"{flag}: {why}")


def write_image(path: str | os.PathLike, img: np.ndarray) -> None:
    """Write an image atomically; raise ValueError if OpenCV cannot encode it there (nothing
    is left behind) or the path is a directory. ``img``: (H, W) or (H, W, 3|4) in OpenCV's
    BGR(A) order, of a dtype the file format takes (uint8 always)."""
    path = os.fspath(path)
    root, ext = os.path.splitext(path)
    tmp = f"{root}.tmp{ext or '.png'}"
    check_output(path)
    try:
        ok = cv2.imwrite(tmp, img)
    except cv2.error:
        ok = False
    if not ok:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise ValueError(f"could not write image {path} (unsupported extension?)")
    os.replace(tmp, path)
