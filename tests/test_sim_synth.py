"""hybgrax.data.synth: pybullet scenes in Jacquard's layout with physics-verified labels."""

import json
import math

import cv2
import numpy as np
import pytest

from hybgrax.data.jacquard import read_camera, read_sample, scan
from hybgrax.data.synth import (SynthConfig, antipodal_candidates, split_objects, stereo_depth,
                                synthesize)
from hybgrax.sim.objects import NAMED_OBJECTS

import strict_json
from strict_json import last_json


TINY = dict(candidates=8, image_size=160)


def test_split_objects_are_disjoint_and_named_ids_follow_the_rule():
    sets = {s: {o.name for o in split_objects(s)} for s in ("train", "val", "test")}
    assert not (sets["train"] & sets["val"]) and not (sets["train"] & sets["test"])
    assert not (sets["val"] & sets["test"])
    assert sum(len(v) for v in sets.values()) == 1000 + len(NAMED_OBJECTS)
    named = list(NAMED_OBJECTS)
    assert set(named[:8]) <= sets["train"] and named[8] in sets["val"]
    assert len(split_objects("test", named=False)) == 100
    with pytest.raises(ValueError):
        split_objects("dev")


def test_antipodal_candidates_on_a_bar():
    mask = np.zeros((120, 120), np.uint8)
    box = cv2.boxPoints(((60, 60), (60, 16), -30.0))  # long axis at 30° CCW as seen
    cv2.fillPoly(mask, [np.int32(np.round(box))], 1)
    c = antipodal_candidates(mask.astype(bool), 30, np.random.default_rng(0), max_chord_px=40)
    assert len(c) >= 20
    # chords shorter than 40 px can only cross the bar: closing axis ⟂ long axis (120° mod 180)
    d = np.abs(((np.degrees(c[:, 2]) - 120.0) + 90) % 180 - 90)
    assert np.all(d <= 31), d
    assert np.all(np.abs(c[:, 3] * np.cos(np.radians(d)) - 16) <= 3)
    rows, cols = c[:, 1].astype(int), c[:, 0].astype(int)
    assert mask[rows, cols].all()  # centres on the object


def test_stereo_noise_model():
    d = np.full((100, 100), 1.0, np.float32)
    d[40:60, 40:60] = 0.95
    s = stereo_depth(d, np.random.default_rng(0))
    flat = s[5:35, 5:95]
    assert 0.0010 < np.nanstd(flat) < 0.0022  # σ = 1.5 mm at 1 m (1 mm steps)
    edge = np.zeros_like(d, bool)
    edge[39:41, 40:60] = True
    assert 0.25 < np.isnan(s[edge]).mean() < 0.75
    assert np.isnan(flat).mean() < 0.02
    assert np.array_equal(s, stereo_depth(d, np.random.default_rng(0)), equal_nan=True)


def test_synth_is_deterministic_resumable_and_shardable(tmp_path):
    cfg = SynthConfig(split="val", seed=3, named=False, **TINY)
    a = synthesize(tmp_path / "a", 2, cfg)
    synthesize(tmp_path / "b", 2, cfg)
    assert a["scenes"] == 2 and a["failed"] == 0 and a["median_grasps"] > 0
    for ref in scan(tmp_path / "a"):
        for suffix in ("RGB.png", "perfect_depth.tiff", "stereo_depth.tiff", "mask.png",
                       "grasps.txt"):
            assert ref.path(suffix).read_bytes() == (
                tmp_path / "b" / ref.path(suffix).relative_to(tmp_path / "a")).read_bytes()
    again = synthesize(tmp_path / "a", 2, cfg)
    assert again["skipped"] == 2 and again["scenes"] == 0
    s0 = synthesize(tmp_path / "c", 2, cfg, shard=(0, 2))
    s1 = synthesize(tmp_path / "c", 2, cfg, shard=(1, 2))
    assert s0["scenes"] == s1["scenes"] == 1
    keys = lambda root: [(r.key, r.missing) for r in scan(root)]  # noqa: E731
    assert keys(tmp_path / "c") == keys(tmp_path / "a")
    other = synthesize(tmp_path / "d", 1, SynthConfig(split="val", seed=4, named=False, **TINY))
    assert other["scenes"] == 1
    first = scan(tmp_path / "a")[0]
    assert (first.path("grasps.txt").read_bytes()
            != (tmp_path / "d" / first.path("grasps.txt").relative_to(tmp_path / "a"))
            .read_bytes())
    with pytest.raises(ValueError):
        synthesize(tmp_path / "e", 2, cfg, shard=(2, 2))
    import dataclasses  # resuming with other settings would mix scenes: refused, nothing made
    for change in (dict(seed=4), dict(image_size=TINY.get("image_size", 224) + 32)):
        with pytest.raises(ValueError, match=f"other settings: {next(iter(change))}"):
            synthesize(tmp_path / "a", 3, dataclasses.replace(cfg, **change))
    assert len(scan(tmp_path / "a")) == 2


def test_synth_sample_contents_and_label_end_to_end(tmp_path):
    out = tmp_path / "data"
    synthesize(out, 2, SynthConfig(split="test", seed=0, named=False, **TINY))
    cam = read_camera(out)
    assert cam.fx == 500.0 and cam.width == 160 and cam.cx == 80 and cam.cy == 79
    refs = scan(out)
    assert len(refs) == 2 and all(not r.missing for r in refs)
    s = read_sample(out, refs[0])
    assert s.rgb.shape == (160, 160, 3) and s.mask.any()
    table = np.median(s.perfect_depth[~s.mask])
    assert abs(table - 1.0) < 1e-3 and s.perfect_depth[s.mask].min() < 0.99
    g = s.grasps
    assert len(g) > 0 and np.all(s.mask[g.y.astype(int), g.x.astype(int)])
    assert set(np.round(g.jaw).astype(int)) <= {5, 10, 15}
    from hybgrax.commands.data import run_label
    import argparse
    args = argparse.Namespace(dataset=str(out), format="jacquard", gripper="3f-v1",
                              out=str(tmp_path / "patches"), workers=1, grid="train",
                              depth="perfect", label_mask="depth", scale="auto", span=None,
                              images_per_shard=32, strict=False, json=True, no_progress=True,
                              q="labels", margin=None, no_level=False)
    assert run_label(args) == 0
    manifest = strict_json.loads((tmp_path / "patches" / "manifest.json").read_text())
    assert manifest["counts"]["patches"] > 0
    assert "metric" in json.dumps(manifest["config"]["scale"])


def test_cli_synth(tmp_path, capsys):
    from hybgrax.cli import main
    assert main(["synth", "--out", str(tmp_path), "--scenes", "1", "--split", "val",
                 "--candidates", "4", "--size", "128", "--no-named", "--json"]) == 0
    d = last_json(capsys.readouterr().out)
    assert d["scenes"] == 1 and d["split"] == "val"
    assert main(["synth", "--out", str(tmp_path), "--scenes", "1", "--shard", "x"]) == 2
    assert math.isfinite(d["wall_s"])


def test_cli_synth_opening_margin_sets_the_labels_opening(tmp_path, capsys):
    """``--opening-margin M``: the same candidates (same seed) are verified and written at
    chord + M; at 4 mm every label that holds is the default's (chord + 2 cm) less 8 px
    (16 mm at 500 px/m). A folder made with another margin is not resumed with this one;
    a margin outside [0, 0.1] m is refused."""
    from hybgrax.cli import main

    base = ["--scenes", "1", "--split", "val", "--candidates", "8", "--size", "128",
            "--no-named", "--json"]
    wide, tight = tmp_path / "wide", tmp_path / "tight"
    assert main(["synth", "--out", str(wide)] + base) == 0
    assert main(["synth", "--out", str(tight), "--opening-margin", "0.004"] + base) == 0
    capsys.readouterr()
    (ref,) = scan(wide)
    gw = read_sample(wide, ref, parts=()).grasps.as_array()
    gt = read_sample(tight, scan(tight)[0], parts=()).grasps.as_array()
    assert len(gw) and len(gt)
    both = 0
    for x, y, th, w, jaw in gt:
        same = gw[(gw[:, 0] == x) & (gw[:, 1] == y) & (gw[:, 2] == th) & (gw[:, 4] == jaw)]
        if len(same):  # a candidate that held at both openings
            both += 1
            np.testing.assert_allclose(same[:, 3], w + 8.0, atol=1e-3)
    assert both >= 1
    assert main(["synth", "--out", str(tight)] + base) == 2
    assert "opening_margin 0.004 (now 0.02)" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path / "x"), "--opening-margin", "0.5"] + base) == 2
    with pytest.raises(ValueError, match="opening_margin"):
        SynthConfig(opening_margin=float("nan"))
