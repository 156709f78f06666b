"""End to end: fixture dataset → ``hybgrax label`` → shards, manifest, loader; resume; problems."""

import shutil

import numpy as np
import pytest

from data_fixtures import write_dataset
from hybgrax.cli import main
from hybgrax.data import jacquard as jq
from hybgrax.data.shards import load_patch_set

import strict_json
from strict_json import last_json


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    write_dataset(root, n_objects=3, n_images=2, size=192)
    return root


def _label(dataset, out, *extra):
    return main(["label", "--dataset", str(dataset), "--gripper", "2f", "--out", str(out),
                 "--images-per-shard", "2", "--grid", "coarse", "--no-progress", *extra])


def test_label_end_to_end(dataset, tmp_path, capsys):
    assert _label(dataset, tmp_path / "a", "--json") == 0
    summary = last_json(capsys.readouterr().out)
    assert summary["images_labelled"] == 6 and summary["patches"] == 18
    assert summary["scale"]["kind"] == "metric"  # the fixture writes per-sample intrinsics
    ps = load_patch_set(tmp_path / "a")
    assert len(ps) == 18 and len(ps.manifest["shards"]) == 3
    m = ps.manifest
    assert m["counts"]["patches_no_feasible"] == int(np.sum(~ps.get(range(18))["label_valid"][:, 0]))
    assert m["config"]["gripper"]["name"] == "2f" and m["config"]["grid"]["name"] == "coarse"
    assert m["config"]["q_params"]["r1"] == 50.0 and m["images"][0] == "obj000/0"
    b = ps.get([17, 0, 5])
    assert b["rgb"].shape == (3, 64, 64, 3) and b["rgb"].dtype == np.uint8
    assert b["feasible"].shape == (3, 18, 6) and b["label_theta"].shape == (3, 10)
    assert b["mask_gt"].dtype == bool and b["mask"].dtype == bool
    np.testing.assert_array_equal(b["image"], [5, 0, 1])
    # Loader: one epoch covers every patch once, shuffled deterministically.
    seen = np.concatenate([x["image"] for x in ps.batches(4, fields=["image"], seed=1)])
    assert len(seen) == 18 and sorted(seen.tolist()) == sorted(ps.get(range(18))["image"].tolist())
    again = np.concatenate([x["image"] for x in ps.batches(4, fields=["image"], seed=1)])
    np.testing.assert_array_equal(seen, again)
    assert [len(x["image"]) for x in ps.batches(4, fields=["image"], drop_last=True)] == [4] * 4
    # Memory-mapped, not loaded.
    assert isinstance(ps.shard_array(0, "depth"), np.memmap)

    # Same data, same config: same content hash in a fresh folder; resume skips done shards.
    assert _label(dataset, tmp_path / "b", "--json") == 0
    s2 = last_json(capsys.readouterr().out)
    assert s2["content_hash"] == summary["content_hash"]
    shutil.rmtree(tmp_path / "b" / "shard-00001")
    assert _label(dataset, tmp_path / "b", "--json") == 0
    s3 = last_json(capsys.readouterr().out)
    assert s3["new_shards"] == 1 and s3["content_hash"] == summary["content_hash"]
    # A truncated shard file is noticed on resume and relabelled (it used to be trusted: same
    # content hash, and training failed later naming no file); the loader names the file.
    f = tmp_path / "b" / "shard-00002" / "depth.npy"
    f.write_bytes(f.read_bytes()[:-100])
    with pytest.raises(ValueError, match="shard-00002/depth.npy.*truncated"):
        load_patch_set(tmp_path / "b").shard_array(2, "depth")
    capsys.readouterr()
    assert _label(dataset, tmp_path / "b", "--json") == 0
    out, err = capsys.readouterr()
    s3 = strict_json.loads(out.strip().splitlines()[-1])
    assert s3["new_shards"] == 1 and s3["content_hash"] == summary["content_hash"]
    assert "relabelling shard 2" in err and "depth.npy is truncated" in err
    # Another config in the same folder is refused.
    assert _label(dataset, tmp_path / "b", "--label-mask", "gt") == 2
    assert "another config" in capsys.readouterr().err
    # ... and gives another hash elsewhere.
    assert _label(dataset, tmp_path / "c", "--label-mask", "gt", "--json") == 0
    s4 = last_json(capsys.readouterr().out)
    assert s4["content_hash"] != summary["content_hash"]


def test_problems_are_reported(dataset, tmp_path, capsys):
    root = tmp_path / "ds"
    shutil.copytree(dataset, root)
    jq.sample_path(root, "obj001", 0, "mask.png").unlink()
    jq.sample_path(root, "obj002", 1, "grasps.txt").write_text("1;2;3;4;5\n1;2;3\n")
    assert _label(root, tmp_path / "o") == 0
    out = capsys.readouterr().out
    assert "skipped obj001/0: missing mask.png" in out
    assert "1_obj002_grasps.txt:2:" in out
    assert "12 patches from 4 images (2 skipped" in out
    m = load_patch_set(tmp_path / "o").manifest
    assert [p[0] for p in m["problems"]] == ["obj001/0", "obj002/1"]
    assert _label(root, tmp_path / "s", "--strict") == 2
    assert "obj001/0: missing mask.png" in capsys.readouterr().err


def test_span_rule_without_camera(tmp_path, capsys):
    root = tmp_path / "ds"
    write_dataset(root, n_objects=1, n_images=1, size=128, camera=False)
    assert _label(root, tmp_path / "o", "--span", "100", "--json") == 0
    s = last_json(capsys.readouterr().out)
    assert s["scale"] == {"kind": "span", "span": 100.0, "px_per_m": None}
    np.testing.assert_allclose(load_patch_set(tmp_path / "o").get([0])["scale"], 100 / 64)
    assert _label(root, tmp_path / "p", "--scale", "metric") == 3  # every image skipped
    out = capsys.readouterr()
    assert "camera intrinsics" in out.out  # reported per image
    assert out.err.strip().splitlines()[-1] == (
        f"hybgrax label: no patch written: all 1 image(s) of {root} were skipped (reasons "
        f"under 'skipped')")


@pytest.mark.slow
def test_two_workers_same_hash(dataset, tmp_path, capsys):
    assert _label(dataset, tmp_path / "one", "--json") == 0
    h1 = last_json(capsys.readouterr().out)["content_hash"]
    assert _label(dataset, tmp_path / "two", "--json", "--workers", "2") == 0
    h2 = last_json(capsys.readouterr().out)["content_hash"]
    assert h1 == h2


def test_patch_set_feeds_drlr_mask_loader(dataset, tmp_path):
    from hybgrax.rl.io import load_mask_set

    assert _label(dataset, tmp_path / "p") == 0
    ps = load_patch_set(tmp_path / "p")
    ref = ps.get(range(len(ps)))
    ms = load_mask_set(str(tmp_path / "p"), "2f")
    assert (ms.masks == ref["mask"]).all()
    np.testing.assert_array_equal(ms.label_thetas, ref["label_theta"])
    assert (ms.label_valid == ref["label_valid"]).all()
    assert load_mask_set(str(tmp_path / "p"), "3f-v1").label_thetas is None


def test_gadanext_loader_shares_images_across_grippers(dataset, tmp_path):
    from hybgrax.train.gadanext import load_patch_dirs

    for g in ("2f", "3f-v1"):
        assert main(["label", "--dataset", str(dataset), "--gripper", g, "--out",
                     str(tmp_path / g), "--images-per-shard", "2", "--no-progress"]) == 0
    both = load_patch_dirs([tmp_path / "2f", tmp_path / "3f-v1"])
    assert len(both) == 36 and both.rgb.shape[0] == 18  # one copy of the 18 patches
    for gi, g in enumerate(("2f", "3f-v1")):
        alone = load_patch_dirs([tmp_path / g])
        assert alone.rows is None
        sel = np.nonzero(both.gripper == gi)[0]
        a, b = both.take(sel), alone.take(np.arange(len(alone)))
        for k in ("rgb", "depth", "positives", "valid"):
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        np.testing.assert_array_equal(both.masks(sel), alone.mask)
    ref = load_patch_set(tmp_path / "3f-v1").get(range(18), ["label_index"])["label_index"]
    np.testing.assert_array_equal(both.positives[18:], ref)


def test_mask_set_subsample_is_evenly_spaced(dataset, tmp_path):
    from hybgrax.rl.io import load_mask_set

    assert _label(dataset, tmp_path / "p") == 0
    ms = load_mask_set(str(tmp_path / "p"), "2f")
    sub = ms.subsample(5)
    idx = [0, 4, 8, 13, 17]  # linspace(0, 17, 5) rounded
    assert (sub.masks == ms.masks[idx]).all()
    np.testing.assert_array_equal(sub.label_widths, ms.label_widths[idx])
    assert ms.subsample(None) is ms and ms.subsample(18) is ms
    with pytest.raises(ValueError):
        ms.subsample(1)
