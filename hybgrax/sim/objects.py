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
* a folder: every ``*.urdf``, ``*.obj``, ``*.stl``, ``*.ply``, ``*.off``, ``*.glb`` and
  ``*.gltf`` in it (the meshes that are not OBJ converted to OBJ by
  ``hybgrax.sim.mesh_formats``; glTF's +Y up turned to +Z up), and one object per subfolder
  (``folder_objects``: YCB's, ShapeNet's and similar per-object layouts); category = the file
  stem or the subfolder's name.
  Meshes are convex-decomposed once with ``p.vhacd`` into a cache (``hybgrax.cache``:
  ``HYBGRAX_CACHE`` or ``~/.cache/hybgrax``; key = file content hash, scale-independent) and loaded
  with ``mesh_scale`` (``--scale 0.001`` for meshes in millimetres) and ``mesh_mass`` kg, or
  ``mesh_density`` kg/m³ times the decomposition's volume (``ObjectSpec.density``). The
  camera sees the decomposition too (its hulls are the visual shape): V-HACD's hulls stand
  1–2.3 mm outside the mesh (measured on robosuite's six grocery meshes: bottle, bread, can,
  cereal, lemon, milk), so with the mesh itself as the visual the gripper hit geometry the
  camera never showed, and a grasp planned with a 1–2 mm clearance collided (``hybgrax eval
  sim --objects DIR``: 7 of 240 trials over 2f–4f-v1, 6 of them on the milk carton; none
  with the hulls seen, and 12 failures → 0). A real camera sees what the gripper hits. The
  body's centre of mass and frame are the decomposition's solid centroid
  (``meshes.centred_mesh``), not the file's origin, which a downloaded mesh may have at a
  corner or its base: a 4 cm cube with its origin at a corner slipped from the pipeline's 2f
  grasps 4 times in 40 (``hybgrax eval sim``), and from none once centred. V-HACD
  runs in a subprocess because pybullet 3.2.7's ``p.vhacd`` segfaults on some meshes (e.g.
  ``random_urdfs/009``); when it fails on an OBJ as its author wrote it (it cannot read
  relative ``f -3 -2 -1`` indices, and crashes on 009 as it stands), it is run once more on
  the mesh rewritten plainly (``mesh_formats.read_obj``), and when that fails too the mesh is
  used hull-consistent, with a warning naming the file.

* an MJCF file in a folder (an ``.xml`` whose root is ``<mujoco>``; other XML files are not
  object files): its colliding geoms, each as MuJoCo collides it (a primitive, or a mesh's
  convex hull), as one compound of convex parts, seen as it collides, with the model's own
  mass (``hybgrax.sim.mjcf``, read by MuJoCo: ``pip install 'hybgrax[mjcf]'``); a subfolder's
  only MJCF file is its object, as its only URDF is.

Files that cannot be loaded or are degenerate (an extent under 3 mm or over 40 cm after scaling)
raise ``ObjectLoadError``; the trial runner reports them by name and counts them, never silently.
"""

from __future__ import annotations

import glob
import re
import os
import warnings
from typing import NamedTuple

import numpy as np
from hybgrax.cache import cache_dir
from hybgrax.sim.bullet import p, pybullet_data, quiet
from hybgrax.sim.mesh_formats import MESH_FORMATS
from hybgrax.sim.meshes import (COLLISION_MARGIN, ObjectLoadError, convex_decomposition,
                                centred_mesh, hull_body, obj_vertices, solid_volume, stl_to_obj,
                                urdf_mesh)
from hybgrax.sim.mjcf import MJCF_FILE_TYPES, is_mjcf, mjcf_obj

__all__ = ["ObjectSpec", "ObjectLoadError", "SettleError", "split_of", "random_objects",
           "named_objects",
           "folder_objects", "object_set", "load_object", "size_category", "NAMED_OBJECTS",
           "OBJECT_SETS", "stl_to_obj", "write_box_urdf", "mesh_extent", "object_file",
           "KNOWN_MESHES"]

DATA = pybullet_data.getDataPath()
MIN_EXTENT, MAX_EXTENT = 0.003, 0.40  # m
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


class SettleError(ObjectLoadError):
    """A scene whose objects did not come to rest on the table (pushed off, fell through)."""


class ObjectSpec(NamedTuple):
    """One object. kind: "urdf", "hull" (random_urdfs), "mesh" or "mjcf"; scale: global
    (URDF, MJCF) or mesh scale; mass: kg for meshes (URDF and MJCF models keep their own);
    category: "" means decided after loading (random set);
    density: kg/m³ for meshes, in place of ``mass`` when > 0 (the mass is then the density
    times the volume of the mesh's convex decomposition at ``scale``, ``meshes.solid_volume``:
    an object set of mixed sizes does not weigh 0.1 kg throughout). That volume is a solid's:
    V-HACD's hulls fill what they do not follow, so a thin-walled object weighs as if filled
    (ManiSkill's 33 cm Replica bowl: 4.7 l, 2.3 kg at 500 kg/m³), and an open scan with holes
    can weigh less than it should."""

    name: str
    path: str
    kind: str = "urdf"
    scale: float = 1.0
    mass: float = 0.1
    category: str = ""
    density: float = 0.0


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


MESH_FILE_TYPES = (".obj",) + MESH_FORMATS  # OBJ, and what mesh_formats converts to OBJ
MODEL_FILE_TYPES = (".urdf",) + MJCF_FILE_TYPES  # files that say their own mass and meshes
OBJECT_FILE_TYPES = MODEL_FILE_TYPES + MESH_FILE_TYPES  # what an object set's files may be


# the mesh a per-object folder of a public object set means, by its path inside the folder
# (YCB's 16k-point scan, ShapeNetCore v2, ShapeNetCore v1, a textured scan), first match wins
KNOWN_MESHES = ("google_16k/textured.obj", "models/model_normalized.obj", "model.obj",
                "textured.obj")


def _is_object_file(path: str) -> bool:
    """By extension; an ``.xml`` only when it is MJCF (its root is ``<mujoco>``)."""
    ext = os.path.splitext(path)[1].lower()
    return ext in OBJECT_FILE_TYPES and (ext not in MJCF_FILE_TYPES or is_mjcf(path))


def _object_files(folder: str) -> list[str]:
    """Every object file under ``folder`` (any depth, hidden entries skipped), sorted."""
    out = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        out += [os.path.join(root, f) for f in sorted(files) if not f.startswith(".")
                and _is_object_file(os.path.join(root, f))]
    return out


def object_file(folder: str) -> str | None:
    """The one object a per-object folder holds (at any depth): its only model file (URDF or
    MJCF, which name their own meshes); else its only mesh; else the first of
    ``KNOWN_MESHES`` it has. None when that does not decide."""
    files = _object_files(folder)
    models = [f for f in files if os.path.splitext(f)[1].lower() in MODEL_FILE_TYPES]
    if models:
        return models[0] if len(models) == 1 else None
    if len(files) == 1:
        return files[0]
    rel = {os.path.relpath(f, folder).replace(os.sep, "/"): f for f in files}
    for known in KNOWN_MESHES:
        hits = [f for r, f in rel.items() if r == known or r.endswith("/" + known)]
        if len(hits) == 1:
            return hits[0]
    return None


_FILE_ATTR = re.compile(r"""\b(?:filename|file|meshdir|assetdir)\s*=\s*["']([^"']+)["']""")
_DIR_ATTR = re.compile(r"""\b(?:meshdir|assetdir)\s*=\s*["']([^"']+)["']""")


def _referenced(model: str) -> set[str]:
    """The real paths of the files a URDF or MJCF file names (``filename=``, ``file=``, and
    those of the files it includes, as MuJoCo reads them: relative to the model's folder or
    its ``meshdir`` / ``assetdir``): its meshes, which are parts of it, not objects."""
    here = os.path.dirname(os.path.abspath(model))
    texts, seen, todo = [], {os.path.realpath(model)}, [model]
    while todo and len(seen) < 256:
        try:
            with open(todo.pop(), errors="replace") as fh:
                texts.append(fh.read())
        except OSError:
            continue
        for m in _FILE_ATTR.finditer(texts[-1]):
            f = os.path.realpath(os.path.join(here, m.group(1)))
            if f.lower().endswith(".xml") and f not in seen and os.path.isfile(f):
                seen.add(f)
                todo.append(f)  # an <include>: its files are named from the model's folder
    text = "\n".join(texts)
    dirs = [here] + [os.path.join(here, m.group(1)) for m in _DIR_ATTR.finditer(text)]
    named = {os.path.realpath(os.path.join(d, m.group(1)))
             for m in _FILE_ATTR.finditer(text) for d in dirs if "://" not in m.group(1)}
    return (seen | named) - {os.path.realpath(model)}


def folder_objects(folder: str, *, mesh_scale: float = 1.0, mesh_mass: float = 0.1,
                   mesh_density: float = 0.0) -> list[ObjectSpec]:
    """Every URDF / MJCF / OBJ / STL / PLY / OFF / glTF file directly in ``folder``, then one
    object per subfolder that holds object files at any depth (``object_file``: the layout of
    YCB, ShapeNet and most downloaded object sets,
    ``ycb/002_master_chef_can/google_16k/textured.obj``), named after the subfolder; sorted by
    name. The meshes a URDF or MJCF file here names (``_referenced``) are parts of it, not
    objects, and so is a subfolder it draws meshes from (robosuite's ``meshes/``). A
    subfolder whose object is not decided (several model files, or several meshes and none of
    ``KNOWN_MESHES``) is kept as an object whose loading fails with a message listing its
    files, so that a run reports it by name."""
    if not os.path.isdir(folder):
        raise ValueError(f"object folder not found: {folder}")
    if not mesh_scale > 0 or not mesh_mass > 0 or not mesh_density >= 0:
        raise ValueError(f"scale and mass must be positive and density not negative, got "
                         f"{mesh_scale}, {mesh_mass}, {mesh_density}")
    out = []
    cache = os.path.realpath(os.path.dirname(cache_dir("vhacd")))  # hybgrax's own cache
    entries = sorted(glob.glob(os.path.join(folder, "*")))
    used = set().union(*(_referenced(f) for f in entries if os.path.isfile(f) and
                         os.path.splitext(f)[1].lower() in MODEL_FILE_TYPES))
    for path in entries:
        ext = os.path.splitext(path)[1].lower()
        stem = os.path.splitext(os.path.basename(path))[0]
        if os.path.realpath(path) in used:
            continue  # a model file's mesh: a part of that object
        if os.path.isdir(path):
            inside = _object_files(path)
            if (os.path.realpath(path) == cache or not inside
                    or any(os.path.realpath(f) in used for f in inside)):
                continue  # hybgrax's cache, nothing, or the models' mesh folder
            stem, path = os.path.basename(path), object_file(path) or path
            # an undecided folder stays a folder: a mesh object that ``load_object`` refuses
            ext = os.path.splitext(path)[1].lower() if os.path.isfile(path) else ".obj"
        elif not _is_object_file(path):
            continue  # an .xml that is not MJCF
        if ext == ".urdf":
            out.append(ObjectSpec(name=stem, path=path, category=stem))
        elif ext in MJCF_FILE_TYPES:
            out.append(ObjectSpec(name=stem, path=path, kind="mjcf", category=stem))
        elif ext in MESH_FILE_TYPES:
            out.append(ObjectSpec(name=stem, path=path, kind="mesh", scale=mesh_scale,
                                  mass=mesh_mass, category=stem, density=mesh_density))
    if not out:
        raise ValueError(f"no {', '.join(OBJECT_FILE_TYPES)} files in {folder} or its "
                         f"subfolders")
    return out


def object_set(name_or_dir: str, **folder_kwargs) -> list[ObjectSpec]:
    """``random-test`` (etc.), ``named``, one named object, one random object (``random_019``), a
    URDF/mesh file, or a folder. A household set may name families or categories after a
    colon: ``household-dev:frame`` (the frame category), ``household-test:mug,bowl``."""
    m = re.fullmatch(r"random_(\d{3})", name_or_dir)
    if m:
        return [o for o in random_objects() if o.name == name_or_dir]
    if name_or_dir == "random" or name_or_dir.startswith("random-"):
        split = {"random": None}.get(name_or_dir, name_or_dir.removeprefix("random-"))
        if split not in (None, "train", "val", "test"):
            raise ValueError(f"unknown object set {name_or_dir!r}: the random sets are random, "
                             f"random-train, random-val and random-test")
        return random_objects(split)
    if name_or_dir.startswith("random_"):
        raise ValueError(f"unknown random object {name_or_dir!r}: random objects are "
                         f"random_000 … random_999 (pybullet_data/random_urdfs/NNN)")
    if name_or_dir == "named":
        return named_objects()
    base, colon, kinds = name_or_dir.partition(":")
    if base in ("household", "household-dev", "household-test"):
        from hybgrax.sim.household import FAMILIES, household_objects
        split = {"household": None}.get(base, base.removeprefix("household-"))
        if not colon:
            return household_objects(split)
        picked = [k.strip() for k in kinds.split(",") if k.strip()]
        known = set(FAMILIES) | set(FAMILIES.values())
        if not picked or not set(picked) <= known:
            raise ValueError(f"{name_or_dir!r}: after ':' give household families or categories "
                             f"(comma-separated), of {', '.join(sorted(known))}")
        return household_objects(split, families=[f for f, c in FAMILIES.items()
                                                  if f in picked or c in picked])
    if name_or_dir in NAMED_OBJECTS:
        return named_objects([name_or_dir])
    if os.path.isdir(name_or_dir):
        return folder_objects(name_or_dir, **folder_kwargs)
    if os.path.isfile(name_or_dir):
        if not _is_object_file(name_or_dir):
            raise ValueError(f"{name_or_dir}: not an object file (objects are "
                             f"{', '.join(OBJECT_FILE_TYPES)} files, an .xml being MJCF, or "
                             f"a folder of them)")
        folder = os.path.dirname(os.path.abspath(name_or_dir))
        return [o for o in folder_objects(folder, **folder_kwargs)
                if os.path.abspath(o.path) == os.path.abspath(name_or_dir)]
    raise ValueError(f"unknown object set {name_or_dir!r}: not one of {', '.join(OBJECT_SETS)}, "
                     f"a named object ({', '.join(NAMED_OBJECTS)}), a file or a folder")


def size_category(extent_xy: float) -> str:
    """Size class of an object's horizontal extent in metres: ``random-small`` below 4 cm,
    ``random-medium`` below 7 cm, else ``random-large``."""
    return ("random-small" if extent_xy < 0.04 else
            "random-medium" if extent_xy < 0.07 else "random-large")


# ----------------------------------------------------------------------------- meshes

def load_object(obj: ObjectSpec, client: int, position=(0, 0, 0.1), orientation=(0, 0, 0, 1)
                ) -> int:
    """Load ``obj`` into ``client``; return its body id. Raises ObjectLoadError naming the file.
    pybullet's own messages about the file go to stderr (``bullet.quiet``)."""
    with quiet():
        return _load_object(obj, client, position, orientation)


def _load_object(obj, client, position, orientation):
    if os.path.isdir(obj.path):  # a per-object folder that ``object_file`` could not decide
        files = [os.path.relpath(f, obj.path) for f in _object_files(obj.path)]
        shown = ", ".join(files[:6]) + (f", … ({len(files)} files)" if len(files) > 6 else "")
        raise ObjectLoadError(f"{obj.path}: holds several object files ({shown}) and none "
                              f"of {', '.join(KNOWN_MESHES)}; keep one, or name the file")
    if not os.path.isfile(obj.path):
        raise ObjectLoadError(f"{obj.path}: file not found")
    try:
        if obj.kind == "urdf":
            body = p.loadURDF(obj.path, position, orientation, globalScaling=obj.scale,
                              physicsClientId=client)
        elif obj.kind == "hull":
            mesh, scale, mass, rgba = urdf_mesh(obj.path)
            body = hull_body(mesh, np.asarray(scale) * obj.scale, mass, rgba, client, position,
                              orientation)
        else:
            if obj.kind == "mjcf":  # its geoms as MuJoCo collides them; its own mass and COM
                col, mass = mjcf_obj(obj.path, cache_dir("mjcf"))
                if not mass > 0:
                    raise ObjectLoadError(f"{obj.path}: the model has no mass (its geoms' "
                                          f"density and mass are 0)")
                mass *= obj.scale ** 3
            else:
                visual, col = convex_decomposition(obj.path, client)
                if col is None:  # V-HACD failed: hull-consistent
                    warnings.warn(f"{obj.path}: V-HACD failed; using the mesh's convex hull",
                                  stacklevel=2)
                    return _check_size(obj, client, hull_body(
                        visual, [obj.scale] * 3, _mass(obj, visual, hull=True),
                        [0.2, 0.5, 0.8, 1], client, position, orientation))
                mass = _mass(obj, col)
                col = centred_mesh(col)  # the centre of mass in the middle, not at file's 0
            s = [obj.scale] * 3  # seen as it collides: the decomposition is also the visual
            cs = p.createCollisionShape(p.GEOM_MESH, fileName=col, meshScale=s,
                                        physicsClientId=client)
            vs = p.createVisualShape(p.GEOM_MESH, fileName=col, meshScale=s,
                                     rgbaColor=[0.2, 0.5, 0.8, 1], physicsClientId=client)
            if cs < 0:
                raise ObjectLoadError(f"{obj.path}: pybullet could not make a collision shape")
            body = p.createMultiBody(mass, cs, vs, position, orientation,
                                     physicsClientId=client)
    except p.error as e:
        raise ObjectLoadError(f"{obj.path}: pybullet cannot load it ({e})") from None
    if body < 0:
        raise ObjectLoadError(f"{obj.path}: pybullet cannot load it")
    return _check_size(obj, client, body)


def _mass(obj: ObjectSpec, mesh: str, hull: bool = False) -> float:
    """``obj.mass``, or its density times the volume of ``mesh`` (the decomposition's parts;
    ``hull``: the whole mesh's convex hull) at ``obj.scale``."""
    if obj.density <= 0:
        return obj.mass
    vol = solid_volume(mesh, parts=not hull) * obj.scale ** 3
    if not vol > 0:
        raise ObjectLoadError(f"{obj.path}: its mesh spans no volume, so --density gives no "
                              f"mass; give --mass")
    return float(obj.density * vol)


def _check_size(obj: ObjectSpec, client: int, body: int) -> int:
    # Bullet's default convex margin (4 cm for shapes made from vertices) inflates the collision
    # geometry far beyond what the camera sees; keep it at 1 mm.
    p.changeDynamics(body, -1, collisionMargin=COLLISION_MARGIN, physicsClientId=client)
    # the size in the body's own frame: at the pose it is dropped in, the bounding box of a
    # 30 cm object turned 45° is 42 cm, and it would be refused for some seeds and not others
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    p.resetBasePositionAndOrientation(body, pos, (0, 0, 0, 1), physicsClientId=client)
    lo, hi = (np.asarray(v) for v in p.getAABB(body, -1, physicsClientId=client))
    p.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=client)
    ext = hi - lo
    if not np.all(np.isfinite(ext)) or ext.min() < MIN_EXTENT or ext.max() > MAX_EXTENT:
        p.removeBody(body, physicsClientId=client)
        raise ObjectLoadError(f"{obj.path}: degenerate size {np.round(ext, 4).tolist()} m in "
                              f"its own frame (allowed {MIN_EXTENT}–{MAX_EXTENT} m per axis)"
                              + _unit_hint(obj, float(ext.max())))
    return body


# the units a mesh file too large at its scale is most likely in (metres per file unit)
MESH_UNITS = ((0.001, "millimetres"), (0.01, "centimetres"), (0.0254, "inches"))


def _unit_hint(obj: ObjectSpec, longest: float) -> str:
    """"; in millimetres … give --scale S" for a mesh whose longest side is over
    ``MAX_EXTENT``: the first of ``MESH_UNITS`` that makes it 1–40 cm; "" otherwise."""
    if obj.kind != "mesh" or not np.isfinite(longest) or longest <= MAX_EXTENT:
        return ""
    for unit, name in MESH_UNITS:
        if 0.01 <= longest * unit <= MAX_EXTENT:
            return (f"; if the file is in {name} ({100 * longest * unit:.3g} cm), give --scale "
                    f"{obj.scale * unit:g}")
    return ""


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


def mesh_extent(obj: ObjectSpec) -> float:
    """Longest side (m) of a ``"hull"`` object's mesh at its URDF's scale, before
    ``obj.scale``: the size that ``obj.scale`` multiplies."""
    if obj.kind != "hull":
        raise ValueError(f"{obj.name}: mesh_extent needs a hull object, not kind {obj.kind!r}")
    mesh, scale, _, _ = urdf_mesh(obj.path)
    return float(np.ptp(obj_vertices(mesh) * np.asarray(scale), axis=0).max())
