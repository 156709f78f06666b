"""predict_pose (coarse-to-fine) against a brute-force reference; localize; crop; CLI errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybgrax import coarse_grid, fine_grid, get_gripper
from hybgrax.models.gadanext import GAdaNext, GAdaNextConfig
from hybgrax.models.grconvnet import GRConvNet, GRConvNetConfig
from hybgrax.models.inference import candidate_masks, localize, predict_pose
from hybgrax.pipeline import crop_patch_jax
from hybgrax.train.gadanext import make_mask_bank
from hybgrax.grids import training_grid

TINY = GAdaNextConfig(dim=8, depths=(1, 1), head_hidden=(16, 8))


@pytest.fixture(scope="module")
def model_and_params():
    m = GAdaNext(TINY)
    v = jax.jit(m.init)(jax.random.key(1, impl="rbg"), jnp.zeros((1, 64, 64, 3), jnp.uint8),
                        jnp.zeros((1, 64, 64)), jnp.zeros((1, 1, 64, 64)))
    return m, v["params"]


def _patches(n, seed=0):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, (n, 64, 64, 3), dtype=np.uint8)
    depth = (0.6 - 0.05 * (rng.random((n, 64, 64)) < 0.3)).astype(np.float32)
    return rgb, depth


@pytest.mark.parametrize("clearance", [0, 2])
def test_predict_pose_matches_brute_force_coarse_to_fine(model_and_params, clearance):
    """Reference: every fine candidate (θ, w) scored by min over (θ, w − 2k), k ≤ clearance,
    each neighbour's logit computed on its own; clearance 0 is the paper's argmax."""
    m, params = model_and_params
    spec = get_gripper("3f-v1")
    rgb, depth = _patches(3)
    pred = jax.device_get(predict_pose(params, rgb, depth, spec, n_centres=2,
                                       clearance=clearance))
    assert pred.theta.shape == (3,)
    apply = jax.jit(lambda r, d, mk: m.apply({"params": params}, r, d, mk))
    th, wd = (np.asarray(v) for v in coarse_grid(spec).flat())
    assert len(th) == 108
    coarse = candidate_masks(spec, th, wd)
    for i in range(3):
        l0 = np.asarray(apply(rgb[i:i + 1], depth[i:i + 1], coarse[None]))[0]
        top = np.argsort(-l0, kind="stable")[:2]
        cand = []
        for j in top:
            g = fine_grid(th[j], wd[j], (-np.inf, np.inf))  # unclipped, neighbours from these
            t, w = (np.asarray(v) for v in g.flat())
            cand += list(zip(t, w))
        t, w_raw = np.array(cand, np.float32).T
        clip = lambda v: np.clip(v, spec.width_min, spec.width_max).astype(np.float32)
        w = clip(w_raw)
        score = lambda tt, ww: np.asarray(apply(rgb[i:i + 1], depth[i:i + 1],
                                                candidate_masks(spec, tt, ww)[None]))[0]
        l1 = score(t, w)
        rule = np.min([score(t, clip(w_raw - 2 * k)) for k in range(clearance + 1)], axis=0)
        b = int(np.argmax(rule))
        np.testing.assert_allclose(pred.theta[i], t[b], atol=1e-6)
        np.testing.assert_allclose(pred.width[i], w[b])
        np.testing.assert_allclose(pred.score[i], 1 / (1 + np.exp(-l1[b])), rtol=1e-4)
        assert pred.coarse_theta[i] == th[top[0]] and pred.coarse_width[i] == wd[top[0]]
    # on the fine lattice: θ a multiple of 5°, w odd within [9, 49]
    deg = np.degrees(pred.theta)
    np.testing.assert_allclose(deg, np.round(deg / 5) * 5, atol=1e-3)
    assert np.all((pred.width >= 9) & (pred.width <= 49) & (pred.width % 2 == 1))
    one = predict_pose(params, rgb[1], depth[1], spec, clearance=clearance)  # unbatched: same
    assert float(one.theta) == pytest.approx(float(pred.theta[1]))
    with pytest.raises(ValueError, match="patches must be"):
        predict_pose(params, rgb[:, :32], depth[:, :32], spec)
    with pytest.raises(ValueError, match="clearance"):
        predict_pose(params, rgb, depth, spec, clearance=-1)


def test_training_bank_and_prediction_masks_agree():
    spec = get_gripper("4f-v2")
    grid = training_grid(spec)
    bank = make_mask_bank([spec], grid)[0].astype(np.float32) / 2
    th, wd = grid.flat()
    np.testing.assert_array_equal(bank, candidate_masks(spec, th, wd))


def test_localize_returns_ranked_grasps_in_image_pixels():
    m = GRConvNet(GRConvNetConfig(channels=4, res_blocks=1))
    v = jax.jit(m.init)(jax.random.key(0, impl="rbg"), jnp.zeros((1, 48, 48, 3)),
                        jnp.zeros((1, 48, 48)))
    rgb = np.random.default_rng(0).integers(0, 255, (2, 48, 48, 3), dtype=np.uint8)
    g = localize(v, rgb, np.full((2, 48, 48), 0.6, np.float32), n=3, threshold=-1e9)
    assert g.x.shape == (2, 3)
    assert np.all(np.diff(np.asarray(g.quality), axis=1) <= 0)  # best first
    assert np.all((np.asarray(g.x) >= 0) & (np.asarray(g.x) < 48))
    assert np.all(np.abs(np.asarray(g.theta)) <= np.pi / 2 + 1e-6)
    with pytest.raises(ValueError, match="batch_stats"):
        localize({"params": v["params"]}, rgb[0], np.zeros((48, 48)))


def test_crop_patch_centres_and_pads():
    """The pipeline's cropper (the label cropper's rule): a box of S pixels whose centre is
    within half a pixel of (x, y), ties rounded up, border pixels repeated."""
    img = np.arange(20 * 30 * 3).reshape(20, 30, 3)
    r = np.asarray(crop_patch_jax(img, 10.0, 5.0, 1.0, 8))
    d = np.asarray(crop_patch_jax(img[..., 0], 10.0, 5.0, 1.0, 8))
    assert r.shape == (8, 8, 3) and d.shape == (8, 8)
    # (S-1)/2 = 3.5: x0 = floor(10 - 3.5 + 0.5) = 7, y0 = floor(5 - 3.5 + 0.5) = 2
    np.testing.assert_array_equal(r[0, 0], img[2, 7])
    np.testing.assert_array_equal(r[4, 4], img[6, 11])
    np.testing.assert_array_equal(d, img[2:10, 7:15, 0])
    r2 = np.asarray(crop_patch_jax(img, 0.0, 0.0, 1.0, 8))
    np.testing.assert_array_equal(r2[0, 0], img[0, 0])  # edge-padded
    # x0 = y0 = floor(0 - 3.5 + 0.5) = -3: patch index j takes image index j - 3
    np.testing.assert_array_equal(r2[3, 3], img[0, 0])
    np.testing.assert_array_equal(r2[4, 5], img[1, 2])


def test_cli_predict_names_the_missing_checkpoint(tmp_path, capsys):
    import cv2

    from hybgrax.cli import main

    cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((40, 40, 3), np.uint8))
    np.save(tmp_path / "d.npy", np.full((40, 40), 0.6, np.float32))
    args = ["predict", "--rgb", str(tmp_path / "rgb.png"), "--depth", str(tmp_path / "d.npy"),
            "--gripper", "2f"]
    assert main(args + ["--grconvnet-ckpt", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "GR-ConvNet checkpoint missing" in err and "nope" in err
    (tmp_path / "gr" / "checkpoints").mkdir(parents=True)
    assert main(args + ["--grconvnet-ckpt", str(tmp_path / "gr"), "--gadanext-ckpt",
                        str(tmp_path / "ga")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"hybgrax predict: error: GAdaNext checkpoint missing: {tmp_path / 'ga'}"
    # a checkpoint of one stage given for another: said so, with the flag it belongs to
    from importlib import resources

    root = resources.files("hybgrax") / "checkpoints"
    assert main(args + ["--gadanext-ckpt", str(root / "drlr" / "2f")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("drlr/2f (it is a DRLR policy folder: give it as --drlr-ckpt)"), err
    assert main(args + ["--drlr-ckpt", str(root / "gadanext")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hybgrax predict: error: DRLR checkpoint missing: ") and \
        err.endswith("gadanext (it is a training workdir: a DRLR policy folder holds "
                     "policy.json, in `hybgrax train drlr`'s WORKDIR/policy)"), err
