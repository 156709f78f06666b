"""The Jacquard-like look of synthetic data (hybgrax.data.looks, SynthConfig(look="jacquard"))."""

import json
import math

import numpy as np
import pytest

from hybgrax.data.jacquard import read_camera, read_sample, scan
from hybgrax.data.looks import BACKGROUNDS, background, render_look, sample_look
from hybgrax.data.synth import FULL_SIZE_M, SynthConfig, full_size, split_objects, synthesize
from hybgrax.sim.meshes import obj_vertices, urdf_mesh
from hybgrax.sim.objects import ObjectSpec, random_objects, write_box_urdf

import strict_json


TINY = dict(candidates=8, image_size=160, named=False)


def test_sample_look_is_seeded_and_covers_every_background():
    a = [sample_look(np.random.default_rng(s)) for s in range(60)]
    assert a[7] == sample_look(np.random.default_rng(7))
    assert {d["background"] for d in a} == set(BACKGROUNDS)
    json.dumps(a)  # recordable as it is
    for d in a[:8]:
        img = background(d, 48)
        assert img.shape == (48, 48, 3) and img.dtype == np.float32
        assert 0 <= img.min() and img.max() <= 1
        np.testing.assert_array_equal(img, background(d, 48))
        assert 0.3 <= d["ambient"] + d["diffuse"] and d["light"][2] >= math.sin(
            math.radians(40)) - 1e-9


def test_full_size_scales_random_urdfs_to_the_stated_range():
    rng = np.random.default_rng(0)
    for obj in random_objects("val")[:5]:
        big = full_size(obj, rng)
        mesh, scale, _, _ = urdf_mesh(obj.path)  # the extent from the files, by hand
        ext = np.ptp(obj_vertices(mesh) * np.asarray(scale), axis=0).max() * big.scale
        assert FULL_SIZE_M[0] - 1e-9 <= ext <= FULL_SIZE_M[1] + 1e-9
    other = ObjectSpec(name="x", path="x.urdf", scale=2.0)
    assert 1.8 <= full_size(other, rng).scale <= 2.2


def test_jacquard_look_adds_the_household_split_that_matches():
    names = lambda split, look: {o.name for o in split_objects(split, False, look)}  # noqa
    assert names("train", "plain") < names("train", "jacquard")
    extra = {s: names(s, "jacquard") - names(s, "plain") for s in ("train", "val", "test")}
    assert {n.rsplit("_", 1)[1] for n in extra["val"]} == {"0", "1", "2"}  # dev instances
    assert {n.rsplit("_", 1)[1] for n in extra["test"]} == {"3", "4", "5"}
    assert min(int(n.rsplit("_", 1)[1]) for n in extra["train"]) == 6
    with pytest.raises(ValueError, match="look"):
        SynthConfig(look="kitchen")


def test_shadow_falls_away_from_the_light(tmp_path):
    """A box lit from +x (image right): the floor left of it is darker than right of it."""
    from hybgrax.sim.camera import Camera
    from hybgrax.sim.trials import Scene, SimParams

    cam = Camera(size=96, px_per_m=500.0, height=1.0, near=0.5, far=1.1)
    scene = Scene(SimParams(camera=cam, drop_region=0.0))
    try:
        box = ObjectSpec(name="box", path=write_box_urdf(str(tmp_path / "b.urdf"),
                                                         (0.04, 0.04, 0.06)))
        obs = scene.setup([box], seed=0)
        look = sample_look(np.random.default_rng(0))
        look.update(background="solid", base=[0.6, 0.6, 0.6], light=[1.0, 0.0, 1.0],
                    shadow=0.4, shadow_sigma=1.5, noise=0.0, brightness=1.0, contrast=1.0)
        rgb = render_look(look, cam, scene.client, scene.plane, scene.objects, obs.frame.seg,
                          obs.frame.height)
    finally:
        scene.close()
    assert rgb.shape == (96, 96, 3) and rgb.dtype == np.uint8
    rows, cols = np.nonzero(obs.frame.seg == obs.target)
    r = slice(rows.min() + 3, rows.max() - 2)
    left = rgb[r, cols.min() - 8:cols.min() - 2].mean()
    right = rgb[r, cols.max() + 3:cols.max() + 9].mean()
    # tan(45°) · 6 cm = 30 px of shadow to the left; the far floor is the unshadowed level
    assert left < 0.75 * right, (left, right)
    assert abs(right - rgb[:5, :5].mean()) < 3
    tint = rgb[rows, cols].astype(float).mean(0)  # the object wears look["object_rgb"]
    want = np.asarray(look["object_rgb"])
    assert np.corrcoef(tint, want)[0, 1] > 0.9 or np.ptp(want) < 0.05


def test_synth_jacquard_look_end_to_end(tmp_path):
    cfg = SynthConfig(split="val", seed=1, look="jacquard", **TINY)
    a = synthesize(tmp_path / "a", 2, cfg)
    synthesize(tmp_path / "b", 2, cfg)
    assert a["scenes"] == 2 and a["failed"] == 0
    assert read_camera(tmp_path / "a").extra["look"] == "jacquard"
    plain = synthesize(tmp_path / "p", 2, SynthConfig(split="val", seed=1, **TINY))
    assert plain["scenes"] == 2
    objs = {o.name: (i, o) for i, o in enumerate(split_objects("val", False, "jacquard"))}
    for ref, pref in zip(scan(tmp_path / "a"), scan(tmp_path / "p")):
        for suffix in ("RGB.png", "stereo_depth.tiff", "grasps.txt"):  # deterministic
            assert ref.path(suffix).read_bytes() == (
                tmp_path / "b" / ref.path(suffix).relative_to(tmp_path / "a")).read_bytes()
        s, sp = read_sample(tmp_path / "a", ref), read_sample(tmp_path / "p", pref)
        assert s.object_id == sp.object_id
        i, obj = objs[s.object_id]  # scene i's seed: seed · 1_000_003 + i (synth's rule)
        big = full_size(obj, np.random.default_rng([1 * 1_000_003 + i, 11]))
        ratio = s.mask.sum() / sp.mask.sum()  # same drop pose: area ∝ scale²
        assert 0.6 < ratio / (big.scale / obj.scale) ** 2 < 1.6, (ratio, big.scale, obj.scale)
        st = s.stereo_depth
        assert not np.isnan(st).any() and (st == -1).any()  # Jacquard's invalid mark
        assert not (s.rgb == sp.rgb).all(axis=-1)[~s.mask & ~sp.mask].mean() > 0.5
    with pytest.raises(ValueError, match="other settings: look"):
        synthesize(tmp_path / "p", 2, cfg)


def test_a_folder_from_before_the_look_field_resumes_as_plain(tmp_path):
    cfg = SynthConfig(split="val", seed=1, **TINY)
    synthesize(tmp_path, 1, cfg)
    path = tmp_path / "synth.json"
    old = strict_json.loads(path.read_text())
    del old["look"]
    path.write_text(json.dumps(old))
    assert synthesize(tmp_path, 1, cfg)["skipped"] == 1
    with pytest.raises(ValueError, match="look"):
        synthesize(tmp_path, 1, SynthConfig(split="val", seed=1, look="jacquard", **TINY))
