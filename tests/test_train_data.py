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
        assert len(r) == min(len(g), 64)
        k = np.linspace(0, len(g) - 1, len(r)).astype(int) if len(g) > 64 else slice(None)
        np.testing.assert_allclose(r[:, :2], (g[k, :2] + 0.5) * 0.5 - 0.5, atol=1e-4)
        np.testing.assert_allclose(r[:, 3:], g[k, 3:] * 0.5, atol=1e-4)
        np.testing.assert_allclose(r[:, 2], g[k, 2], atol=1e-6)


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
