"""PLY and OFF object files (``hybgrax.sim.mesh_formats``): read against a hand-built cube in
every encoding and layout the readers claim, refused by name when broken, and loaded into
pybullet from an object folder at the cube's size."""

import struct

import numpy as np
import pytest

from hybgrax.sim.mesh_formats import ObjectLoadError, read_off, read_ply, to_obj
from hybgrax.sim.objects import load_object, object_set

# a 2 × 3 × 4 box: 8 corners, faces as quads except the top, which is split in two triangles,
# so that a file holds polygons of two sizes
CORNERS = np.array([[x, y, z] for x in (0, 2) for y in (0, 3) for z in (0, 4)], float)
FACES = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7), (1, 7, 3)]


def _fan(faces):
    """The expected triangles, fan-triangulated in plain Python."""
    return np.array([(f[0], f[j], f[j + 1]) for f in faces for j in range(1, len(f) - 1)])


def _ply(path, encoding, faces=FACES, corners=CORNERS, count_type="uchar", extra=True):
    """Write the box as PLY; ``extra`` adds a normal and a colour per vertex, an ``edge``
    element between vertices and faces, and a per-face flag after the index list."""
    head = [f"ply", f"format {encoding} 1.0", "comment hand-built box",
            f"element vertex {len(corners)}", "property float x", "property float y",
            "property double z"]
    if extra:
        head += ["property float nx", "property uchar red"]
        head += ["element edge 2", "property int vertex1", "property int vertex2"]
    head += [f"element face {len(faces)}", f"property list {count_type} int vertex_indices"]
    if extra:
        head += ["property uchar flag"]
    head += ["end_header"]
    out = ("\n".join(head) + "\n").encode()
    if encoding == "ascii":
        rows = [" ".join(f"{c:g}" for c in v) + (" 0.5 200" if extra else "") for v in corners]
        rows += ["0 1", "2 3"] if extra else []
        rows += [f"{len(f)} " + " ".join(map(str, f)) + (" 7" if extra else "") for f in faces]
        out += ("\n".join(rows) + "\n").encode()
    else:
        o = "<" if encoding == "binary_little_endian" else ">"
        ct = {"uchar": "B", "int": "i"}[count_type]
        for v in corners:
            out += struct.pack(o + "ffd", *v) + (struct.pack(o + "fB", 0.5, 200) if extra else b"")
        out += struct.pack(o + "iiii", 0, 1, 2, 3) if extra else b""
        for f in faces:
            out += struct.pack(o + ct + "i" * len(f), len(f), *f)
            out += struct.pack(o + "B", 7) if extra else b""
    path.write_bytes(out)
    return str(path)


@pytest.mark.parametrize("encoding", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("extra", [False, True])
def test_a_ply_box_reads_as_its_corners_and_fanned_faces(tmp_path, encoding, extra):
    v, tris = read_ply(_ply(tmp_path / "box.ply", encoding, extra=extra))
    np.testing.assert_array_equal(v, CORNERS)
    np.testing.assert_array_equal(tris, _fan(FACES))


@pytest.mark.parametrize("encoding", ["binary_little_endian", "binary_big_endian"])
def test_a_binary_ply_of_triangles_only_is_read_in_one_block(tmp_path, encoding):
    """All faces of one size (the fast path: one structured read), with an ``int`` count."""
    faces = [tuple(t) for t in _fan(FACES)]
    v, tris = read_ply(_ply(tmp_path / "tri.ply", encoding, faces=faces, count_type="int"))
    np.testing.assert_array_equal(tris, np.array(faces))
    np.testing.assert_array_equal(v, CORNERS)


def test_an_off_box_reads_in_its_header_variants(tmp_path):
    body = [" ".join(f"{c:g}" for c in v) for v in CORNERS]
    faces = [f"{len(f)} " + " ".join(map(str, f)) for f in FACES]
    files = {
        "plain.off": ["OFF", "# a comment", f"{len(CORNERS)} {len(FACES)} 0", *body, *faces],
        "modelnet.off": [f"OFF{len(CORNERS)} {len(FACES)} 0", *body, *faces],  # run together
        "colour.off": ["COFF", f"{len(CORNERS)} {len(FACES)} 0",
                       *(b + " 255 0 0 255" for b in body), *(f + " 1 0 0" for f in faces)],
    }
    for name, lines in files.items():
        (tmp_path / name).write_text("\n".join(lines) + "\n")
        v, tris = read_off(str(tmp_path / name))
        np.testing.assert_array_equal(v, CORNERS, err_msg=name)
        np.testing.assert_array_equal(tris, _fan(FACES), err_msg=name)


def test_broken_mesh_files_are_refused_by_name(tmp_path):
    cases = {
        "index.ply": (lambda f: _ply(f, "ascii", faces=FACES + [(0, 1, 8)]), "face index 8"),
        "cloud.ply": (lambda f: f.write_text("ply\nformat ascii 1.0\nelement vertex 1\n"
                                             "property float x\nproperty float y\n"
                                             "property float z\nend_header\n0 0 0\n"),
                      "no faces"),
        "cut.ply": (lambda f: f.write_bytes(
            open(_ply(tmp_path / "whole.ply", "binary_little_endian"), "rb").read()[:-9]),
            "ends inside element 'face'"),
        "nan.ply": (lambda f: _ply(f, "ascii", corners=np.vstack([CORNERS[:-1], [np.nan] * 3])),
                    "non-finite"),
        "format.ply": (lambda f: f.write_text("ply\nformat ebcdic 1.0\nend_header\n"), "ebcdic"),
        "short.off": (lambda f: f.write_text("OFF\n8 7 0\n0 0 0\n"), "says 8 vertices"),
        "nope.off": (lambda f: f.write_text("solid box\n"), "not an OFF file"),
    }
    for name, (write, said) in cases.items():
        write(tmp_path / name)
        reader = read_ply if name.endswith(".ply") else read_off
        with pytest.raises(ObjectLoadError, match=said) as e:
            reader(str(tmp_path / name))
        assert name in str(e.value)
        with pytest.raises(ObjectLoadError, match=name):
            to_obj(str(tmp_path / name), str(tmp_path / "out.obj"))
        assert not (tmp_path / "out.obj").exists()


def test_ply_and_off_objects_load_from_a_folder_at_their_size(tmp_path, monkeypatch):
    """A folder of a PLY, an OFF and a GLB file is an object set of three; each loads into
    pybullet (converted, convex-decomposed) at the box's size and orientation at ``--scale
    0.01`` (2 × 3 × 4 cm; the GLB's doubled and turned Z up, 4 × 8 × 6 cm): its bounding
    box stands the same few mm outside the box on every axis (V-HACD's hulls, ≤ 1 mm here,
    and Bullet's margins on a mesh shape)."""
    from hybgrax.sim.bullet import p

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    (tmp_path / "set").mkdir()
    _ply(tmp_path / "set" / "box_a.ply", "binary_little_endian")
    lines = ["OFF", f"{len(CORNERS)} {len(FACES)} 0"]
    lines += [" ".join(f"{c:g}" for c in v) for v in CORNERS]
    lines += [f"{len(f)} " + " ".join(map(str, f)) for f in FACES]
    (tmp_path / "set" / "box_b.off").write_text("\n".join(lines) + "\n")
    _gltf(tmp_path / "set" / "box_c.glb", scene=(0,))  # the box alone, doubled, Y up
    objs = object_set(str(tmp_path / "set"), mesh_scale=0.01)
    assert [o.name for o in objs] == ["box_a", "box_b", "box_c"]
    client = p.connect(p.DIRECT)
    try:
        for o in objs:
            body = load_object(o, client)
            lo, hi = (np.asarray(x) for x in p.getAABB(body, -1, physicsClientId=client))
            over = hi - lo - ([0.04, 0.08, 0.06] if o.name == "box_c" else [0.02, 0.03, 0.04])
            assert np.all((over > 0) & (over < 0.006)), (o.name, over)
            np.testing.assert_allclose(over, over.mean(), atol=1e-3, err_msg=o.name)
    finally:
        p.disconnect(client)


def _obj_spellings(path, relative):
    """The box as an OBJ in the format's other spellings: ``v/vt/vn`` faces, polygons,
    colours after a vertex, and relative (negative) indices if ``relative``."""
    lines = ["mtllib box.mtl", "o box"] + [" ".join(f"{c:g}" for c in v) for v in CORNERS]
    lines = lines[:2] + ["v " + ln + " 0.5 0.5 0.5" for ln in lines[2:]] + ["vt 0 0", "vn 0 0 1"]
    for f in FACES:
        ids = [i - len(CORNERS) if relative else i + 1 for i in f]
        lines.append("f " + " ".join(f"{i}/1/1" for i in ids))
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_an_obj_reads_in_its_other_spellings(tmp_path):
    from hybgrax.sim.mesh_formats import read_obj

    for relative in (False, True):
        v, tris = read_obj(_obj_spellings(tmp_path / "box.obj", relative))
        np.testing.assert_array_equal(v, CORNERS)
        np.testing.assert_array_equal(tris, _fan(FACES))
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n")
    with pytest.raises(ObjectLoadError, match="bad.obj: OBJ line 4"):
        read_obj(str(tmp_path / "bad.obj"))


def test_an_obj_with_relative_indices_is_decomposed_not_left_a_hull(tmp_path, monkeypatch):
    """V-HACD fails on an OBJ whose faces count back from the last vertex (``f -8 -7 -5``,
    valid OBJ, written by some exporters); the loader then fell back to the convex hull with
    a warning, losing every concavity. It now decomposes the mesh rewritten plainly."""
    import warnings

    from hybgrax.sim.bullet import p
    from hybgrax.sim.meshes import convex_decomposition, obj_vertices

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    (tmp_path / "set").mkdir()
    _obj_spellings(tmp_path / "set" / "box.obj", relative=True)
    client = p.connect(p.DIRECT)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # "V-HACD failed; using the mesh's convex hull"
            body = load_object(object_set(str(tmp_path / "set"), mesh_scale=0.01)[0], client)
        visual, col = convex_decomposition(str(tmp_path / "set" / "box.obj"), client)
        assert col is not None and visual != str(tmp_path / "set" / "box.obj")
        np.testing.assert_array_equal(obj_vertices(visual), CORNERS)
        assert body >= 0
    finally:
        p.disconnect(client)



def _gltf(path, binary=True, extensions=(), cut=0, scene=(0, 2)):
    """A glTF 2.0 file written by hand: the box (indexed, uint16) under a parent node that
    translates and a child that scales by 2, and one triangle of it again (not indexed, in a
    view padded to a 16-byte stride) under a node with a matrix turning 90° about z; plus a
    line primitive, which is no surface. Returns the vertices the reader must give: the
    scene's frame turned from +Y up to +Z up."""
    import base64
    import json

    box_v = CORNERS.astype("<f4")
    box_i = _fan(FACES).astype("<u2")
    tri = box_v[:3]
    padded = np.zeros((3, 4), "<f4")
    padded[:, :3] = tri
    blobs = [box_v.tobytes(), box_i.tobytes(), padded.tobytes()]
    offsets = np.cumsum([0] + [len(b) for b in blobs])
    bin_ = b"".join(blobs)
    bin_ = bin_[:len(bin_) - cut] if cut else bin_
    views = [dict(buffer=0, byteOffset=int(offsets[0]), byteLength=len(blobs[0])),
             dict(buffer=0, byteOffset=int(offsets[1]), byteLength=len(blobs[1])),
             dict(buffer=0, byteOffset=int(offsets[2]), byteLength=len(blobs[2]), byteStride=16)]
    acc = [dict(bufferView=0, componentType=5126, count=8, type="VEC3"),
           dict(bufferView=1, componentType=5123, count=len(box_i) * 3, type="SCALAR"),
           dict(bufferView=2, componentType=5126, count=3, type="VEC3")]
    turn = np.array([[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0.5, 0, 0, 1]], float)  # cols
    doc = dict(asset=dict(version="2.0"), scene=0, scenes=[dict(nodes=list(scene))],
               nodes=[dict(translation=[1, 2, 3], children=[1]), dict(scale=[2, 2, 2], mesh=0),
                      dict(matrix=turn.ravel().tolist(), mesh=1)],
               meshes=[dict(primitives=[dict(attributes=dict(POSITION=0), indices=1)]),
                       dict(primitives=[dict(attributes=dict(POSITION=2)),
                                        dict(attributes=dict(POSITION=2), mode=1)])],
               accessors=acc, bufferViews=views, buffers=[dict(byteLength=len(bin_))])
    if extensions:
        doc["extensionsUsed"] = list(extensions)
    if binary:
        js = json.dumps(doc).encode()
        js += b" " * (-len(js) % 4)
        bin_ += b"\0" * (-len(bin_) % 4)
        body = (struct.pack("<II", len(js), 0x4E4F534A) + js
                + struct.pack("<II", len(bin_), 0x004E4942) + bin_)
        path.write_bytes(b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body)
    else:
        doc["buffers"][0]["uri"] = ("data:application/octet-stream;base64,"
                                    + base64.b64encode(bin_).decode())
        path.write_text(json.dumps(doc))
    y_up = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
    box_world = (CORNERS * 2 + [1, 2, 3]) @ y_up.T
    tri_world = (tri.astype(float) @ turn[:3, :3] + turn[3, :3]) @ y_up.T  # row vectors
    return str(path), np.vstack([box_world, tri_world])


def test_a_gltf_model_reads_in_its_scene_frame_z_up(tmp_path):
    from hybgrax.sim.mesh_formats import read_gltf

    for name, binary in (("m.glb", True), ("m.gltf", False)):
        path, want = _gltf(tmp_path / name, binary)
        v, tris = read_gltf(path)
        np.testing.assert_allclose(v, want, atol=1e-6, err_msg=name)
        np.testing.assert_array_equal(tris, np.vstack([_fan(FACES), [[8, 9, 10]]]))


def test_broken_or_compressed_gltf_is_refused_by_name(tmp_path):
    from hybgrax.sim.mesh_formats import read_gltf

    cases = {
        "draco.glb": (dict(extensions=["KHR_draco_mesh_compression"]), "compressed"),
        "cut.glb": (dict(cut=40), "runs past its buffer"),
    }
    for name, (kw, said) in cases.items():
        path, _ = _gltf(tmp_path / name, **kw)
        with pytest.raises(ObjectLoadError, match=said) as e:
            read_gltf(path)
        assert name in str(e.value)
    (tmp_path / "v1.gltf").write_text('{"asset": {"version": "1.0"}}')
    (tmp_path / "junk.glb").write_bytes(b"glTF\x02\0\0\0junk")
    for name, said in (("v1.gltf", "not a glTF 2.0"), ("junk.glb", "not a readable glTF")):
        with pytest.raises(ObjectLoadError, match=said):
            read_gltf(str(tmp_path / name))


def test_a_mesh_weighs_its_density_times_its_volume(tmp_path, monkeypatch):
    """``--density`` (``ObjectSpec.density``): the mass is the density times the volume of
    the convex decomposition at the mesh's scale, 1000 kg/m³ × 24 cm³ for the 2 × 3 × 4 cm
    box (V-HACD's hulls stand ≤ 1 mm outside it: within 10 %); without it, ``mass``."""
    from hybgrax.sim.bullet import p
    from hybgrax.sim.objects import folder_objects

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    (tmp_path / "set").mkdir()
    _ply(tmp_path / "set" / "box.ply", "ascii")
    client = p.connect(p.DIRECT)
    try:
        for kw, want, rtol in ((dict(mesh_density=1000.0), 0.024, 0.1),
                               (dict(mesh_density=2700.0), 2.7 * 0.024, 0.1),
                               (dict(mesh_mass=0.3), 0.3, 1e-9)):
            (obj,) = folder_objects(str(tmp_path / "set"), mesh_scale=0.01, **kw)
            body = load_object(obj, client)
            mass = p.getDynamicsInfo(body, -1, physicsClientId=client)[0]
            assert want <= mass <= want * (1 + rtol), (kw, mass)
    finally:
        p.disconnect(client)
    with pytest.raises(ValueError, match="density not negative"):
        folder_objects(str(tmp_path / "set"), mesh_density=-1.0)


def test_a_mesh_too_large_at_its_scale_is_refused_with_the_unit_that_fits(tmp_path,
                                                                           monkeypatch):
    """A mesh file in millimetres or centimetres loaded at ``--scale 1`` is metres wide; the
    size check says which unit makes it a tabletop object and what ``--scale`` that is."""
    from hybgrax.sim.bullet import p

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    (tmp_path / "cm").mkdir()
    _ply(tmp_path / "cm" / "box.ply", "ascii")  # 2 × 3 × 4 units (plus the hull's margin)
    (tmp_path / "mm").mkdir()
    _ply(tmp_path / "mm" / "box.ply", "ascii", corners=CORNERS * 15)  # 3 × 4.5 × 6 cm in mm
    client = p.connect(p.DIRECT)
    try:
        for folder, said in (("cm", "in centimetres \\(4\\.\\d* cm\\), give --scale 0.01$"),
                             ("mm", "in millimetres \\(6\\.?\\d* cm\\), give --scale 0.001$")):
            (obj,) = object_set(str(tmp_path / folder))
            with pytest.raises(ObjectLoadError, match=said):
                load_object(obj, client)
    finally:
        p.disconnect(client)
