"""Mesh files for the object loader: V-HACD convex decomposition (cached, in a subprocess) of
OBJ files and of the STL, PLY and OFF files ``mesh_formats`` converts, hull-consistent bodies
and the single-mesh URDFs of ``random_urdfs``.

Split out of ``hybgrax.sim.objects`` (which says which objects there are and loads them); the
rules are unchanged and documented there. ``ObjectLoadError`` lives in ``mesh_formats``, the
lowest module that raises it; this module and ``objects`` re-export it.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
import warnings

import numpy as np

from hybgrax.cache import cache_dir
from hybgrax.sim.bullet import p
from hybgrax.sim.mesh_formats import (MESH_FORMATS, ObjectLoadError, hull_faces, stl_to_obj,
                                      to_obj)

__all__ = ["ObjectLoadError", "stl_to_obj", "convex_decomposition", "obj_vertices",
           "check_solid", "solid_centroid", "solid_volume", "centred_mesh", "hull_body",
           "urdf_mesh", "COLLISION_MARGIN", "VHACD_TIMEOUT"]

COLLISION_MARGIN = 0.001  # m
VHACD_TIMEOUT = 120  # s; past it the mesh's convex hull is used (with a warning)
VHACD_CODE = ("import sys, pybullet as p; p.connect(p.DIRECT); "  # run as python -c IN OUT LOG
              "p.vhacd(sys.argv[1], sys.argv[2], sys.argv[3], resolution=100000)")


def _cache_dir() -> str:
    d = cache_dir("vhacd")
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
    if os.path.splitext(mesh_path)[1].lower() in MESH_FORMATS:  # STL, PLY, OFF: made an OBJ
        visual = os.path.join(d, f"{digest}_mesh.obj")
        if not os.path.exists(visual):
            to_obj(mesh_path, visual)
    if not _obj_has_faces(visual):
        raise ObjectLoadError(f"{mesh_path}: mesh has no faces")
    check_solid(mesh_path, obj_vertices(visual))  # before V-HACD, which can take minutes
    out = os.path.join(d, f"{digest}_vhacd.obj")
    failed = out + ".failed"
    if os.path.exists(failed):
        return visual, None
    if not os.path.exists(out) and (done := _vhacd(mesh_path, visual, out)) != "ok":
        if visual != mesh_path or done == "timeout":  # made by us, or slow: nothing to retry
            open(failed, "w").close()
            return visual, None
        # an OBJ as its author wrote it: V-HACD fails on relative ("f -4 -3 -2") indices and
        # crashes on random_urdfs/009.obj, and both decompose rewritten plainly
        try:
            to_obj(mesh_path, os.path.join(d, f"{digest}_mesh.obj"))
        except ObjectLoadError:  # a line our reader refuses: the convex hull, as before
            open(failed, "w").close()
            return visual, None
        visual = os.path.join(d, f"{digest}_mesh.obj")
        if _vhacd(mesh_path, visual, out) != "ok":
            open(failed, "w").close()
            return visual, None
    if os.path.exists(os.path.join(d, f"{digest}_mesh.obj")):
        visual = os.path.join(d, f"{digest}_mesh.obj")
    return visual, out


def _vhacd(mesh_path: str, obj: str, out: str) -> str:
    """Run V-HACD on ``obj`` into ``out`` in a subprocess (``p.vhacd`` segfaults on some
    meshes): "ok" when it wrote a decomposition, "timeout" past ``VHACD_TIMEOUT`` (with a
    warning), else "failed"."""
    d, stem = os.path.dirname(out), os.path.basename(out)[:-4]
    tmp = os.path.join(d, f"{stem}_{os.getpid()}_tmp.obj")
    log = os.path.join(d, f"{stem}_{os.getpid()}.log")
    try:
        subprocess.run([sys.executable, "-c", VHACD_CODE, obj, tmp, log], timeout=VHACD_TIMEOUT,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        warnings.warn(f"{mesh_path}: V-HACD took over {VHACD_TIMEOUT} s", stacklevel=3)
        timed_out = True
    else:
        timed_out = False
    if os.path.exists(log):
        os.unlink(log)
    if not _obj_has_faces(tmp):
        if os.path.exists(tmp):
            os.unlink(tmp)
        return "timeout" if timed_out else "failed"
    os.replace(tmp, out)
    return "ok"


def obj_vertices(path: str) -> np.ndarray:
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


def solid_centroid(path: str) -> np.ndarray:
    """(3,) the centre of mass of an OBJ's convex parts filled uniformly, in the file's units:
    each part's (V-HACD writes one ``o`` group per hull) convex-hull volume and centroid,
    volume-weighted. A part that spans no volume is left out; with none, the vertices' mean.

    ``createMultiBody`` puts the centre of mass at the file's origin unless told otherwise, and
    a downloaded mesh's origin is wherever its author put it (a corner, the base, the CAD
    part's datum): the body then turns in the gripper about a point off its middle.
    """
    vols, cents, every = _solid_parts(path)
    if vols:
        return np.average(np.asarray(cents), axis=0, weights=np.asarray(vols))
    every = np.concatenate(every)
    if every.shape[0] == 0:
        raise ObjectLoadError(f"{path}: mesh has no vertices")
    return every.mean(0)


def solid_volume(path: str, parts: bool = True) -> float:
    """The summed convex-hull volume of an OBJ's parts (``parts``; one per ``o`` group, as
    V-HACD writes them: what ``solid_centroid`` weighs by), or of its whole convex hull, in
    the file's units cubed; 0 when nothing spans a volume."""
    return float(sum(_solid_parts(path, parts)[0]))


def _solid_parts(path: str, parts: bool = True):
    """(volumes, centroids, vertices) of an OBJ's convex parts (one per ``o`` group; all one
    part unless ``parts``)."""
    from scipy.spatial import ConvexHull, QhullError

    groups, cur = [], []
    with open(path, "rb") as fh:
        for line in fh:
            if parts and line.startswith(b"o ") and cur:
                groups.append(cur)
                cur = []
            elif line.startswith(b"v "):
                cur.append(line.split()[1:4])
    groups.append(cur)
    vols, cents, every = [], [], []
    for part in groups:
        try:
            v = np.asarray(part, np.float64).reshape(-1, 3)
        except ValueError:
            raise ObjectLoadError(f"{path}: unreadable vertices") from None
        v = v[np.all(np.isfinite(v), axis=1)]
        every.append(v)
        if v.shape[0] < 4:
            continue
        try:
            hull = ConvexHull(v)
        except QhullError:
            continue
        apex = v[hull.vertices].mean(0)  # inside the hull: a fan of tetrahedra from it
        tri = v[hull.simplices]  # (F, 3, 3)
        tv = np.abs(np.einsum("ij,ij->i", tri[:, 0] - apex,
                              np.cross(tri[:, 1] - apex, tri[:, 2] - apex))) / 6.0
        if tv.sum() <= 0:
            continue
        vols.append(tv.sum())
        cents.append((tv[:, None] * (tri.sum(1) + apex) / 4.0).sum(0) / tv.sum())
    return vols, cents, every


def centred_mesh(path: str) -> str:
    """An OBJ whose origin is its ``solid_centroid``: ``path`` itself when it already is
    (within 1 µm of file units), else a shifted copy beside it (``*_centred.obj``, written
    once, atomically). A body made from it has its centre of mass in the solid's middle and
    its link frame there too. (``createMultiBody``'s ``baseInertialFramePosition`` would do
    the first, but wraps the shape in a compound whose reported AABB is 1 mm looser a side;
    the collision geometry is the same either way.)"""
    com = solid_centroid(path)
    if np.all(np.abs(com) < 1e-6):
        return path
    out = path[:-4] + "_centred.obj"
    if os.path.exists(out):
        return out
    lines = []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                x, y, z = (float(t) for t in line.split()[1:4])
                line = f"v {x - com[0]:.9g} {y - com[1]:.9g} {z - com[2]:.9g}\n"
            lines.append(line)
    tmp = f"{out}.{os.getpid()}.tmp"
    with open(tmp, "w") as fh:
        fh.writelines(lines)
    os.replace(tmp, out)
    return out


def check_solid(path: str, v: np.ndarray) -> None:
    """Raise ObjectLoadError unless the vertices ``v`` (V, 3) span a volume: at least 4 finite
    vertices, not all on a plane or a line (the smallest principal extent at least 1e-4 of the
    largest)."""
    v = v[np.all(np.isfinite(v), axis=1)]
    if v.shape[0] < 4:
        raise ObjectLoadError(f"{path}: mesh has fewer than 4 usable vertices")
    sv = np.linalg.svd(v - v.mean(0), compute_uv=False)
    if not sv[0] > 0 or sv[-1] < 1e-4 * sv[0]:
        raise ObjectLoadError(f"{path}: degenerate (flat) mesh: its vertices span no volume")


def hull_body(mesh_path: str, scale, mass: float, rgba, client: int, position,
               orientation) -> int:
    """A body whose collision and visual shapes are both the convex hull of a mesh."""
    v = obj_vertices(mesh_path) * np.asarray(scale, np.float64)
    if v.shape[0] < 4 or not np.all(np.isfinite(v)):
        raise ObjectLoadError(f"{mesh_path}: mesh has fewer than 4 usable vertices")
    hv, tris = hull_faces(v, f"{mesh_path}: degenerate (flat) mesh")
    faces = tris.reshape(-1).tolist()
    com = hv.mean(0)
    cs = p.createCollisionShape(p.GEOM_MESH, vertices=(hv - com).tolist(),
                                physicsClientId=client)
    vs = p.createVisualShape(p.GEOM_MESH, vertices=(hv - com).tolist(), indices=faces,
                             rgbaColor=list(rgba), physicsClientId=client)
    return p.createMultiBody(mass, cs, vs, position, orientation, physicsClientId=client)


def urdf_mesh(path: str):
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
