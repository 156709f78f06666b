"""MJCF objects (``hybgrax.sim.mjcf``): hand-written models whose convex parts are worked out
here in NumPy (boxes by their corners, a capsule from ``fromto``, a mesh geom at a scale and
a pose), loaded into pybullet at that size and the model's own mass; a folder holds them
without listing their meshes as objects; broken models are refused by name."""

import os
import warnings

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="MJCF objects are read by MuJoCo (hybgrax[mjcf]; in "
                    "the test extras)")

from hybgrax.sim.mjcf import is_mjcf, mjcf_obj, mjcf_parts  # noqa: E402
from hybgrax.sim.objects import ObjectLoadError, load_object, object_set  # noqa: E402

# a ring-with-handle shape as robosuite's nuts are built: two boxes (one turned 90° about z by
# a default class, in degrees, MuJoCo's default unit), a capsule given by its end points, a
# visual-only copy that must be left out, and a material whose texture file is absent
NUT = """<?xml version="1.0"?>
<!-- a comment before the root -->
<mujoco model="nut">
  <asset>
    <texture name="t" type="2d" file="../textures/absent.png"/>
    <material name="m" texture="t"/>
  </asset>
  <default>
    <default class="bar"><geom type="box" size="0.03 0.01 0.01" density="500"/></default>
  </default>
  <worldbody>
    <body name="object" pos="0.1 0 0">
      <geom class="bar" pos="0 0.02 0" material="m"/>
      <geom class="bar" pos="0.02 0 0" axisangle="0 0 1 90"/>
      <geom type="capsule" fromto="-0.04 0 0 -0.04 0 0.03" size="0.005" density="1000"/>
      <geom class="bar" pos="0 0.02 0" contype="0" conaffinity="0" group="1"/>
    </body>
  </worldbody>
</mujoco>
"""


def _box(pos, half, turned=False):
    h = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    if turned:  # 90° about z: (x, y) → (−y, x)
        h = h[:, [1, 0, 2]] * [-1, 1, 1]
    return h + pos


def _same_points(a, b, tol=1e-9):
    """Every point of a is one of b and the reverse (order free)."""
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    return d.min(1).max() < tol and d.min(0).max() < tol


def test_an_mjcf_model_is_its_colliding_geoms_at_their_poses_with_its_own_mass(tmp_path):
    path = tmp_path / "nut.xml"
    path.write_text(NUT)
    assert is_mjcf(str(path))
    parts, mass, _ = mjcf_parts(str(path))
    assert len(parts) == 3  # the visual-only copy is left out
    half = np.array([0.03, 0.01, 0.01])
    assert _same_points(parts[0], _box([0.1, 0.02, 0], half))
    assert _same_points(parts[1], _box([0.12, 0, 0], half, turned=True))
    # the capsule: two balls of 5 mm about (0.06, 0, 0) and (0.06, 0, 0.03), their points on
    # the spheres, the hull's extent the segment plus the radius each way
    cap = parts[2]
    lo, hi = cap.min(0), cap.max(0)
    np.testing.assert_allclose(lo, [0.055, -0.005, -0.005], atol=1e-9)
    np.testing.assert_allclose(hi, [0.065, 0.005, 0.035], atol=1e-9)
    r = np.minimum(np.linalg.norm(cap - [0.06, 0, 0], axis=1),
                   np.linalg.norm(cap - [0.06, 0, 0.03], axis=1))
    np.testing.assert_allclose(r, 0.005, atol=1e-9)
    # mass: MuJoCo's, from every geom's density (the visual box's too, as MuJoCo weighs it)
    box = 0.06 * 0.02 * 0.02 * 500
    capsule = (np.pi * 0.005 ** 2 * 0.03 + 4 / 3 * np.pi * 0.005 ** 3) * 1000
    assert mass == pytest.approx(3 * box + capsule, rel=1e-6)


def test_a_mesh_geom_is_its_scaled_hull_where_the_geom_puts_it(tmp_path):
    """An OBJ tetrahedron-on-a-box (concave across its two parts) named by a <mesh> with a
    scale and ``meshdir``, placed by a geom turned 90° about x, in radians."""
    (tmp_path / "assets").mkdir()
    v = np.array([[0, 0, 0], [2, 0, 0], [0, 3, 0], [0, 0, 4], [2, 3, 4], [1, 1, 1]], float)
    faces = ["f 1 3 2", "f 1 2 4", "f 1 4 3", "f 2 3 4", "f 2 5 4", "f 3 4 5", "f 2 3 5"]
    (tmp_path / "assets" / "piece.obj").write_text(
        "\n".join([f"v {a:g} {b:g} {c:g}" for a, b, c in v] + faces) + "\n")
    (tmp_path / "piece.xml").write_text("""<mujoco model="piece">
  <compiler angle="radian" meshdir="assets"/>
  <asset><mesh name="p" file="piece.obj" scale="0.01 0.01 0.01"/></asset>
  <worldbody><body><geom type="mesh" mesh="p" pos="0 0 0.05" euler="1.5707963267948966 0 0"
    density="800"/></body></worldbody>
</mujoco>""")
    (part,), mass, _ = mjcf_parts(str(tmp_path / "piece.xml"))
    hull_corners = v[:5] * 0.01  # the inner vertex (1, 1, 1) is not on the hull
    rot = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)  # +90° about x
    want = hull_corners @ rot.T + [0, 0, 0.05]
    from scipy.spatial import ConvexHull

    got = part[ConvexHull(part).vertices]
    assert _same_points(got, want, tol=1e-7)
    assert mass > 0


def test_an_mjcf_object_loads_at_its_size_and_mass_from_a_folder_that_holds_its_meshes(
        tmp_path, monkeypatch):
    from hybgrax.sim.bullet import p

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    d = tmp_path / "set"
    (d / "meshes").mkdir(parents=True)
    (d / "meshes" / "block.obj").write_text(
        "".join(f"v {x} {y} {z}\n" for x in (0, 4) for y in (0, 2) for z in (0, 3))
        + "f 1 2 4 3\nf 5 7 8 6\nf 1 5 6 2\nf 3 4 8 7\nf 1 3 7 5\nf 2 6 8 4\n")
    (d / "block.xml").write_text("""<mujoco><compiler meshdir="meshes"/>
  <asset><mesh name="b" file="block.obj" scale="0.01 0.01 0.01"/></asset>
  <worldbody><body><freejoint/><geom type="mesh" mesh="b" mass="0.25"/></body></worldbody>
</mujoco>""")
    (d / "nut.xml").write_text(NUT)
    (d / "notes.xml").write_text("<notes><note>not a model</note></notes>")
    # a URDF beside its own mesh is one object, not two
    (d / "cube.urdf").write_text("""<robot name="c"><link name="l">
  <inertial><mass value="0.2"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0"
   iyz="0"/></inertial>
  <collision><geometry><mesh filename="cube.obj"/></geometry></collision></link></robot>""")
    (d / "cube.obj").write_text((d / "meshes" / "block.obj").read_text())
    objs = object_set(str(d))
    assert [(o.name, o.kind) for o in objs] == [("block", "mjcf"), ("cube", "urdf"),
                                                ("nut", "mjcf")]
    client = p.connect(p.DIRECT)
    try:
        # the bounding box stands Bullet's margins (2 mm a side) outside the part on every
        # axis, and no more: no decomposition inflates it
        body = load_object(objs[0], client)
        lo, hi = p.getAABB(body, physicsClientId=client)
        np.testing.assert_allclose(np.subtract(hi, lo), np.add([0.04, 0.02, 0.03], 0.004),
                                   atol=2e-4)
        assert p.getDynamicsInfo(body, -1, physicsClientId=client)[0] == pytest.approx(0.25)
        body = load_object(objs[2], client)
        lo, hi = p.getAABB(body, physicsClientId=client)
        # x from the capsule's −0.045 to the turned bar's 0.03; y ±0.03; z −0.01 … 0.035; a
        # compound of several parts is reported 1 mm looser a side (its collision is not)
        np.testing.assert_allclose(np.subtract(hi, lo), np.add([0.075, 0.06, 0.045], 0.006),
                                   atol=2e-4)
    finally:
        p.disconnect(client)
    with pytest.raises(ValueError, match="an .xml being MJCF"):
        object_set(str(d / "notes.xml"))


def test_the_parts_file_is_named_by_its_content(tmp_path):
    (tmp_path / "a.xml").write_text(NUT)
    (tmp_path / "b.xml").write_text(NUT.replace('pos="0.02 0 0"', 'pos="0.025 0 0"'))
    a, ma = mjcf_obj(str(tmp_path / "a.xml"), str(tmp_path / "out"))
    a2, _ = mjcf_obj(str(tmp_path / "a.xml"), str(tmp_path / "out"))
    b, _ = mjcf_obj(str(tmp_path / "b.xml"), str(tmp_path / "out"))
    assert a == a2 != b and os.path.isfile(a) and os.path.isfile(b)
    assert open(a).read().count("\no part") + open(a).read().startswith("o part") == 3


@pytest.mark.parametrize("body, said", [
    ('<geom type="box" size="0.01 0.01 0.01" contype="0" conaffinity="0"/>',
     "no geom collides .* a visual-only model"),
    ('<geom name="floor" type="plane" size="1 1 0.1"/><geom type="sphere" size="0.02"/>',
     "geom floor is a plane, which belongs to a scene"),
    ('<geom type="mesh" mesh="gone"/>', "MuJoCo cannot compile it"),
    ('<geom type="box" size="0.01 0.01 0.01" mass="0"/>', "the model has no mass"),
    ('<geom type="box" size="0.01 0.01"', "MuJoCo cannot compile it \\(XML parse error"),
])
def test_broken_mjcf_models_are_refused_by_name(tmp_path, monkeypatch, body, said):
    from hybgrax.sim.bullet import p

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    asset = '<asset><mesh name="gone" file="gone.stl"/></asset>' if "gone" in body else ""
    (tmp_path / "bad.xml").write_text(f"<mujoco>{asset}<worldbody><body>{body}</body>"
                                      f"</worldbody></mujoco>")
    (obj,) = object_set(str(tmp_path / "bad.xml"))
    client = p.connect(p.DIRECT)
    try:
        with pytest.raises(ObjectLoadError, match=f"bad.xml: {said}"):
            load_object(obj, client)
    finally:
        p.disconnect(client)


def test_the_object_is_what_moves_and_its_inner_joints_are_held_rigid(tmp_path):
    """Meta-World's layout: a floor plane and a table fixed to the world, the object on a
    slide joint (its motion in the scene), a lid hinged to it (an inner joint: held rigid,
    with a warning). The floor and table are the scene: left out, their mass too."""
    (tmp_path / "scene.xml").write_text("""<mujoco><worldbody>
  <geom name="floor" type="plane" size="1 1 0.1"/>
  <body name="table"><geom type="box" size="0.5 0.5 0.02" pos="0 0 -0.02" mass="20"/></body>
  <body name="jar" pos="0.1 0.2 0.05"><joint name="slide" type="slide" axis="1 0 0"/>
    <geom type="cylinder" size="0.03 0.05" mass="0.2"/>
    <body name="lid" pos="0 0 0.06"><joint name="lid_hinge" type="hinge" axis="0 1 0"/>
      <geom type="box" size="0.03 0.03 0.005" mass="0.05"/></body>
  </body>
</worldbody></mujoco>""")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        parts, mass, com = mjcf_parts(str(tmp_path / "scene.xml"))
    assert len(parts) == 2 and mass == pytest.approx(0.25)
    # the jar (0.2 kg about its middle, z = 0.05) and the lid (0.05 kg at z = 0.11)
    np.testing.assert_allclose(com, [0.1, 0.2, (0.2 * 0.05 + 0.05 * 0.11) / 0.25], atol=1e-9)
    lo, hi = np.min([q.min(0) for q in parts], 0), np.max([q.max(0) for q in parts], 0)
    np.testing.assert_allclose(lo, [0.07, 0.17, 0.0], atol=1e-9)
    np.testing.assert_allclose(hi, [0.13, 0.23, 0.115], atol=1e-9)
    said = [str(w.message) for w in seen]
    assert any("joints lid_hinge held rigid" in m for m in said) and not any(
        "slide" in m for m in said)
    (tmp_path / "two.xml").write_text("""<mujoco><worldbody>
  <body name="a"><freejoint/><geom type="sphere" size="0.02"/></body>
  <body name="b" pos="0.1 0 0"><freejoint/><geom type="sphere" size="0.02"/></body>
</worldbody></mujoco>""")
    with pytest.raises(ObjectLoadError, match=r"two.xml: 2 bodies move on their own \(a, b\)"):
        mjcf_parts(str(tmp_path / "two.xml"))


def test_a_model_includes_the_file_that_names_its_meshes(tmp_path):
    """The meshes an ``<include>``d file names are the model's too (named, as MuJoCo reads
    them, from the model's folder): its mesh folder is not listed as an object."""
    d = tmp_path / "set"
    (d / "meshes" / "peg").mkdir(parents=True)
    (d / "assets").mkdir()
    (d / "meshes" / "peg" / "peg.stl").write_bytes(b"")  # never read: listing only
    (d / "assets" / "peg_deps.xml").write_text(
        '<mujocoinclude><asset><mesh name="p" file="../set/meshes/peg/peg.stl"/></asset>'
        '</mujocoinclude>')
    (d / "peg.xml").write_text('<mujoco><include file="assets/peg_deps.xml"/><worldbody>'
                               '<body><geom type="mesh" mesh="p"/></body></worldbody></mujoco>')
    assert [(o.name, o.kind) for o in object_set(str(d))] == [("peg", "mjcf")]


def test_an_mjcf_body_turns_about_the_model_s_centre_of_mass(tmp_path, monkeypatch):
    """A hammer-like model: a light handle and a heavy head. The pybullet body's centre of
    mass (its base frame) sits where MuJoCo puts it, 4.3 cm along the handle from the
    solid centroid a bare mesh would get."""
    from hybgrax.sim.bullet import p

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    (tmp_path / "hammer.xml").write_text("""<mujoco><worldbody><body><freejoint/>
  <geom type="box" size="0.1 0.01 0.01" pos="0 0 0" mass="0.1"/>
  <geom type="box" size="0.02 0.03 0.02" pos="0.12 0 0" mass="0.9"/>
</body></worldbody></mujoco>""")
    (obj,) = object_set(str(tmp_path / "hammer.xml"))
    client = p.connect(p.DIRECT)
    try:
        body = load_object(obj, client, position=(0, 0, 0.1))
        lo, hi = (np.asarray(v) for v in p.getAABB(body, -1, physicsClientId=client))
        base = np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=client)[0])
    finally:
        p.disconnect(client)
    com_x = (0.1 * 0 + 0.9 * 0.12) / 1.0  # the model's, from the handle's middle
    # the parts span x from −0.1 to 0.14: their box's middle lies 0.02 − com_x from the COM
    np.testing.assert_allclose((lo + hi) / 2 - base, [0.02 - com_x, 0, 0], atol=1e-6)
    handle, head = 0.2 * 0.02 * 0.02, 0.04 * 0.06 * 0.04  # m³
    solid_x = head * 0.12 / (handle + head)  # what the solid centroid would have been
    assert abs(solid_x - com_x) > 0.04
