"""Mesh files converted to OBJ for the object loader: STL, PLY, OFF and glTF.

The loader hands pybullet OBJ files (its V-HACD, ``p.vhacd``, reads nothing else), while
downloaded object sets come in other formats too: PLY holds the scans (the Stanford bunny,
BigBIRD, YCB's ``google_16k/nontextured.ply``), OFF the CAD benchmarks (ModelNet, the
Princeton Shape Benchmark), glTF / GLB the large web collections (Objaverse, Sketchfab).
Each reader returns ``(vertices (V, 3) float64, triangles (F, 3) int64)``, polygons
fan-triangulated; ``to_obj`` writes them as an OBJ (atomically). Whatever a file does not
hold or holds wrongly (no faces, an index past the vertices, a non-finite coordinate, a
truncated body, compressed glTF data) is an ``ObjectLoadError`` naming the file, never a
garbage mesh.

The readers are written here rather than taken from a package (``plyfile``, ``trimesh``,
``meshio``, ``pygltflib``) to keep the dependencies those of the simulator; checked against
``plyfile`` on pyvista's and pymeshfix's PLY files and against ``trimesh``'s GLB export of
a scene with transforms (equal vertices, area and volume). The PLY reader reads the three encodings
(ascii, binary little- and big-endian), any element and property layout (elements other than
``vertex`` and ``face`` are skipped, as are colours and normals), a fixed-size face list in one
NumPy read and a mixed one record by record.
"""

from __future__ import annotations

import os
import re
import struct as _struct

import numpy as np

__all__ = ["ObjectLoadError", "MESH_FORMATS", "read_mesh", "read_stl", "read_ply", "read_off",
           "read_gltf", "read_obj", "to_obj", "stl_to_obj", "hull_faces"]

MESH_FORMATS = (".stl", ".ply", ".off", ".glb", ".gltf")  # what ``to_obj`` converts


class ObjectLoadError(ValueError):
    """An object file that cannot be used; the message names the file. ``object_name`` is set
    by ``Scene.setup`` to the ObjectSpec's name. (Defined here, the lowest module that raises
    it; ``meshes`` and ``objects`` re-export it.)"""

    object_name: str | None = None


def hull_faces(v: np.ndarray, what: str = "the points span no volume"
               ) -> tuple[np.ndarray, np.ndarray]:
    """The convex hull of a point set: (hull vertices (m, 3), triangles (t, 3) int into them,
    each wound counter-clockwise seen from outside, i.e. its normal along Qhull's outward
    facet normal). ``ObjectLoadError(what)`` when Qhull finds no hull (flat, collinear or
    fewer than 4 points). Serves ``meshes.hull_body`` (a random_urdfs body) and
    ``mjcf.mjcf_obj`` (one convex part per MJCF geom)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(v)
    except (QhullError, ValueError):
        raise ObjectLoadError(what) from None
    remap = np.full(len(v), -1)
    remap[hull.vertices] = np.arange(len(hull.vertices))
    tris = remap[hull.simplices]
    hv = v[hull.vertices]
    n = np.cross(hv[tris[:, 1]] - hv[tris[:, 0]], hv[tris[:, 2]] - hv[tris[:, 0]])
    flip = np.einsum("ij,ij->i", n, hull.equations[:, :3]) <= 0
    tris[flip] = tris[flip][:, [0, 2, 1]]
    return hv, tris


def _error(path: str, what: str) -> ObjectLoadError:
    return ObjectLoadError(f"{path}: {what}")


def _checked(path: str, fmt: str, v: np.ndarray, faces: list | np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate ``faces`` (an (F, k) array or a list of index sequences) and check them
    against ``v``."""
    if isinstance(faces, np.ndarray) and faces.ndim == 2:
        k = faces.shape[1]
        tris = (np.stack([faces[:, [0, j, j + 1]] for j in range(1, k - 1)], 1).reshape(-1, 3)
                if k >= 3 else np.zeros((0, 3), np.int64))
    else:
        tris = [(f[0], f[j], f[j + 1]) for f in faces for j in range(1, len(f) - 1)]
        tris = np.asarray(tris, np.int64).reshape(-1, 3)
    tris = tris.astype(np.int64)
    if v.shape[0] == 0 or not np.all(np.isfinite(v)):
        raise _error(path, f"{fmt} has no vertices" if v.shape[0] == 0
                     else f"{fmt} has non-finite vertices")
    if tris.shape[0] == 0:
        raise _error(path, f"{fmt} has no faces (a point cloud is not an object)")
    bad = tris[(tris < 0) | (tris >= v.shape[0])]
    if bad.size:
        raise _error(path, f"{fmt} face index {int(bad[0])} outside its {v.shape[0]} vertices")
    return v, tris


# ----------------------------------------------------------------------------------- STL

def read_stl(path: str) -> tuple[np.ndarray, np.ndarray]:
    """A binary or ASCII STL: each triangle's three vertices (not merged)."""
    with open(path, "rb") as fh:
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
            raise _error(path, "not a readable STL file")
        tris = v.reshape(-1, 3, 3)
    v = tris.reshape(-1, 3)
    return _checked(path, "STL", v, np.arange(v.shape[0]).reshape(-1, 3))


# ----------------------------------------------------------------------------------- PLY

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}


def _ply_header(path: str, data: bytes):
    """(encoding, [(element, count, [(property, type | (count type, item type))])], body
    offset)."""
    end = re.search(rb"end_header\r?\n", data[:1 << 16])
    if not data.startswith(b"ply") or end is None:
        raise _error(path, "not a PLY file (no 'ply' … 'end_header' header)")
    encoding, elements = None, []
    for line in data[:end.start()].decode("ascii", errors="replace").splitlines()[1:]:
        w = line.split()
        if not w or w[0] in ("comment", "obj_info"):
            continue
        try:
            if w[0] == "format":
                encoding = w[1]
            elif w[0] == "element":
                elements.append((w[1], int(w[2]), []))
            elif w[0] == "property" and w[1] == "list":
                elements[-1][2].append((w[4], (_PLY_TYPES[w[2]], _PLY_TYPES[w[3]])))
            elif w[0] == "property":
                elements[-1][2].append((w[2], _PLY_TYPES[w[1]]))
            else:
                raise ValueError
        except (IndexError, KeyError, ValueError):
            raise _error(path, f"PLY header line {line.strip()!r} not understood") from None
    if encoding not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise _error(path, f"PLY format {encoding!r} not one of ascii, binary_little_endian, "
                           f"binary_big_endian")
    return encoding, elements, end.end()


def _ply_binary(path, data, offset, elements, order):
    """{element: structured array, or a list of records when its lists vary in length}."""
    out = {}

    def take(name, dt, n=1):  # n items of dt at the offset, which moves past them
        nonlocal offset
        dt = np.dtype(dt)
        if offset + n * dt.itemsize > len(data):
            raise _error(path, f"PLY body ends inside element {name!r}")
        a = np.frombuffer(data, dt, n, offset)
        offset += n * dt.itemsize
        return a

    for name, count, props in elements:
        if count == 0:
            out[name] = []
            continue
        # one record's layout, each list as long as the first record's (all of them, in the
        # usual all-triangles file: then the element is one NumPy read)
        fields, at = [], offset
        for pn, t in props:
            if isinstance(t, tuple):
                if at + np.dtype(t[0]).itemsize > len(data):
                    raise _error(path, f"PLY body ends inside element {name!r}")
                n = int(np.frombuffer(data, order + t[0], 1, at)[0])
                fields += [(pn + "#", order + t[0]), (pn, order + t[1], (n,))]
                at += np.dtype(t[0]).itemsize + n * np.dtype(t[1]).itemsize
            else:
                fields.append((pn, order + t))
                at += np.dtype(t).itemsize
        dt = np.dtype(fields)
        if offset + dt.itemsize * count <= len(data):
            rec = np.frombuffer(data, dt, count, offset)
            if all(np.all(rec[f[0] + "#"] == f[2][0]) for f in fields if len(f) == 3):
                out[name] = rec
                offset += dt.itemsize * count
                continue
        records = []  # lists of several lengths: record by record
        for _ in range(count):
            rec = {}
            for pn, t in props:
                if isinstance(t, tuple):
                    rec[pn] = take(name, order + t[1], int(take(name, order + t[0])[0]))
                else:
                    rec[pn] = take(name, order + t)[0]
            records.append(rec)
        out[name] = records
    return out


def _ply_ascii(path, data, offset, elements):
    lines = iter(data[offset:].decode("ascii", errors="replace").splitlines())
    out = {}
    for name, count, props in elements:
        records = []
        for _ in range(count):
            w = next((ln.split() for ln in lines if ln.strip()), None)
            if w is None:
                raise _error(path, f"PLY body ends inside element {name!r}")
            rec, i = {}, 0
            try:
                for pn, t in props:
                    if isinstance(t, tuple):
                        n = int(w[i])
                        rec[pn] = np.asarray(w[i + 1:i + 1 + n], np.float64)
                        if rec[pn].shape[0] != n:
                            raise ValueError
                        i += 1 + n
                    else:
                        rec[pn] = float(w[i])
                        i += 1
            except (IndexError, ValueError):
                raise _error(path, f"PLY {name} line {' '.join(w)!r} does not match the "
                                   f"header") from None
            records.append(rec)
        out[name] = records
    return out


def read_ply(path: str) -> tuple[np.ndarray, np.ndarray]:
    """A PLY mesh: ``vertex`` x, y, z and ``face`` ``vertex_indices`` (or ``vertex_index``)."""
    with open(path, "rb") as fh:
        data = fh.read()
    encoding, elements, offset = _ply_header(path, data)
    names = {e[0]: {pn for pn, _ in e[2]} for e in elements}
    if not {"x", "y", "z"} <= names.get("vertex", set()):
        raise _error(path, "PLY has no vertex element with x, y, z")
    index = next((k for k in ("vertex_indices", "vertex_index") if k in names.get("face", ())),
                 None)
    if index is None:
        raise _error(path, "PLY has no faces (a point cloud is not an object)")
    body = (_ply_ascii(path, data, offset, elements) if encoding == "ascii" else
            _ply_binary(path, data, offset, elements,
                        "<" if encoding == "binary_little_endian" else ">"))
    vert, face = body["vertex"], body["face"]
    if isinstance(vert, np.ndarray):
        v = np.stack([vert[c].astype(np.float64) for c in "xyz"], 1)
    else:
        v = np.asarray([[r[c] for c in "xyz"] for r in vert], np.float64).reshape(-1, 3)
    if isinstance(face, np.ndarray):
        faces = face[index].astype(np.int64)
    else:
        faces = [np.asarray(r[index]) for r in face]
        if any(np.any(f != np.round(f)) for f in faces):
            raise _error(path, "PLY face indices are not integers")
        faces = [f.astype(np.int64) for f in faces]
    return _checked(path, "PLY", v, faces)


# ----------------------------------------------------------------------------------- OFF

def read_off(path: str) -> tuple[np.ndarray, np.ndarray]:
    """An OFF mesh (``OFF``, ``COFF``, ``NOFF``…; ``#`` comments; ModelNet's header run into the
    counts, ``OFF490 518 0``, is read too). Colours after a face's indices are ignored."""
    with open(path, "rb") as fh:
        text = fh.read().decode("ascii", errors="replace")
    lines = [ln.split("#", 1)[0].split() for ln in text.splitlines()]
    lines = [w for w in lines if w]
    m = re.fullmatch(r"(ST)?(C)?(N)?(4)?OFF(.*)", lines[0][0]) if lines else None
    if m is None or m.group(4):
        raise _error(path, "not an OFF file (its first word is not OFF, COFF, NOFF …)")
    head = ([m.group(5)] if m.group(5) else []) + lines[0][1:]
    rest = lines[1:]
    if not head:
        head, rest = (rest[0], rest[1:]) if rest else ([], [])
    try:
        nv, nf = int(head[0]), int(head[1])
        v = np.asarray([w[:3] for w in rest[:nv]], np.float64).reshape(-1, 3)
        faces = [[int(i) for i in w[1:1 + int(w[0])]] for w in rest[nv:nv + nf]]
        short = [f for f, w in zip(faces, rest[nv:nv + nf]) if len(f) != int(w[0])]
    except (IndexError, ValueError):
        raise _error(path, "OFF counts, vertices or faces not readable") from None
    if v.shape[0] != nv or len(faces) != nf or short:
        raise _error(path, f"OFF says {nv} vertices and {nf} faces; the file holds "
                           f"{v.shape[0]} and {len(faces) - len(short)}")
    return _checked(path, "OFF", v, faces)


# ------------------------------------------------------------------------------- glTF

_GLTF_TYPES = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_GLTF_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_GLTF_COMPRESSED = ("KHR_draco_mesh_compression", "EXT_meshopt_compression")
Y_UP_TO_Z_UP = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], float)


def _gltf_document(path: str) -> tuple[dict, list[bytes]]:
    """(the JSON, every buffer's bytes) of a ``.glb`` or a ``.gltf`` (buffers embedded as
    base64 ``data:`` URIs or in files beside it)."""
    import base64
    import json
    from urllib.parse import unquote

    with open(path, "rb") as fh:
        data = fh.read()
    chunks = []
    try:
        if data[:4] == b"glTF":  # binary: a 12-byte header, then JSON and BIN chunks
            at = 12
            while at + 8 <= len(data):
                n, kind = _struct.unpack("<II", data[at:at + 8])
                chunks.append((kind, data[at + 8:at + 8 + n]))
                at += 8 + n
            doc = json.loads(chunks[0][1].decode("utf-8"))
        else:
            doc = json.loads(data.decode("utf-8"))
    except (IndexError, UnicodeDecodeError, ValueError):
        raise _error(path, "not a readable glTF / GLB file") from None
    version = str(doc.get("asset", {}).get("version", "")) if isinstance(doc, dict) else ""
    if not version.startswith("2"):
        raise _error(path, "not a glTF 2.0 file (its asset.version is not 2.x)")
    used = set(doc.get("extensionsUsed", [])) & set(_GLTF_COMPRESSED)
    if used:
        raise _error(path, f"its meshes are compressed ({', '.join(sorted(used))}); write it "
                           f"uncompressed first (e.g. gltf-transform copy)")
    buffers = []
    for i, b in enumerate(doc.get("buffers", [])):
        uri = b.get("uri")
        if uri is None:  # the GLB's own BIN chunk
            bins = [c for k, c in chunks if k == 0x004E4942]
            if not bins:
                raise _error(path, f"buffer {i} has no data (no BIN chunk)")
            buffers.append(bins[0])
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            ext = os.path.join(os.path.dirname(path), unquote(uri))
            if not os.path.isfile(ext):
                raise _error(path, f"buffer file {uri!r} not found beside it")
            with open(ext, "rb") as fh:
                buffers.append(fh.read())
    return doc, buffers


def _gltf_accessor(path, doc, buffers, i) -> np.ndarray:
    a = doc["accessors"][i]
    if "sparse" in a or "bufferView" not in a:
        raise _error(path, f"accessor {i} is sparse or has no data; not supported")
    view = doc["bufferViews"][a["bufferView"]]
    dt = np.dtype(_GLTF_TYPES[a["componentType"]])
    width = _GLTF_WIDTH[a["type"]]
    buf = buffers[view["buffer"]]
    start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
    stride = view.get("byteStride") or dt.itemsize * width
    count = a["count"]
    end = start + stride * (count - 1) + dt.itemsize * width if count else start
    if end > min(len(buf), view.get("byteOffset", 0) + view["byteLength"]):
        raise _error(path, f"accessor {i} runs past its buffer")
    out = (np.ndarray((count, width), dt, buffer=buf, offset=start,
                      strides=(stride, dt.itemsize)).copy() if count else np.zeros((0, width), dt))
    if a.get("normalized") and dt.kind in "iu":  # quantized positions (KHR_mesh_quantization)
        out = np.maximum(out / float(np.iinfo(dt).max), -1.0)
    return out


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], float).reshape(4, 4).T  # stored column-major
    x, y, z, w = node.get("rotation", (0, 0, 0, 1))
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = r * np.asarray(node.get("scale", (1, 1, 1)), float)
    m[:3, 3] = node.get("translation", (0, 0, 0))
    return m


def read_gltf(path: str) -> tuple[np.ndarray, np.ndarray]:
    """A glTF 2.0 model (``.glb`` or ``.gltf``; Objaverse's and Sketchfab's format): every
    triangle primitive of every mesh the default scene's nodes place, in the scene's frame
    turned from glTF's +Y up to the simulator's +Z up, so that the object stands as its
    author modelled it. Triangle strips and fans are unrolled; points and lines are no
    surface and are skipped. Draco- or meshopt-compressed and sparse data are refused by name.
    """
    doc, buffers = _gltf_document(path)
    try:
        nodes = doc.get("nodes", [])
        if "scenes" in doc and doc["scenes"]:
            roots = doc["scenes"][doc.get("scene", 0)].get("nodes", [])
        else:  # no scene: every node that is nobody's child
            children = {c for n in nodes for c in n.get("children", [])}
            roots = [i for i in range(len(nodes)) if i not in children]
        placed = []  # (mesh index, world matrix), depth first in the file's order
        stack = [(r, Y_UP_TO_Z_UP) for r in reversed(roots)]
        while stack:
            i, parent = stack.pop()
            m = parent @ _node_matrix(nodes[i])
            if "mesh" in nodes[i]:
                placed.append((nodes[i]["mesh"], m))
            stack += [(c, m) for c in reversed(nodes[i].get("children", []))]
        if not nodes:  # meshes and no nodes at all: each mesh as it is
            placed = [(j, Y_UP_TO_Z_UP) for j in range(len(doc.get("meshes", [])))]
        verts, tris, base = [], [], 0
        for j, m in placed:
            for prim in doc["meshes"][j]["primitives"]:
                mode = prim.get("mode", 4)
                if mode not in (4, 5, 6) or "POSITION" not in prim.get("attributes", {}):
                    continue
                v = _gltf_accessor(path, doc, buffers, prim["attributes"]["POSITION"])
                v = v[:, :3].astype(np.float64) @ m[:3, :3].T + m[:3, 3]
                idx = (_gltf_accessor(path, doc, buffers, prim["indices"])[:, 0].astype(np.int64)
                       if "indices" in prim else np.arange(len(v)))
                if mode == 4:
                    t = idx[:len(idx) // 3 * 3].reshape(-1, 3)
                elif mode == 5:  # strip: every other triangle turned back
                    t = np.array([(idx[k], idx[k + 1 + k % 2], idx[k + 2 - k % 2])
                                  for k in range(len(idx) - 2)]).reshape(-1, 3)
                else:  # fan
                    t = np.array([(idx[0], idx[k], idx[k + 1])
                                  for k in range(1, len(idx) - 1)]).reshape(-1, 3)
                if np.linalg.det(m[:3, :3]) < 0:  # a mirroring node: keep the faces outward
                    t = t[:, ::-1]
                verts.append(v)
                tris.append(t + base)
                base += len(v)
    except (KeyError, IndexError, TypeError, ValueError) as e:
        raise _error(path, f"glTF structure not readable ({type(e).__name__}: {e})") from None
    v = np.concatenate(verts) if verts else np.zeros((0, 3))
    return _checked(path, "glTF", v, np.concatenate(tris) if tris else np.zeros((0, 3), int))


# ----------------------------------------------------------------------------------- OBJ

def read_obj(path: str) -> tuple[np.ndarray, np.ndarray]:
    """An OBJ's ``v`` and ``f`` lines in any of the format's spellings: ``f 1 2 3``, ``1/1``,
    ``1//1``, ``1/1/1``, negative (relative) indices, polygons, colours after a vertex.
    Used to rewrite an OBJ that V-HACD cannot read (it fails on relative indices)."""
    verts, faces = [], []
    with open(path, "rb") as fh:
        for n, line in enumerate(fh, 1):
            w = line.split()
            try:
                if w[:1] == [b"v"]:
                    verts.append([float(x) for x in w[1:4]])
                    if len(verts[-1]) != 3:
                        raise ValueError
                elif w[:1] == [b"f"]:
                    ids = [int(t.split(b"/")[0]) for t in w[1:]]
                    faces.append([i - 1 if i > 0 else len(verts) + i for i in ids])
                    if len(ids) < 3 or 0 in ids:
                        raise ValueError
            except ValueError:
                raise _error(path, f"OBJ line {n} not readable: {line.strip()[:60]!r}") from None
    return _checked(path, "OBJ", np.asarray(verts, np.float64).reshape(-1, 3), faces)


def read_mesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of an STL, PLY, OFF or OBJ file (by its extension)."""
    ext = os.path.splitext(path)[1].lower()
    readers = {".stl": read_stl, ".ply": read_ply, ".off": read_off, ".glb": read_gltf,
               ".gltf": read_gltf, ".obj": read_obj}
    if ext not in readers:
        raise _error(path, f"no reader for {ext!r} (read: {', '.join(readers)})")
    return readers[ext](path)


def to_obj(mesh_path: str, obj_path: str) -> None:
    """Convert an STL, PLY, OFF (or OBJ) file to a plain OBJ at ``obj_path`` (written
    atomically)."""
    _write_obj(*read_mesh(mesh_path), obj_path)


def _write_obj(v: np.ndarray, tris: np.ndarray, obj_path: str) -> None:
    lines = [f"v {x:.7g} {y:.7g} {z:.7g}" for x, y, z in v]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in tris]
    tmp = f"{obj_path}.{os.getpid()}.tmp"
    with open(tmp, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    os.replace(tmp, obj_path)


def stl_to_obj(stl_path: str, obj_path: str) -> None:
    """Convert a binary or ASCII STL to a (vertex-duplicating) OBJ. Raises ObjectLoadError."""
    _write_obj(*read_stl(stl_path), obj_path)
