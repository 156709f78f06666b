"""URDFs from specs, object sets and the camera of hybgrax.sim."""

import math
import os
import warnings

import numpy as np
import pybullet as p
import pybullet_data
import pytest

from hybgrax.grippers import PRESETS, get_gripper, make_gripper
from hybgrax.render import render_pose
from hybgrax.sim import gripper_urdf as gu
from hybgrax.sim.camera import Camera, crop_world_patch, render
from hybgrax.sim.objects import (NAMED_OBJECTS, ObjectLoadError, folder_objects,
                                 load_object, named_objects, object_set, random_objects, split_of,
                                 stl_to_obj, write_box_urdf)


@pytest.fixture
def client():
    c = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=c)
    p.setTimeStep(1 / 120, physicsClientId=c)
    yield c
    p.disconnect(c)


def _drive(client, g, joints, target, steps=150):
    p.setJointMotorControlArray(g, joints, p.POSITION_CONTROL,
                                targetPositions=[target] * len(joints),
                                forces=[20.0] * len(joints), physicsClientId=client)
    for _ in range(steps):
        p.stepSimulation(physicsClientId=client)
    return np.array([p.getJointState(g, j, physicsClientId=client)[0] for j in joints])


def _inner_face_distance(client, g, spec, j, i):
    """Distance from the gripper centre to finger i's inner face, from the link's world pose."""
    pos, orn = p.getLinkState(g, j, physicsClientId=client)[4:6]
    base, born = p.getBasePositionAndOrientation(g, physicsClientId=client)
    ray = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)[:, 0]  # link x = the ray
    return float(np.dot(np.subtract(pos, base)[:2], ray[:2]))


@pytest.mark.parametrize("name", PRESETS)
def test_preset_urdf_loads_opens_to_width_and_closes(client, name):
    spec = get_gripper(name)
    g = gu.load_gripper_body(spec, client, (0, 0, 0), yaw=0.3)
    fj = gu.finger_joints(spec)
    assert p.getNumJoints(g, physicsClientId=client) == spec.num_fingers + 1
    ppm = float(spec.px_per_m)
    p.resetJointState(g, gu.LIFT_JOINT, 0.3, physicsClientId=client)
    for w_px in (float(spec.width_min) + 3, float(spec.width_max) - 1):
        w = w_px / ppm
        q = _drive(client, g, fj, w / 2)
        faces = [_inner_face_distance(client, g, spec, j, i) for i, j in enumerate(fj)]
        # every inner face is w/2 from the centre: opposed faces are w apart, within 1 mm
        assert np.all(np.abs(2 * q - w) < 1e-3), (name, w, 2 * q)
        assert np.all(np.abs(2 * np.asarray(faces) - w) < 1e-3), (name, w, faces)
    q = _drive(client, g, fj, float(spec.close_distance) / ppm)
    assert np.all(q < float(spec.close_distance) / ppm + 1e-3), (name, q)


def test_urdf_footprint_matches_the_2d_renderer(client):
    """Seen from above, the fingers cover the pixels render_pose says (θ sign, offsets, scale).

    At 0.5 mm per pixel (the 3f-v1 preset scaled ×4) so that edge pixels do not dominate.
    """
    k = 4.0
    base = get_gripper("3f-v1")
    spec = make_gripper([(f.angle_deg, k * f.offset, k * f.length, k * f.thickness)
                         for f in base.fingers()],
                        width_range=(k * float(base.width_min), k * float(base.width_max)),
                        px_per_m=k * float(base.px_per_m), name="3f-v1-x4")
    theta, w_px, size = math.radians(30.0), k * 30.0, 256
    g = gu.load_gripper_body(spec, client, (0, 0, 0), yaw=theta, palm_plate=False)
    p.resetJointState(g, gu.LIFT_JOINT, 0.003, physicsClientId=client)
    for j in gu.finger_joints(spec):
        p.resetJointState(g, j, w_px / float(spec.px_per_m) / 2, physicsClientId=client)
    cam = Camera(size=size, px_per_m=float(spec.px_per_m))
    _, _, _, _, seg = p.getCameraImage(size, size, cam.view_matrix(), cam.projection_matrix(),
                                       renderer=p.ER_TINY_RENDERER,
                                       flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
                                       physicsClientId=client)
    seg = np.asarray(seg).reshape(size, size)
    fingers_seen = ((seg & 0xFFFFFF) == g) & (((seg >> 24) - 1) >= 1)
    grid = crop_world_patch(fingers_seen, cam, 0.0, 0.0, float(spec.px_per_m), size)
    open_mask = np.asarray(render_pose(spec, theta, w_px, size)[0])
    iou = (grid & open_mask).sum() / (grid | open_mask).sum()
    assert iou > 0.93, iou
    mirrored = np.asarray(render_pose(spec, -theta, w_px, size)[0])
    assert (grid & mirrored).sum() / (grid | mirrored).sum() < 0.5


def test_urdf_has_palm_collision_only_when_spec_has_palm():
    with_palm = make_gripper([(0, 0, 8, 10), (180, 0, 8, 10)], palm=((0, 0), (10, 30)))
    assert gu.gripper_urdf(with_palm).count("<collision>") == 3
    assert gu.gripper_urdf(get_gripper("2f")).count("<collision>") == 2
    with pytest.raises(ValueError, match="finger_height"):
        gu.gripper_urdf(get_gripper("2f"), finger_height=0)


def test_split_rule_is_id_mod_10():
    assert [split_of(i) for i in (0, 7, 8, 9, 10, 18, 999)] == [
        "train", "train", "val", "test", "train", "val", "test"]
    sizes = {s: len(random_objects(s)) for s in ("train", "val", "test")}
    assert sizes == {"train": 800, "val": 100, "test": 100}
    assert all(int(o.name[-3:]) % 10 == 9 for o in random_objects("test"))
    assert [o.name for o in object_set("random-val")][:2] == ["random_008", "random_018"]
    with pytest.raises(ValueError):
        split_of(-1)


def test_household_sets_select_families_or_categories_after_a_colon():
    """``household-dev:frame`` is the frame category's dev objects, ``household-test:mug,bowl``
    two families' test objects: subsets of the plain split, by each object's category; an
    unknown or empty selection is a ValueError naming the choices."""
    dev = object_set("household-dev")
    frames = object_set("household-dev:frame")
    assert frames and {o.category for o in frames} == {"household-frame"}
    assert {o.path for o in frames} == {o.path for o in dev if o.category == "household-frame"}
    two = object_set("household-test:mug,bowl")
    assert {o.name.rsplit("_", 1)[0] for o in two} == {"mug", "bowl"}, [o.name for o in two]
    assert {o.path for o in two} <= {o.path for o in object_set("household-test")}
    for bad in ("household-dev:teapot", "household-dev:"):
        with pytest.raises(ValueError, match="families or categories"):
            object_set(bad)


def test_named_objects_exist_and_load(client):
    objs = named_objects()
    assert [o.name for o in objs] == list(NAMED_OBJECTS)
    for o in objs:
        assert os.path.isfile(o.path), o.path
        body = load_object(o, client, (0, 0, 0.2))
        lo, hi = p.getAABB(body, -1, physicsClientId=client)
        assert 0.003 < max(np.subtract(hi, lo)) < 0.2, o.name
    with pytest.raises(ValueError, match="unknown named object"):
        named_objects(["no_such_thing"])


def _seen_over_collision_area(objects, seed):
    """The settled target's mask area over its collision mesh's footprint (convex hull of the
    vertices seen from above), in a fresh ``Scene``."""
    from scipy.spatial import ConvexHull

    from hybgrax.sim.trials import Scene, SimParams

    scene = Scene(SimParams())
    try:
        obs = scene.setup(objects, seed=seed)
        b = obs.target
        area_img = (obs.frame.seg == b).sum() / obs.camera.px_per_m ** 2
        v = np.asarray(p.getMeshData(b, physicsClientId=scene.client)[1])
        pos, orn = p.getBasePositionAndOrientation(b, physicsClientId=scene.client)
        rot = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        return area_img / ConvexHull((v @ rot.T + pos)[:, :2]).volume
    finally:
        scene.close()


def test_random_objects_are_hull_consistent(client):
    """The camera sees what collides: mask area equals the hull's footprint."""
    assert abs(_seen_over_collision_area(random_objects("test")[:1], 3) - 1) < 0.05


def _uv_sphere_obj(path, r=0.02, n=10, stretch=(1.0, 1.0, 1.0)):
    """A UV sphere (radius r m, n rings; axes scaled by ``stretch``: an ellipsoid) as an OBJ."""
    rings = [(math.sin(math.pi * i / n), math.cos(math.pi * i / n)) for i in range(1, n)]
    v = [(0.0, 0.0, r)] + [(r * s * math.cos(2 * math.pi * j / n), r * s * math.sin(
        2 * math.pi * j / n), r * c) for s, c in rings for j in range(n)] + [(0.0, 0.0, -r)]
    ring = lambda i, j: 2 + i * n + j % n  # noqa: E731  (1-based OBJ indices)
    f = [(1, ring(0, j + 1), ring(0, j)) for j in range(n)]
    f += [t for i in range(n - 2) for j in range(n) for t in (
        (ring(i, j), ring(i, j + 1), ring(i + 1, j + 1)), (ring(i, j), ring(i + 1, j + 1),
                                                           ring(i + 1, j)))]
    last = len(v)
    f += [(last, ring(n - 2, j), ring(n - 2, j + 1)) for j in range(n)]
    with open(path, "w") as fh:
        fh.writelines(f"v {a * stretch[0]:.6f} {b * stretch[1]:.6f} {c * stretch[2]:.6f}\n"
                      for a, b, c in v)
        fh.writelines(f"f {a} {c} {b}\n" for a, b, c in f)  # counter-clockwise from outside


def test_a_folder_mesh_is_seen_as_it_collides(tmp_path, monkeypatch):
    """The camera sees a mesh object's collision geometry (its V-HACD hulls): the mask's area
    equals the collision hull's footprint. (With the mesh itself as the visual the mask was
    4.7 % smaller than the footprint on this ball: the hulls stand 1–2 mm outside the mesh,
    and tight grasps hit what the camera never showed.)"""
    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    _uv_sphere_obj(str(tmp_path / "ball.obj"))
    ratio = _seen_over_collision_area(folder_objects(str(tmp_path)), 0)
    assert abs(ratio - 1) < 0.025, ratio


def _box_obj(path, size, low=(0.0, 0.0, 0.0), name=None, append=False):
    """A closed box as OBJ triangles, from ``low`` to ``low + size`` in the file's frame
    (``name``: an ``o`` group, as V-HACD writes its parts)."""
    lo, s = np.asarray(low, float), np.asarray(size, float)
    v = [lo + s * np.array(c) for c in np.ndindex(2, 2, 2)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    mode, first = ("a", 1) if append else ("w", 1), 1
    if append:
        first += sum(1 for line in open(path) if line.startswith("v "))
    with open(path, mode[0]) as fh:
        if name:
            fh.write(f"o {name}\n")
        fh.writelines("v %.9g %.9g %.9g\n" % tuple(x) for x in v)
        for a, b, c, d in quads:
            fh.write(f"f {a + first} {b + first} {c + first}\nf {a + first} {c + first} "
                     f"{d + first}\n")


def test_solid_centroid_weighs_the_parts_by_volume(tmp_path):
    """``meshes.solid_centroid``: a 1 × 1 × 1 box at the origin and a 2 × 1 × 1 one at
    x = 3…5 (two ``o`` parts): the centre of mass is at x = (1 · 0.5 + 2 · 4) / 3."""
    from hybgrax.sim.meshes import solid_centroid

    f = str(tmp_path / "two.obj")
    _box_obj(f, (1, 1, 1), name="convex_0")
    _box_obj(f, (2, 1, 1), low=(3, 0, 0), name="convex_1", append=True)
    np.testing.assert_allclose(solid_centroid(f), [8.5 / 3, 0.5, 0.5], atol=1e-9)
    _box_obj(f, (0.04, 0.02, 0.01), low=(-0.07, 0.0, 0.0))  # one part, no ``o`` line
    np.testing.assert_allclose(solid_centroid(f), [-0.05, 0.01, 0.005], atol=1e-12)


def test_a_folder_mesh_turns_about_its_middle_not_the_files_origin(tmp_path, monkeypatch):
    """A folder mesh's centre of mass is its solid's centroid, not the file's origin
    (``meshes.solid_centroid``; a downloaded mesh's origin is wherever its author put it):
    a 4 cm cube whose file starts at a corner has its centre of mass in its middle,
    ``Scene.setup`` sets it on the table, and a 2f grasp across its middle at the
    pipeline's enclosing height (3 mm above the table) lifts it in every one of 8 scenes, as
    it does the same cube centred in its file. With the centre of mass at the corner, 1 of
    these 8 slipped (3 of seeds 0–39; the pipeline's own grasps, ``hybgrax eval sim``, 4 of
    40)."""
    from hybgrax.sim.trials import Grasp, Scene

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    for name, low in (("corner", (0, 0, 0)), ("centred", (-0.02, -0.02, -0.02))):
        (tmp_path / name).mkdir()
        _box_obj(str(tmp_path / name / "cube.obj"), (0.04, 0.04, 0.04), low=low)
    spec = get_gripper("2f")
    scene = Scene()
    try:
        for name in ("corner", "centred"):
            objs = folder_objects(str(tmp_path / name))
            lifted = []
            for seed in range(8):
                obs = scene.setup(objs, seed, grippers=[spec])
                c = scene.client
                pos, orn = p.getBasePositionAndOrientation(obs.target, physicsClientId=c)
                lo, hi = (np.asarray(v) for v in p.getAABB(obs.target, physicsClientId=c))
                np.testing.assert_allclose(pos[:2], (lo[:2] + hi[:2]) / 2, atol=1e-3)
                assert -0.004 < lo[2] < 0.003, (name, seed, lo)  # on the table, not in it
                yaw = p.getEulerFromQuaternion(orn)[2]
                x, y = obs.target_centroid()
                r = scene.trial(spec, Grasp(x, y, yaw, 0.058), z=0.003)
                lifted.append(r.success)
            assert all(lifted), (name, lifted)
    finally:
        scene.close()


def test_folder_reports_broken_files(tmp_path, client, monkeypatch):
    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    write_box_urdf(str(tmp_path / "good_box.urdf"), (0.04, 0.03, 0.03))
    (tmp_path / "broken.urdf").write_text("<robot><link name='x'>")
    (tmp_path / "empty.obj").write_text("# nothing here\n")
    (tmp_path / "notes.txt").write_text("ignored")
    objs = folder_objects(str(tmp_path), mesh_scale=0.001)
    assert [o.name for o in objs] == ["broken", "empty", "good_box"]
    assert load_object(objs[2], client) >= 0
    for o in objs[:2]:
        with pytest.raises(ObjectLoadError, match=os.path.basename(o.path)):
            load_object(o, client)
    with pytest.raises(ValueError, match="no .urdf"):
        folder_objects(str(tmp_path / "cache"))


def test_an_objects_size_check_does_not_depend_on_the_pose_it_is_dropped_in(tmp_path, client):
    """The 3 mm – 40 cm check reads the body's own extent: a 39 × 20 cm board turned 45° has
    a 42 cm bounding box in the world and was refused at some seeds' yaws (pyvista's toy
    airplane, 2 scenes in 10); now it loads at every yaw, and a 41 cm board at none."""
    from hybgrax.sim.objects import MAX_EXTENT, ObjectSpec

    for length, ok in ((0.39, True), (0.41, False)):
        path = write_box_urdf(str(tmp_path / f"board_{length}.urdf"), (length, 0.2, 0.02))
        spec = ObjectSpec(name="board", path=path, category="board")
        for yaw in (0, 30, 45, 90):
            orn = p.getQuaternionFromEuler((0, 0, np.radians(yaw)))
            if ok:
                body = load_object(spec, client, orientation=orn)
                lo, hi = (np.asarray(v) for v in p.getAABB(body, -1, physicsClientId=client))
                if yaw == 45:  # what the world-frame check read, and refused
                    assert (hi - lo)[:2].max() > MAX_EXTENT
                np.testing.assert_allclose(  # left at the pose it was given
                    p.getBasePositionAndOrientation(body, physicsClientId=client)[1], orn,
                    atol=1e-6)
                p.removeBody(body, physicsClientId=client)
            else:
                with pytest.raises(ObjectLoadError, match="own frame"):
                    load_object(spec, client, orientation=orn)


def test_a_folder_of_per_object_folders_is_read_as_ycb_and_shapenet_lay_them_out(
        tmp_path, client, monkeypatch):
    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    root = tmp_path / "objects"
    for sub in ("google_16k", "poisson", "tsdf"):  # YCB: several scans, the 16k one is meant
        (root / "002_can" / sub).mkdir(parents=True)
        _uv_sphere_obj(str(root / "002_can" / sub / "textured.obj"), r=0.02 if sub ==
                       "google_16k" else 0.03)
    (root / "chair_1" / "models").mkdir(parents=True)  # ShapeNetCore v2
    _uv_sphere_obj(str(root / "chair_1" / "models" / "model_normalized.obj"))
    (root / "box").mkdir()
    write_box_urdf(str(root / "box" / "box.urdf"), (0.04, 0.03, 0.03))
    (root / "two").mkdir()  # undecided: kept, and refused by name when loaded
    for n in ("a.obj", "b.obj"):
        _uv_sphere_obj(str(root / "two" / n))
    (root / "empty").mkdir()
    (root / "notes").mkdir()
    (root / "notes" / "readme.txt").write_text("no object here")
    _uv_sphere_obj(str(root / "loose.obj"))
    (root / "cache").mkdir()
    monkeypatch.setenv("HYBGRAX_CACHE", str(root / "cache"))  # its own cache is no object
    _uv_sphere_obj(str(root / "cache" / "x_vhacd.obj"))
    objs = {o.name: o for o in object_set(str(root))}
    assert sorted(objs) == ["002_can", "box", "chair_1", "loose", "two"]
    assert objs["002_can"].path.endswith(os.path.join("google_16k", "textured.obj"))
    assert objs["chair_1"].path.endswith("model_normalized.obj") and objs["chair_1"].kind == "mesh"
    assert objs["box"].kind == "urdf" and objs["002_can"].category == "002_can"
    assert load_object(objs["box"], client) >= 0
    with pytest.raises(ObjectLoadError, match=r"two: holds several object files \(a.obj, b.obj\)"):
        load_object(objs["two"], client)
    with pytest.raises(ValueError, match="or its subfolders"):
        folder_objects(str(root / "empty"))


def test_stl_mesh_is_converted_and_scaled(tmp_path, client, monkeypatch):
    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    # a 40 mm cube as an ASCII STL, in millimetres
    v = np.array([[x, y, z] for x in (0, 40) for y in (0, 40) for z in (0, 40)], float)
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
             (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    lines = ["solid cube"] + [s for f in faces for s in (
        "facet normal 0 0 0", "outer loop", *[f"vertex {a} {b} {c}" for a, b, c in v[list(f)]],
        "endloop", "endfacet")] + ["endsolid cube"]
    (tmp_path / "cube.stl").write_text("\n".join(lines))
    stl_to_obj(str(tmp_path / "cube.stl"), str(tmp_path / "check.obj"))
    assert sum(line.startswith("f ") for line in open(tmp_path / "check.obj")) == 12
    (obj,) = [o for o in folder_objects(str(tmp_path), mesh_scale=0.001) if o.name == "cube"]
    body = load_object(obj, client, (0, 0, 0.2))
    lo, hi = p.getAABB(body, -1, physicsClientId=client)
    assert np.allclose(np.subtract(hi, lo), 0.04, atol=0.006)


def test_camera_geometry(client):
    cam = Camera()
    col, row = cam.world_to_pixel(0.031, -0.017)
    assert np.allclose(cam.pixel_to_world(col, row), (0.031, -0.017))
    p.loadURDF(f"{pybullet_data.getDataPath()}/plane.urdf", physicsClientId=client)
    box = write_box_urdf(f"/tmp/hybgrax-test-cam-{os.getpid()}.urdf", (0.041, 0.021, 0.03))
    b = p.loadURDF(box, [0.05, -0.03, 0.015], physicsClientId=client)
    f = render(cam, client)
    rows, cols = np.nonzero(f.seg == b)
    x, y = cam.pixel_to_world(cols.mean(), rows.mean())
    assert abs(x - 0.05) < 0.5 / cam.px_per_m and abs(y + 0.03) < 0.5 / cam.px_per_m
    assert abs(np.ptp(cols) + 1 - 20.5) <= 1 and abs(np.ptp(rows) + 1 - 10.5) <= 1  # 2 mm/px
    assert abs(f.height[f.seg == b].mean() - 0.03) < 1e-3
    assert abs(f.height[f.seg != b].max()) < 1e-3
    # crop at another scale: 250 px/m halves the box in the patch
    patch = crop_world_patch(f.seg == b, cam, 0.05, -0.03, 250.0, 64)
    r2, c2 = np.nonzero(patch)
    assert abs(np.ptp(c2) + 1 - 10) <= 1 and abs(c2.mean() - 31.5) <= 0.6


def test_vhacd_crash_falls_back_to_hull_with_a_warning(tmp_path, client, monkeypatch):
    """pybullet 3.2.7's p.vhacd segfaults on random_urdfs/009.obj as it stands; it runs in a
    subprocess, and the mesh rewritten plainly (``mesh_formats.read_obj``) decomposes. A
    V-HACD that crashes on the rewrite too (a segfault, forced here) leaves the convex hull,
    with a warning, and is not retried next time."""
    import shutil

    import hybgrax.sim.meshes as meshes

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    src = os.path.join(pybullet_data.getDataPath(), "random_urdfs", "009", "009.obj")
    shutil.copy(src, tmp_path / "blob.obj")
    (obj,) = folder_objects(str(tmp_path), mesh_scale=0.01)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_object(obj, client, (0, 0, 0.2)) >= 0
    assert list((tmp_path / "cache" / "vhacd").glob("*_vhacd.obj"))
    shutil.rmtree(tmp_path / "cache")
    monkeypatch.setattr(meshes, "VHACD_CODE", "import os, signal; os.kill(os.getpid(), "
                                              "signal.SIGSEGV)")
    with pytest.warns(UserWarning, match="blob.obj: V-HACD failed"):
        body = load_object(obj, client, (0, 0, 0.2))
    assert body >= 0
    assert list((tmp_path / "cache" / "vhacd").glob("*.failed"))  # not retried next time
