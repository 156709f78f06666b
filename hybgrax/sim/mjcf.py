"""MJCF (MuJoCo XML) objects. Each colliding geom of a model becomes one convex part, the
shape MuJoCo itself collides: a box, sphere, capsule, cylinder or ellipsoid, or a mesh's
convex hull. The parts are written as one OBJ, one ``o`` group per part, and pybullet
loads that as a compound of convex hulls.

Much of what manipulation research grasps is written in MJCF, and not only as single meshes:
robosuite's nut-assembly nuts are rings of boxes with a handle, and Meta-World's, dm_control's
and MuJoCo Menagerie's objects are bodies of several geoms with default classes.

* **Reading.** MuJoCo reads the file (``mujoco.MjSpec``, an optional dependency: ``pip
  install 'hybgrax[mjcf]'``). So default classes, ``<include>``, frames, the compiler's angle
  unit and ``meshdir``, ``fromto`` and mesh scaling mean what they mean in MuJoCo, and no
  second reading of the format can drift from the first. The geoms are placed at the
  model's reference pose (``qpos0``).
* **Textures and materials.** They are dropped before compiling. A model copied without its
  ``../textures`` folder still loads, and nothing here renders them.
* **What is refused.** Each of these is an ``ObjectLoadError`` naming the file (and the geom,
  where there is one):
  - a missing mesh, or a file MuJoCo cannot compile;
  - a model with no colliding geom (robosuite's ``*-visual.xml`` files);
  - a plane, height field or SDF geom: a floor belongs to a scene, not to an object.
* **What is not collided.** A geom collides unless its ``contype`` and ``conaffinity`` are
  both 0; those geoms (the visual copies) are left out, as MuJoCo leaves them out of
  contacts.
* **What the object is.** The object is what moves: the bodies with a joint and the bodies
  under them. Meta-World's object files set the object on a table, inside walls and on a
  floor, all fixed to the world, and those are the scene. A model in which several bodies
  move on their own is refused (one object per file). A model in which nothing moves is all
  object: robosuite's files.
* **Joints.** The joints that move the object in its scene (a free joint, Meta-World's
  slides) are dropped. Joints inside the object (robosuite's door latch, under the hinged
  leaf) are held rigid at the reference pose, with a warning naming them.
* **Mass and centre of mass.** Both are the model's own: the sum of the object's bodies'
  masses as MuJoCo computes them from the geoms' ``density`` or ``mass`` (and its
  ``inertiagrouprange``), and their mass-weighted centre. A URDF keeps its mass in the same
  way. The parts file has its origin there, so the body turns about it in the gripper: the
  solid centroid that a bare mesh gets (``meshes.centred_mesh``) would put Meta-World's
  hammer's centre of mass 5.7 cm from its own, towards the handle, which holds 0.1 of its
  1.1 kg.
* **Angles.** MuJoCo reads angles (``axisangle``, ``euler``) in degrees unless the file's
  ``<compiler angle="radian">`` says otherwise. robosuite's object files leave that line to
  the world they are merged into, which uses radians. Its round nut's diagonal bars then
  stand unrotated until the line is added (``experiments/README.md`` has the recipe).
"""

from __future__ import annotations

import hashlib
import os
import re
import warnings

import numpy as np

from hybgrax.sim.mesh_formats import ObjectLoadError, hull_faces

__all__ = ["MJCF_FILE_TYPES", "is_mjcf", "mjcf_parts", "mjcf_obj", "PRIMITIVE_SEGMENTS"]

MJCF_FILE_TYPES = (".xml",)  # an .xml is an object file only when its root is <mujoco>
PRIMITIVE_SEGMENTS = 24  # around a cylinder, capsule or sphere: 0.9 % of a radius at worst

# mjtGeom: 0 plane, 1 hfield, 2 sphere, 3 capsule, 4 ellipsoid, 5 cylinder, 6 box, 7 mesh, 8 sdf
_REFUSED = {0: "a plane", 1: "a height field", 8: "an SDF"}
_READ = (2, 3, 4, 5, 6, 7)
_ROOT = re.compile(rb"^\s*(?:<\?.*?\?>\s*|<!--.*?-->\s*|<!DOCTYPE[^>]*>\s*)*<\s*mujoco[\s>/]",
                   re.S)


def is_mjcf(path: str) -> bool:
    """Whether ``path`` is an XML file whose root element is ``<mujoco>`` (read from its first
    64 KiB: the declaration and comments before the root are skipped)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(65536)
    except OSError:
        return False
    return bool(_ROOT.match(head.removeprefix(b"\xef\xbb\xbf")))


def _compile(path: str):
    try:
        import mujoco
    except ImportError:
        raise ObjectLoadError(f"{path}: MJCF objects are read by MuJoCo, which is not "
                              f"installed (pip install 'hybgrax[mjcf]')") from None
    try:
        spec = mujoco.MjSpec.from_file(path)
        for el in (*spec.textures, *spec.materials):  # not rendered here; files may be absent
            spec.delete(el)
        for g in spec.geoms:
            g.material = ""
        model = spec.compile()
    except (ValueError, RuntimeError, TypeError) as e:
        what = " ".join(str(e).split())
        raise ObjectLoadError(f"{path}: MuJoCo cannot compile it ({what[:300]})") from None
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # the geoms' poses at qpos0
    return mujoco, model, data


def _sphere_points(n: int = PRIMITIVE_SEGMENTS) -> np.ndarray:
    """Points on the unit sphere: ``n`` meridians × ``n // 2 - 1`` parallels and the poles."""
    lon = np.linspace(0, 2 * np.pi, n, endpoint=False)
    lat = np.linspace(-np.pi / 2, np.pi / 2, n // 2 + 1)[1:-1]
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    ring = np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], -1)
    return np.vstack([ring.reshape(-1, 3), [[0, 0, -1], [0, 0, 1]]])


def _circle(n: int = PRIMITIVE_SEGMENTS) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([np.cos(a), np.sin(a)], -1)


def _geom_points(model, g: int) -> np.ndarray:
    """(V, 3) points in geom ``g``'s frame whose convex hull is the geom as MuJoCo collides it
    (the polygons are inscribed: ``PRIMITIVE_SEGMENTS`` sides)."""
    t, s = int(model.geom_type[g]), np.asarray(model.geom_size[g], np.float64)
    if t == 6:  # box: half-sizes
        return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * s
    if t == 2:  # sphere: radius
        return _sphere_points() * s[0]
    if t == 4:  # ellipsoid: three radii
        return _sphere_points() * s[:3]
    if t == 5:  # cylinder: radius, half-length
        c = _circle() * s[0]
        return np.vstack([np.c_[c, np.full(len(c), z)] for z in (-s[1], s[1])])
    if t == 3:  # capsule: radius, half-length of the segment between its two ball centres
        b = _sphere_points() * s[0]
        return np.vstack([b + [0, 0, -s[1]], b + [0, 0, s[1]]])
    if t == 7:  # mesh: its vertices, which MuJoCo collides as their convex hull
        m = int(model.geom_dataid[g])
        a, n = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        return np.asarray(model.mesh_vert[a:a + n], np.float64)
    raise AssertionError(f"geom type {t}")


def _object_bodies(mujoco, model, path: str) -> tuple[np.ndarray, np.ndarray]:
    """(object, root): (nbody,) bool masks. The object is what moves: every body with a joint
    (free, slide, hinge, ball) and every body under one (Meta-World's object files set the
    object on a table, inside walls, on a floor, all fixed to the world: those are the
    scene). ``root`` marks the moving bodies whose parent is fixed; there must be one. A
    model in which nothing moves is all object (robosuite's files)."""
    has_joint = np.zeros(model.nbody, bool)
    has_joint[np.asarray(model.jnt_bodyid, int)] = True
    moving = np.zeros(model.nbody, bool)
    for b in range(1, model.nbody):  # parents come before their children
        moving[b] = has_joint[b] or moving[int(model.body_parentid[b])]
    if not moving.any():
        return np.ones(model.nbody, bool), np.zeros(model.nbody, bool)
    root = moving & ~moving[np.asarray(model.body_parentid, int)]
    if root.sum() > 1:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"#{b}"
                 for b in np.flatnonzero(root)]
        raise ObjectLoadError(f"{path}: {int(root.sum())} bodies move on their own "
                              f"({', '.join(names)}): one object per file")
    return moving, root


def mjcf_parts(path: str) -> tuple[list[np.ndarray], float]:
    """(parts, mass, com): one (V, 3) array of points per colliding geom of the object's
    bodies (``_object_bodies``), in metres and in the model's world frame at its reference
    pose (each part is the convex hull of its points); the object's mass in kg and its
    centre of mass (3,) in that frame. Raises ObjectLoadError naming the file."""
    mujoco, model, data = _compile(path)
    bodies, root = _object_bodies(mujoco, model, path)
    parts = []
    for g in range(model.ngeom):
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue  # visual only: MuJoCo never collides it
        if not bodies[model.geom_bodyid[g]]:
            continue  # the fixed scene around the object
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
        if int(model.geom_type[g]) in _REFUSED:
            why = "" if root.any() else (" (no body here moves, so every geom counts as the "
                                         "object's)")
            raise ObjectLoadError(f"{path}: geom {name or g} is "
                                  f"{_REFUSED[int(model.geom_type[g])]}, which belongs to a "
                                  f"scene, not to an object{why}")
        if int(model.geom_type[g]) not in _READ:  # a type newer than this reader
            raise ObjectLoadError(f"{path}: geom {name or g} is of MuJoCo geom type "
                                  f"{int(model.geom_type[g])}, which is not read here")
        local = _geom_points(model, g)
        xmat = np.asarray(data.geom_xmat[g], np.float64).reshape(3, 3)
        parts.append(local @ xmat.T + np.asarray(data.geom_xpos[g], np.float64))
    if not parts:
        raise ObjectLoadError(f"{path}: no geom collides (contype and conaffinity are 0 in "
                              f"all {model.ngeom}): a visual-only model")
    # the root's joints move the object in its scene; the others articulate it
    fixed = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}"
             for j in range(model.njnt) if not root[model.jnt_bodyid[j]]]
    if fixed:
        warnings.warn(f"{path}: joints {', '.join(fixed)} held rigid at the model's reference "
                      f"pose", stacklevel=3)
    m = np.asarray(model.body_mass, np.float64) * bodies
    com = (m[:, None] * np.asarray(data.xipos, np.float64)).sum(0) / max(m.sum(), 1e-300)
    return parts, float(m.sum()), com


def mjcf_obj(path: str, out_dir: str) -> tuple[str, float]:
    """(OBJ of the object's convex parts in ``out_dir``, with its origin at the object's
    centre of mass; the object's mass kg). The OBJ is named by a digest of its content, so a
    changed model or mesh gives a new file; written atomically."""
    parts, mass, com = mjcf_parts(path)
    parts = [v - com for v in parts]
    lines = []
    base = 1
    for i, v in enumerate(parts):
        hv, tris = hull_faces(v, f"{path}: colliding part {i} spans no volume")
        lines.append(f"o part{i}")
        lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in hv]
        lines += [f"f {a + base} {b + base} {c + base}" for a, b, c in tris]
        base += len(hv)
    text = "\n".join(lines) + "\n"
    out = os.path.join(out_dir, f"{hashlib.sha1(text.encode()).hexdigest()[:16]}_mjcf.obj")
    if not os.path.exists(out):
        os.makedirs(out_dir, exist_ok=True)
        tmp = f"{out}.{os.getpid()}.tmp"
        with open(tmp, "w") as fh:
            fh.write(text)
        os.replace(tmp, out)
    return out, mass
