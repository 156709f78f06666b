"""Object sets for the trials: ``pybullet_data`` random and named objects, user folders.

* ``random-train`` / ``random-val`` / ``random-test`` / ``random``:
  ``pybullet_data/random_urdfs/NNN``
  (NNN = 000..999) at half their URDF scale (``RANDOM_SCALE``: 3–9 cm instead of 6–18 cm, the
  size of tabletop objects and within the grippers' 9.8 cm opening), split by object id with
  ``split_of`` (the ONE rule; the Data issue reuses it):
  ``id % 10`` in 0..7 → train, 8 → val, 9 → test (800 / 100 / 100 objects). Category: a size
  class from the object's largest extent in the rendered image after settling,
  ``random-small`` (< 4 cm), ``random-medium`` (4–7 cm), ``random-large`` (≥ 7 cm). pybullet
  collides an URDF's ``.obj`` mesh as its convex hull while the camera would see the concave
  visual mesh, so the 2D mask would miss the hull's filled concavities and planned grasps would
  collide with invisible geometry; these objects are therefore loaded *hull-consistent* (kind
  ``"hull"``): collision and visual are both the convex hull of the mesh (scipy), at the URDF's
  scale and colour.
* ``named``: the tabletop objects that ship with ``pybullet_data`` (``NAMED_OBJECTS``); each is its
  own category. ``teddy_vhacd`` is loaded at half size (full size is 25 cm, wider than any
  gripper opens) and ``mug`` at 0.8 (its body is 10 cm wide).
* ``household-dev`` / ``household-test`` / ``household``: full-size kitchen and workshop shapes
  built from primitives (``hybgrax.sim.household``); category = ``household-<family kind>``.
* a folder: every ``*.urdf``, ``*.obj`` and ``*.stl`` in it (not recursive), category = file stem.
  Meshes are convex-decomposed once with ``p.vhacd`` into a cache (``HYBGRAX_CACHE`` or
  ``~/.cache/hybgrax``; key = file content hash, scale-independent) and loaded with
  ``mesh_scale`` (``--scale 0.001`` for meshes in millimetres) and ``mesh_mass`` kg. V-HACD runs
  in a subprocess because pybullet 3.2.7's ``p.vhacd`` segfaults on some meshes (e.g.
  ``random_urdfs/009``); when it fails the mesh is used hull-consistent, with a warning naming
  the file.

Files that cannot be loaded or are degenerate (an extent under 3 mm or over 40 cm after scaling)
raise ``ObjectLoadError``; the trial runner reports them by name and counts them, never silently.
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
import struct as _struct
import subprocess
import sys
import warnings
from typing import NamedTuple

import numpy as np
from hybgrax.sim.bullet import p, pybullet_data, quiet

__all__ = ["ObjectSpec", "ObjectLoadError", "SettleError", "split_of", "random_objects",
           "named_objects",
           "folder_objects", "object_set", "load_object", "size_category", "NAMED_OBJECTS",
           "OBJECT_SETS", "stl_to_obj", "write_box_urdf"]

DATA = pybullet_data.getDataPath()
MIN_EXTENT, MAX_EXTENT = 0.003, 0.40  # m
COLLISION_MARGIN = 0.001  # m
VHACD_TIMEOUT = 120  # s; past it the mesh's convex hull is used (with a warning)
RANDOM_SCALE = 0.5  # random_urdfs are 6–18 cm at their own scale; halved: 3–9 cm

# name -> (path relative to pybullet_data, scale)
NAMED_OBJECTS = {
    "duck_vhacd": ("duck_vhacd.urdf", 1.0),
    "teddy_vhacd": ("teddy_vhacd.urdf", 0.5),
    "mug": ("objects/mug.urdf", 0.8),
    "lego": ("lego/lego.urdf", 1.0),
    "jenga": ("jenga/jenga.urdf", 1.0),
    "cube_small": ("cube_small.urdf", 1.0),
    "sphere_small": ("sphere_small.urdf", 1.0),
    "block": ("block.urdf", 1.0),
    "domino": ("domino/domino.urdf", 1.0),
}
OBJECT_SETS = ("random-train", "random-val", "random-test", "random", "named", "household-dev",
               "household-test", "household")


class ObjectLoadError(ValueError):
    """An object file that cannot be used; the message names the file. ``object_name`` is set
    by ``Scene.setup`` to the ObjectSpec's name."""

    object_name: str | None = None


class SettleError(ObjectLoadError):
    """A scene whose objects did not come to rest on the table (pushed off, fell through)."""


class ObjectSpec(NamedTuple):
    """One object. kind: "urdf" or "mesh"; scale: global (URDF) or mesh scale; mass: kg for
    meshes (URDFs keep their own); category: "" means decided after loading (random set)."""

    name: str
    path: str
    kind: str = "urdf"
    scale: float = 1.0
    mass: float = 0.1
    category: str = ""


def split_of(object_id: int) -> str:
    """The split of a ``random_urdfs`` object id: ``id % 10`` 0..7 train, 8 val, 9 test."""
    object_id = int(object_id)
    if object_id < 0:
        raise ValueError(f"object id must be non-negative, got {object_id}")
    r = object_id % 10
    return "train" if r < 8 else ("val" if r == 8 else "test")


def random_objects(split: str | None = None) -> list[ObjectSpec]:
    """The ``random_urdfs`` objects of one split (``train``/``val``/``test``) or all (None)."""
    if split not in (None, "train", "val", "test"):
        raise ValueError(f"split must be train, val, test or None, got {split!r}")
    out = []
    for i in range(1000):
        if split is None or split_of(i) == split:
            path = os.path.join(DATA, "random_urdfs", f"{i:03d}", f"{i:03d}.urdf")
            out.append(ObjectSpec(name=f"random_{i:03d}", path=path, kind="hull",
                                  scale=RANDOM_SCALE))
    return out


def named_objects(names=None) -> list[ObjectSpec]:
    """The named tabletop objects (all, or the given names)."""
    names = list(NAMED_OBJECTS) if names is None else list(names)
    out = []
    for n in names:
        if n not in NAMED_OBJECTS:
            raise ValueError(f"unknown named object {n!r}; known: {', '.join(NAMED_OBJECTS)}")
        rel, scale = NAMED_OBJECTS[n]
        out.append(ObjectSpec(name=n, path=os.path.join(DATA, rel), scale=scale, category=n))
    return out


def folder_objects(folder: str, *, mesh_scale: float = 1.0, mesh_mass: float = 0.1
                   ) -> list[ObjectSpec]:
    """Every URDF / OBJ / STL file directly in ``folder`` (sorted by name)."""
    if not os.path.isdir(folder):
        raise ValueError(f"object folder not found: {folder}")
    if not mesh_scale > 0 or not mesh_mass > 0:
        raise ValueError(f"scale and mass must be positive, got {mesh_scale}, {mesh_mass}")
    out = []
    for path in sorted(glob.glob(os.path.join(folder, "*"))):
        ext = os.path.splitext(path)[1].lower()
        stem = os.path.splitext(os.path.basename(path))[0]
        if ext == ".urdf":
            out.append(ObjectSpec(name=stem, path=path, category=stem))
        elif ext in (".obj", ".stl"):
            out.append(ObjectSpec(name=stem, path=path, kind="mesh", scale=mesh_scale,
                                  mass=mesh_mass, category=stem))
    if not out:
        raise ValueError(f"no .urdf, .obj or .stl files in {folder}")
    return out


def object_set(name_or_dir: str, **folder_kwargs) -> list[ObjectSpec]:
    """``random-test`` (etc.), ``named``, one named object, one random object (``random_019``), a
    URDF/mesh file, or a folder."""
    m = re.fullmatch(r"random_(\d{3})", name_or_dir)
    if m:
        return [o for o in random_objects() if o.name == name_or_dir]
    if name_or_dir.startswith("random"):
        split = {"random": None}.get(name_or_dir, name_or_dir.removeprefix("random-"))
        return random_objects(split)
    if name_or_dir == "named":
        return named_objects()
    if name_or_dir in ("household", "household-dev", "household-test"):
        from hybgrax.sim.household import household_objects
        return household_objects({"household": None}.get(name_or_dir,
                                                         name_or_dir.removeprefix("household-")))
    if name_or_dir in NAMED_OBJECTS:
        return named_objects([name_or_dir])
    if os.path.isdir(name_or_dir):
        return folder_objects(name_or_dir, **folder_kwargs)
    if os.path.isfile(name_or_dir):
        folder = os.path.dirname(os.path.abspath(name_or_dir))
        return [o for o in folder_objects(folder, **folder_kwargs)
                if os.path.abspath(o.path) == os.path.abspath(name_or_dir)]
    raise ValueError(f"unknown object set {name_or_dir!r}: not one of {', '.join(OBJECT_SETS)}, "
                     f"a named object ({', '.join(NAMED_OBJECTS)}), a file or a folder")


def size_category(extent_xy: float) -> str:
    return ("random-small" if extent_xy < 0.04 else
            "random-medium" if extent_xy < 0.07 else "random-large")


# ----------------------------------------------------------------------------- meshes

def stl_to_obj(stl_path: str, obj_path: str) -> None:
    """Convert a binary or ASCII STL to a (vertex-duplicating) OBJ. Raises ObjectLoadError."""
    with open(stl_path, "rb") as fh:
        data = fh.read()
    tris = None
    if len(data) >= 84:
        n = _struct.unpack("<I", data[80:84])[0]
        if 84 + 50 * n == len(data) and n > 0:
            rec = np.frombuffer(data[84:], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                                           ("a", "<u2")]), count=n)
            tris = rec["v"].astype(np.float64)
    if tris is None:
        text = data.decode("ascii", errors="replace")
        verts = [line.split()[1:4] for line in text.splitlines()
                 if line.strip().startswith("vertex")]
        try:
            v = np.asarray(verts, np.float64)
        except ValueError:
            v = np.zeros((0, 3))
        if v.ndim != 2 or v.shape[0] < 3 or v.shape[0] % 3:
            raise ObjectLoadError(f"{stl_path}: not a readable STL file")
        tris = v.reshape(-1, 3, 3)
    if not np.all(np.isfinite(tris)):
        raise ObjectLoadError(f"{stl_path}: STL has non-finite vertices")
    lines = [f"v {x:.7g} {y:.7g} {z:.7g}" for x, y, z in tris.reshape(-1, 3)]
    lines += [f"f {3 * i + 1} {3 * i + 2} {3 * i + 3}" for i in range(tris.shape[0])]
    tmp = obj_path + ".tmp"
    with open(tmp, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    os.replace(tmp, obj_path)


def _cache_dir() -> str:
    d = os.environ.get("HYBGRAX_CACHE") or os.path.join(os.path.expanduser("~"), ".cache",
                                                        "hybgrax")
    d = os.path.join(d, "vhacd")
    os.makedirs(d, exist_ok=True)
    return d


def _obj_has_faces(path: str) -> bool:
    try:
        with open(path, "rb") as fh:
            return any(line.startswith(b"f ") for line in fh)
    except OSError:
        return False


def convex_decomposition(mesh_path: str, client: int) -> tuple[str, str]:
    """(visual OBJ, convex-decomposed collision OBJ), cached by file content."""
    with open(mesh_path, "rb") as fh:
        digest = hashlib.sha1(fh.read()).hexdigest()[:16]
    d = _cache_dir()
    visual = mesh_path
    if mesh_path.lower().endswith(".stl"):
        visual = os.path.join(d, f"{digest}_mesh.obj")
        if not os.path.exists(visual):
            stl_to_obj(mesh_path, visual)
    if not _obj_has_faces(visual):
        raise ObjectLoadError(f"{mesh_path}: mesh has no faces")
    _check_solid(mesh_path, _obj_vertices(visual))  # before V-HACD, which can take minutes
    out = os.path.join(d, f"{digest}_vhacd.obj")
    failed = out + ".failed"
    if os.path.exists(failed):
        return visual, None
    if not os.path.exists(out):
        tmp = os.path.join(d, f"{digest}_{os.getpid()}_tmp.obj")
        log = os.path.join(d, f"{digest}_{os.getpid()}.log")
        code = ("import sys, pybullet as p; p.connect(p.DIRECT); "
                "p.vhacd(sys.argv[1], sys.argv[2], sys.argv[3], resolution=100000)")
        try:
            subprocess.run([sys.executable, "-c", code, visual, tmp, log], timeout=VHACD_TIMEOUT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            warnings.warn(f"{mesh_path}: V-HACD took over {VHACD_TIMEOUT} s", stacklevel=2)
        for f in (log,):
            if os.path.exists(f):
                os.unlink(f)
        if not _obj_has_faces(tmp):
            if os.path.exists(tmp):
                os.unlink(tmp)
            open(failed, "w").close()
            return visual, None
        os.replace(tmp, out)
    return visual, out


def _obj_vertices(path: str) -> np.ndarray:
    """(V, 3) float64 vertices of an OBJ file."""
    verts = []
    with open(path, "rb") as fh:
        for line in fh:
            if line.startswith(b"v "):
                verts.append(line.split()[1:4])
    try:
        return np.asarray(verts, np.float64).reshape(-1, 3)
    except ValueError:
        raise ObjectLoadError(f"{path}: unreadable vertices") from None


def _check_solid(path: str, v: np.ndarray) -> None:
    """Raise ObjectLoadError unless the vertices ``v`` (V, 3) span a volume: at least 4 finite
    vertices, not all on a plane or a line (the smallest principal extent at least 1e-4 of the
    largest)."""
    v = v[np.all(np.isfinite(v), axis=1)]
    if v.shape[0] < 4:
        raise ObjectLoadError(f"{path}: mesh has fewer than 4 usable vertices")
    sv = np.linalg.svd(v - v.mean(0), compute_uv=False)
    if not sv[0] > 0 or sv[-1] < 1e-4 * sv[0]:
        raise ObjectLoadError(f"{path}: degenerate (flat) mesh: its vertices span no volume")


def _hull_body(mesh_path: str, scale, mass: float, rgba, client: int, position,
               orientation) -> int:
    """A body whose collision and visual shapes are both the convex hull of a mesh."""
    from scipy.spatial import ConvexHull, QhullError

    v = _obj_vertices(mesh_path) * np.asarray(scale, np.float64)
    if v.shape[0] < 4 or not np.all(np.isfinite(v)):
        raise ObjectLoadError(f"{mesh_path}: mesh has fewer than 4 usable vertices")
    try:
        hull = ConvexHull(v)
    except QhullError:
        raise ObjectLoadError(f"{mesh_path}: degenerate (flat) mesh") from None
    hv = v[hull.vertices]
    remap = {int(k): i for i, k in enumerate(hull.vertices)}
    faces = []
    centre = hv.mean(0)
    for tri, eq in zip(hull.simplices, hull.equations):  # orient outwards
        a, b, c = (remap[int(k)] for k in tri)
        n = np.cross(hv[b] - hv[a], hv[c] - hv[a])
        faces += [a, b, c] if np.dot(n, eq[:3]) > 0 else [a, c, b]
    com = centre
    cs = p.createCollisionShape(p.GEOM_MESH, vertices=(hv - com).tolist(),
                                physicsClientId=client)
    vs = p.createVisualShape(p.GEOM_MESH, vertices=(hv - com).tolist(), indices=faces,
                             rgbaColor=list(rgba), physicsClientId=client)
    return p.createMultiBody(mass, cs, vs, position, orientation, physicsClientId=client)


def _urdf_mesh(path: str):
    """(mesh path, scale (3,), mass, rgba) of a single-mesh URDF such as random_urdfs/NNN."""
    text = open(path).read()
    m = re.search(r'<collision>.*?<mesh\s+filename="([^"]+)"(?:\s+scale="([^"]+)")?', text, re.S)
    if m is None:
        raise ObjectLoadError(f"{path}: no collision mesh in the URDF")
    mesh = os.path.join(os.path.dirname(path), m.group(1))
    scale = [float(v) for v in m.group(2).split()] if m.group(2) else [1.0] * 3
    mm = re.search(r'<mass\s+value="([^"]+)"', text)
    cc = re.search(r'<color\s+rgba="([^"]+)"', text)
    rgba = [float(v) for v in cc.group(1).split()] if cc else [0.6, 0.6, 0.6, 1]
    return mesh, scale, float(mm.group(1)) if mm else 0.1, rgba


def load_object(obj: ObjectSpec, client: int, position=(0, 0, 0.1), orientation=(0, 0, 0, 1)
                ) -> int:
    """Load ``obj`` into ``client``; return its body id. Raises ObjectLoadError naming the file.
    pybullet's own messages about the file go to stderr (``bullet.quiet``)."""
    with quiet():
        return _load_object(obj, client, position, orientation)


def _load_object(obj, client, position, orientation):
    if not os.path.isfile(obj.path):
        raise ObjectLoadError(f"{obj.path}: file not found")
    try:
        if obj.kind == "urdf":
            body = p.loadURDF(obj.path, position, orientation, globalScaling=obj.scale,
                              physicsClientId=client)
        elif obj.kind == "hull":
            mesh, scale, mass, rgba = _urdf_mesh(obj.path)
            body = _hull_body(mesh, np.asarray(scale) * obj.scale, mass, rgba, client, position,
                              orientation)
        else:
            visual, col = convex_decomposition(obj.path, client)
            if col is None:  # V-HACD failed: hull-consistent
                warnings.warn(f"{obj.path}: V-HACD failed; using the mesh's convex hull",
                              stacklevel=2)
                return _check_size(obj, client, _hull_body(
                    visual, [obj.scale] * 3, obj.mass, [0.2, 0.5, 0.8, 1], client, position,
                    orientation))
            s = [obj.scale] * 3
            cs = p.createCollisionShape(p.GEOM_MESH, fileName=col, meshScale=s,
                                        physicsClientId=client)
            vs = p.createVisualShape(p.GEOM_MESH, fileName=visual, meshScale=s,
                                     rgbaColor=[0.2, 0.5, 0.8, 1], physicsClientId=client)
            if cs < 0:
                raise ObjectLoadError(f"{obj.path}: pybullet could not make a collision shape")
            body = p.createMultiBody(obj.mass, cs, vs, position, orientation,
                                     physicsClientId=client)
    except p.error as e:
        raise ObjectLoadError(f"{obj.path}: pybullet cannot load it ({e})") from None
    if body < 0:
        raise ObjectLoadError(f"{obj.path}: pybullet cannot load it")
    return _check_size(obj, client, body)


def _check_size(obj: ObjectSpec, client: int, body: int) -> int:
    # Bullet's default convex margin (4 cm for shapes made from vertices) inflates the collision
    # geometry far beyond what the camera sees; keep it at 1 mm.
    p.changeDynamics(body, -1, collisionMargin=COLLISION_MARGIN, physicsClientId=client)
    lo, hi = (np.asarray(v) for v in p.getAABB(body, -1, physicsClientId=client))
    ext = hi - lo
    if not np.all(np.isfinite(ext)) or ext.min() < MIN_EXTENT or ext.max() > MAX_EXTENT:
        p.removeBody(body, physicsClientId=client)
        raise ObjectLoadError(f"{obj.path}: degenerate size {np.round(ext, 4).tolist()} m "
                              f"(allowed {MIN_EXTENT}–{MAX_EXTENT} m per axis)")
    return body


def write_box_urdf(path: str, size, mass: float = 0.1, friction: float = 1.0) -> str:
    """Write a box URDF (size (sx, sy, sz) m, mass kg) to ``path``; for tests and calibration."""
    sx, sy, sz = (float(v) for v in size)
    ixx, iyy, izz = (mass * (a * a + b * b) / 12 for a, b in ((sy, sz), (sx, sz), (sx, sy)))
    geo = f'<geometry><box size="{sx} {sy} {sz}"/></geometry>'
    text = (f'<?xml version="1.0"?><robot name="box"><link name="box">'
            f'<contact><lateral_friction value="{friction}"/></contact>'
            f'<inertial><mass value="{mass}"/><inertia ixx="{ixx:.6g}" iyy="{iyy:.6g}" '
            f'izz="{izz:.6g}" ixy="0" ixz="0" iyz="0"/></inertial>'
            f'<visual>{geo}<material name="m"><color rgba="0.2 0.6 0.3 1"/></material></visual>'
            f'<collision>{geo}</collision></link></robot>\n')
    with open(path, "w") as fh:
        fh.write(text)
    return path
