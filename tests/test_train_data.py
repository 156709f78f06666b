"""GR-ConvNet's Jacquard loader: resize and centre-crop keep rectangles on the same pixels."""

import numpy as np
import pytest

from data_fixtures import write_dataset
from hybgrax.train.grconvnet import load_jacquard


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("jq")
    samples = write_dataset(root, n_objects=1, n_images=2, size=192)
    return root, samples


def test_resize_scales_rectangles_about_pixel_centres(dataset):
    root, samples = dataset
    d = load_jacquard(root, size=96)
    assert d.rgb.shape == (2, 96, 96, 3) and d.depth.shape == (2, 96, 96)
    for j, s in enumerate(samples):
        g = s.grasps.as_array()
        r = d.rects[j][d.valid[j]]
        assert len(r) == len(g)
        np.testing.assert_allclose(r[:, :2], (g[:, :2] + 0.5) * 0.5 - 0.5, atol=1e-4)
        np.testing.assert_allclose(r[:, 3:], g[:, 3:] * 0.5, atol=1e-4)
        np.testing.assert_allclose(r[:, 2], g[:, 2], atol=1e-6)


def test_every_rectangle_kept_and_stereo_holes_filled(tmp_path):
    """Real Jacquard files hold up to 168 rectangles (all are kept and scored, unless
    ``max_rects`` subsamples them) and mark invalid stereo depth −1 (filled from the
    neighbours like the pipeline's depth, never fed to the network as −1 m)."""
    from data_fixtures import make_sample
    from hybgrax.data.jacquard import JacquardSample
    from hybgrax.data.jacquard_writer import write_sample

    s = make_sample("obj", 0, seed=3, size=96, jaws=tuple(np.linspace(4.0, 20.0, 60)))
    stereo = s.perfect_depth.copy()
    stereo[40:43, 10:13] = -1.0  # a table hole
    write_sample(tmp_path, JacquardSample(**{**s.__dict__, "stereo_depth": stereo}))
    n = len(s.grasps.as_array())
    assert n == 180
    d = load_jacquard(tmp_path, size=96, depth="stereo")
    assert d.rects.shape == (1, n, 5) and d.valid.all()
    assert d.depth.min() > 0.9  # the 1 m table, filled in
    np.testing.assert_allclose(d.depth[0, 40:43, 10:13], s.perfect_depth[40:43, 10:13])
    few = load_jacquard(tmp_path, size=96, depth="stereo", max_rects=64)
    assert few.rects.shape == (1, 64, 5) and few.valid.all()
    np.testing.assert_allclose(few.rects[0], d.rects[0][np.linspace(0, n - 1, 64).astype(int)])
    with pytest.raises(ValueError, match="max_rects"):
        load_jacquard(tmp_path, size=96, max_rects=0)


def test_centre_crop_shifts_rectangles_and_drops_outside(dataset):
    root, _ = dataset
    full, crop = load_jacquard(root, size=96), load_jacquard(root, size=96, crop=48)
    assert crop.rgb.shape == (2, 48, 48, 3)
    np.testing.assert_array_equal(crop.rgb, full.rgb[:, 24:72, 24:72])
    np.testing.assert_array_equal(crop.depth, full.depth[:, 24:72, 24:72])
    for j in range(2):
        r = full.rects[j][full.valid[j]]
        inside = r[np.all((r[:, :2] >= 24) & (r[:, :2] <= 71), axis=1)]
        c = crop.rects[j][crop.valid[j]]
        np.testing.assert_allclose(c[:, :2], inside[:, :2] - 24, atol=1e-5)
        np.testing.assert_allclose(c[:, 2:], inside[:, 2:])
    with pytest.raises(ValueError, match="crop"):
        load_jacquard(root, size=96, crop=50)


def test_min_grasps_leaves_out_images_without_enough_rectangles(tmp_path):
    from data_fixtures import make_sample
    from hybgrax.data.jacquard import Grasps, JacquardSample
    from hybgrax.data.jacquard_writer import write_sample

    full = make_sample("a", 0, seed=1, size=96)
    empty = make_sample("b", 0, seed=2, size=96)
    write_sample(tmp_path, full)
    write_sample(tmp_path, JacquardSample(**{**empty.__dict__,
                                             "grasps": Grasps.from_array(np.zeros((0, 5)))}))
    assert len(load_jacquard(tmp_path, size=96)) == 2  # the default keeps every image
    kept = load_jacquard(tmp_path, size=96, min_grasps=1)
    assert len(kept) == 1 and kept.valid[0].sum() == len(full.grasps.as_array())
    np.testing.assert_array_equal(kept.rgb[0], load_jacquard(tmp_path, size=96).rgb[0])
    with pytest.raises(ValueError, match="≥ 1000 grasps"):
        load_jacquard(tmp_path, size=96, min_grasps=1000)


def test_the_loader_levels_a_tilted_table_as_the_pipeline_does(tmp_path):
    """GR-ConvNet's training depth has the table's plane levelled out, as the pipeline's input
    has (``HybGrasp.network_depth``): a dataset from a tilted camera loads as the level one;
    ``level=False`` keeps the ramp."""
    from hybgrax.data.jacquard import JacquardSample
    from hybgrax.data.jacquard_writer import write_sample

    flat_root, tilt_root = tmp_path / "flat", tmp_path / "tilt"
    for s in write_dataset(flat_root, n_objects=1, n_images=1, size=192):
        ramp = np.float32(0.14) * (0.5 - np.arange(192, dtype=np.float32)[:, None] / 191)
        write_sample(tilt_root, JacquardSample(**{**s.__dict__,
                                                  "perfect_depth": s.perfect_depth + ramp}))
    flat, tilted = load_jacquard(flat_root, size=96), load_jacquard(tilt_root, size=96)
    np.testing.assert_allclose(tilted.depth, flat.depth, atol=5e-4)
    raw = load_jacquard(tilt_root, size=96, level=False)
    assert np.abs(raw.depth - flat.depth).max() > 0.05


def _spoilt_dataset(root):
    """Four samples of one object: 0 complete, 1 without its depth, 2 with a malformed grasps
    line, 3 without its mask and stereo depth (neither is read for training)."""
    samples = write_dataset(root, n_objects=1, n_images=4, size=96)
    oid = samples[0].object_id
    folder = root / oid
    (folder / f"1_{oid}_perfect_depth.tiff").unlink()
    with open(folder / f"2_{oid}_grasps.txt", "a") as f:
        f.write("1;2;garbage\n")
    (folder / f"3_{oid}_mask.png").unlink()
    (folder / f"3_{oid}_stereo_depth.tiff").unlink()
    return samples, oid


def test_unreadable_samples_are_skipped_and_named_or_fail_with_strict(tmp_path):
    """Issue 11's bad input: a sample with a missing depth or a malformed grasps line is
    skipped and named (never silently dropped), ``strict`` fails on it; a sample lacking only
    files the loader does not read is kept."""
    samples, oid = _spoilt_dataset(tmp_path)
    skipped = []
    d = load_jacquard(tmp_path, size=96, skipped=skipped)
    assert len(d) == 2
    np.testing.assert_array_equal(d.rgb[1], samples[3].rgb)  # kept, though mask-less
    assert [k for k, _ in skipped] == [f"{oid}/1", f"{oid}/2"]
    assert "missing perfect_depth.tiff" in skipped[0][1]
    assert "grasps.txt:" in skipped[1][1] and "garbage" in skipped[1][1]
    with pytest.warns(UserWarning, match=f"skipped 2 samples.*{oid}/1: missing"):
        assert len(load_jacquard(tmp_path, size=96)) == 2
    with pytest.raises(FileNotFoundError, match=f"{oid}/1: missing perfect_depth"):
        load_jacquard(tmp_path, size=96, strict=True)
    assert len(load_jacquard(tmp_path, size=96, limit=1, strict=True)) == 1  # 0 is fine
    skipped = []
    assert len(load_jacquard(tmp_path, size=96, depth="stereo", skipped=skipped)) == 2
    assert [k for k, _ in skipped] == [f"{oid}/2", f"{oid}/3"]  # 1 has its stereo depth
    assert "missing stereo_depth.tiff" in skipped[1][1]


def test_a_folder_with_nothing_readable_says_why(tmp_path):
    samples = write_dataset(tmp_path, n_objects=1, n_images=1, size=96)
    oid = samples[0].object_id
    (tmp_path / oid / f"0_{oid}_RGB.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match=f"no readable Jacquard sample.*1 skipped.*{oid}/0.*"
                                         "not a readable image"):
        load_jacquard(tmp_path, size=96, skipped=[])


def test_a_non_square_image_is_skipped_with_its_size(tmp_path):
    from data_fixtures import make_sample
    from hybgrax.data.jacquard import JacquardSample
    from hybgrax.data.jacquard_writer import write_sample

    write_sample(tmp_path, make_sample("sq", 0, seed=1, size=96))
    s = make_sample("wide", 0, seed=2, size=96)
    write_sample(tmp_path, JacquardSample(**{**s.__dict__, **{
        k: np.concatenate([getattr(s, k)] * 2, axis=1)
        for k in ("rgb", "perfect_depth", "stereo_depth", "mask")}}))
    skipped = []
    assert len(load_jacquard(tmp_path, size=96, skipped=skipped)) == 1
    assert skipped == [("wide/0", skipped[0][1])] and "192×96 px is not square" in skipped[0][1]
