"""GAdaNext and GR-ConvNet: shapes, parameter counts, late fusion, targets ↔ post-processing."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hybgrax import get_gripper, score_candidates, training_grid
from hybgrax.models.gadanext import (GAdaNext, GAdaNextConfig, config_from_params,
                                     count_params, gripper_mask_channel)
from hybgrax.models.grconvnet import (WIDTH_SCALE, GRConvNet, GRConvNetConfig, grasp_targets,
                                      postprocess, rect_mask)
from hybgrax.models.grconvnet import blocked_conv, subpixel_conv_transpose
from hybgrax.models.grconvnet import config_from_params as gr_config
from hybgrax.render import render_pose
from hybgrax.train.grconvnet import augment_maps

TINY = GAdaNextConfig(dim=8, depths=(1, 1), head_hidden=(16, 8))
_targets = jax.jit(grasp_targets, static_argnums=(2, 3))
_post = jax.jit(postprocess, static_argnames=("n", "min_distance"))
_augment = jax.jit(augment_maps)


def _gadanext_count(c: GAdaNextConfig) -> int:
    """Hand count of GAdaNext's parameters (independent of Flax)."""
    p, d = c.patch, c.dim
    stem = lambda cin, cout: p * p * cin * cout + cout + 2 * cout  # conv + LayerNorm
    block = lambda n: c.kernel ** 2 * n + n + 2 * n + (n * c.mlp_ratio * n + c.mlp_ratio * n) \
        + (c.mlp_ratio * n * n + n) + n
    h = c.head_hidden
    n = stem(3, d) + stem(1, d) + c.depths[0] * block(d) + 2 * d + (4 * d * 2 * d + 2 * d)
    n += c.depths[1] * block(2 * d) + (2 * d * d + d)
    n += p * p * h[0] + h[0] + 2 * d + d * h[0]
    n += sum(a * b + b for a, b in zip(h[:-1], h[1:])) + 2 * h[-1] + 1
    return n


def _grconvnet_count(c: GRConvNetConfig) -> int:
    ch = c.channels
    cbn = lambda k, i, o: k * k * i * o + o + 2 * o
    n = cbn(9, 4, ch) + cbn(4, ch, 2 * ch) + cbn(4, 2 * ch, 4 * ch)
    n += c.res_blocks * 2 * cbn(3, 4 * ch, 4 * ch)
    n += cbn(4, 4 * ch, 2 * ch) + cbn(4, 2 * ch, ch) + cbn(9, ch, ch) + (4 * ch * 4 + 4)
    return n


def _init_gadanext(cfg, k=3):
    m = GAdaNext(cfg)
    v = jax.jit(m.init)(jax.random.key(0, impl="rbg"), jnp.zeros((1, 64, 64, 3), jnp.uint8), jnp.zeros((1, 64, 64)),
               jnp.zeros((1, k, 64, 64)))
    return m, v["params"]


@pytest.mark.parametrize("cfg", [GAdaNextConfig(), TINY])
def test_gadanext_shapes_and_param_count(cfg):
    m = GAdaNext(cfg)
    shapes = jax.eval_shape(m.init, jax.random.key(0), jnp.zeros((2, 64, 64, 3), jnp.uint8),
                            jnp.zeros((2, 64, 64)), jnp.zeros((2, 5, 64, 64)))
    assert count_params(shapes["params"]) == _gadanext_count(cfg)
    out = jax.eval_shape(lambda v: m.apply(v, jnp.zeros((2, 64, 64, 3), jnp.uint8),
                                           jnp.zeros((2, 64, 64)), jnp.zeros((2, 5, 64, 64))),
                         shapes)
    assert out.shape == (2, 5) and out.dtype == jnp.float32
    assert config_from_params(shapes) == cfg
    if cfg == GAdaNextConfig():
        assert count_params(shapes["params"]) == 111041  # the docstring's number


@pytest.mark.parametrize("channels,expected", [(32, 1900964), (8, 121772)])
def test_grconvnet_shapes_and_param_count(channels, expected):
    cfg = GRConvNetConfig(channels=channels)
    m = GRConvNet(cfg)
    v = jax.eval_shape(m.init, jax.random.key(0), jnp.zeros((1, 224, 224, 3), jnp.uint8),
                       jnp.zeros((1, 224, 224)))
    assert count_params(v["params"]) == _grconvnet_count(cfg) == expected
    out = jax.eval_shape(lambda v: m.apply(v, jnp.zeros((1, 224, 224, 3), jnp.uint8),
                                           jnp.zeros((1, 224, 224))), v)
    assert {k: o.shape for k, o in out.items()} == {k: (1, 224, 224) for k in
                                                   ("quality", "cos", "sin", "width")}
    assert gr_config(v) == cfg
    with pytest.raises(ValueError, match="multiples of 4"):
        m.apply(v, jnp.zeros((1, 30, 30, 3)), jnp.zeros((1, 30, 30)))


def _independent_scores_and_flops(cfg, seed=0, k=6):
    """GAdaNext(cfg) on random patches: its logits for k candidates scored together, checked
    equal to each candidate scored alone, and a function giving XLA's flop count of scoring
    n candidates on one patch."""
    m, params = _init_gadanext(cfg)
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, (2, 64, 64, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 0.6, (2, 64, 64)).astype(np.float32)
    masks = (rng.random((2, k, 64, 64)) < 0.1).astype(np.float32)
    v = {"params": params}
    all_k = jax.jit(m.apply)(v, rgb, depth, masks)
    one_k = jax.jit(jax.vmap(lambda mk: m.apply(v, rgb, depth, mk[:, None])[:, 0],
                             in_axes=1, out_axes=1))(masks)  # each candidate on its own
    np.testing.assert_allclose(all_k, one_k, rtol=1e-5, atol=1e-5)

    def flops(n):
        f = jax.jit(lambda p, mk: m.apply({"params": p}, rgb[:1], depth[:1], mk))
        ca = f.lower(params, jnp.zeros((1, n, 64, 64))).cost_analysis()
        return (ca[0] if isinstance(ca, list) else ca)["flops"]

    return np.asarray(all_k), params, flops


def test_candidates_scored_independently_and_trunk_runs_once():
    _, _, flops = _independent_scores_and_flops(TINY)

    per_candidate = (flops(17) - flops(1)) / 16
    trunk = flops(1) - per_candidate
    assert 0 < per_candidate < trunk / 2  # K candidates ≠ K trunks


def _paper_count(c: GAdaNextConfig) -> int:
    """Hand count of the paper architecture's parameters: one stem on RGB-D + mask (5
    channels), the same two stages, LayerNorm and a Dense logit on the pooled 2C features."""
    p, d = c.patch, c.dim
    block = lambda n: c.kernel ** 2 * n + n + 2 * n + (n * c.mlp_ratio * n + c.mlp_ratio * n) \
        + (c.mlp_ratio * n * n + n) + n
    n = p * p * 5 * d + d + 2 * d + c.depths[0] * block(d) + 2 * d + (4 * d * 2 * d + 2 * d)
    return n + c.depths[1] * block(2 * d) + 2 * 2 * d + 2 * d + 1


def test_paper_architecture_runs_the_whole_network_per_candidate():
    """arch="paper": the hand-counted parameters, its config read back from them, each
    candidate scored on its own, and K candidates costing K networks (not one trunk)."""
    cfg = GAdaNextConfig(dim=8, depths=(1, 1), arch="paper")
    all_k, params, flops = _independent_scores_and_flops(cfg, seed=1, k=5)
    assert count_params(params) == _paper_count(cfg)
    assert config_from_params(params) == cfg
    assert _paper_count(GAdaNextConfig(arch="paper")) == 104225  # the model card's number
    assert np.ptp(all_k) > 0  # the mask changes the logit
    assert (flops(17) - flops(1)) / 16 == pytest.approx(flops(1), rel=0.1)
    with pytest.raises(ValueError, match="arch must be one of head, paper"):
        GAdaNextConfig(arch="convnext")


def test_mask_channel_encoding():
    spec = get_gripper("3f-v1")
    o, s = render_pose(spec, 0.3, 21.0)
    ch = np.asarray(gripper_mask_channel(o, s))
    assert set(np.unique(ch)) == {0.0, 0.5, 1.0}
    np.testing.assert_array_equal(ch == 1.0, o)
    np.testing.assert_array_equal(ch == 0.5, s & ~o)


def test_rect_mask_orientation_follows_design():
    # θ = 45° CCW as seen: the closing axis points up-right, (x+3, y-3) lies along it.
    m = np.asarray(rect_mask(jnp.array([[30.0, 30.0, np.pi / 4, 20.0, 4.0]]), (64, 64)))[0]
    assert m[30 - 3, 30 + 3] and not m[30 + 3, 30 + 3]
    m0 = np.asarray(rect_mask(jnp.array([[30.0, 30.0, 0.0, 30.0, 6.0]]), (64, 64), 1 / 3))[0]
    assert m0[30, 34] and not m0[34, 30] and m0[32, 30] and not m0[30, 36]


def test_targets_round_trip_through_postprocess():
    rects = jnp.array([[20.0, 22.0, 0.6, 27.0, 13.0], [44.0, 42.0, -1.1, 30.0, 15.0],
                       [0, 0, 0, 0, 0]], jnp.float32)
    valid = jnp.array([True, True, False])
    t = _targets(rects, valid, (64, 64), WIDTH_SCALE)
    g = _post(t, n=3, min_distance=4)
    assert list(np.asarray(g.valid)) == [True, True, False]
    got = sorted(zip(np.asarray(g.x[:2]), np.asarray(g.y[:2]), np.asarray(g.theta[:2]),
                     np.asarray(g.width[:2])))
    for (x, y, th, w), r in zip(got, np.asarray(rects[:2])):
        assert (x, y) == (r[0], r[1])
        assert abs(th - r[2]) < 1e-3
        assert abs(w - r[3]) < 1.0
    # the width unit is fixed in pixels, not in map sides: the same rectangles scaled ×2 on a
    # 128 map come back ×2 (a map-size unit would also pass this if targets used it, so the
    # crop case below pins it down)
    t2 = _targets(rects * jnp.array([2, 2, 1, 2, 2]), valid, (128, 128), WIDTH_SCALE)
    g2 = _post(t2, n=2, min_distance=4)
    # (on a 128 map the smoothed centre region has a flat top, so the peak is anywhere in it)
    inside = np.asarray(rect_mask(rects[:2] * jnp.array([2, 2, 1, 2, 2]), (128, 128), 1 / 3))
    for x, y, w in zip(np.asarray(g2.x), np.asarray(g2.y), np.asarray(g2.width)):
        r = int(np.flatnonzero(inside[:, int(y), int(x)])[0])
        assert abs(w - 2 * float(rects[r, 3])) < 1.0
    # a model trained on crops runs on whole images at the same scale: maps of a larger
    # canvas holding the same rectangles give the same widths
    t3 = _targets(rects + jnp.array([32, 32, 0, 0, 0]), valid, (128, 128), WIDTH_SCALE)
    g3 = _post(t3, n=2, min_distance=4)
    got3 = sorted(zip(np.asarray(g3.x) - 32, np.asarray(g3.width)))
    for (x, w), (_, w_ref) in zip(got3, sorted(zip(np.asarray(g.x[:2]), np.asarray(g.width[:2])))):
        assert abs(w - w_ref) < 1e-3


@pytest.mark.parametrize("k,flip", [(1, False), (2, False), (3, True), (0, True)])
def test_map_augmentation_equals_transformed_rectangles(k, flip):
    s = 48
    rects = np.array([[20.0, 17.0, 0.4, 23.3, 9.7], [30.0, 33.0, -1.2, 15.3, 7.1]], np.float32)
    valid = jnp.array([True, True])
    maps = _targets(rects, valid, (s, s), float(s))
    rgb = jnp.zeros((s, s, 3))
    _, _, aug = _augment(jnp.int32(k), jnp.bool_(flip), rgb, jnp.zeros((s, s)), maps)
    r = rects.copy()
    for _ in range(k):  # np.rot90 (CCW as seen): (x, y) -> (y, S-1-x), θ -> θ + 90°
        r = np.stack([r[:, 1], s - 1 - r[:, 0], r[:, 2] + np.pi / 2, r[:, 3], r[:, 4]], 1)
    if flip:
        r = np.stack([s - 1 - r[:, 0], r[:, 1], -r[:, 2], r[:, 3], r[:, 4]], 1)
    want = _targets(r, valid, (s, s), float(s))
    for n in want:
        np.testing.assert_allclose(aug[n], want[n], atol=1e-5, err_msg=n)


def test_quarter_turn_rotates_q_by_a_quarter_of_the_angles():
    spec = get_gripper("3f-v2")  # asymmetric
    grid = training_grid(spec)
    yy, xx = np.mgrid[0:64, 0:64]
    mask = ((xx - 36) ** 2 / 90 + (yy - 28) ** 2 / 30) <= 1
    q, f = score_candidates(mask, spec, grid)
    q90, f90 = score_candidates(np.rot90(mask).copy(), spec, grid)
    a = grid.shape[0]
    np.testing.assert_array_equal(np.roll(np.asarray(f), a // 4, axis=0), f90)
    np.testing.assert_allclose(np.roll(np.asarray(q), a // 4, axis=0), q90, rtol=1e-5,
                               atol=1e-4)


@pytest.mark.parametrize("shape,sigma", [((224, 224), 2.0), ((37, 50), 1.0), ((5, 9), 2.0)])
def test_postprocess_smoothing_matches_numpy_edge_padded_convolution(shape, sigma):
    """The matrix form of the Gaussian equals pad(edge) + separable np.convolve + crop, also
    for a map smaller than the kernel's radius."""
    from hybgrax.models.grconvnet import _gaussian

    img = np.random.default_rng(0).random(shape).astype(np.float32)
    r = int(4 * sigma + 0.5)
    t = np.arange(-r, r + 1)
    k = np.exp(-0.5 * (t / sigma) ** 2)
    k /= k.sum()
    rows = np.stack([np.convolve(v, k, mode="valid") for v in np.pad(img.astype(float), r,
                                                                      mode="edge")])
    ref = np.stack([np.convolve(v, k, mode="valid") for v in rows.T]).T
    np.testing.assert_allclose(np.asarray(jax.jit(lambda x: _gaussian(x, sigma))(img)), ref,
                               atol=1e-6)


def test_postprocess_peaks_match_a_brute_force_window_maximum():
    """Ranked peaks = pixels equal to the max of their (2d+1)² window (−inf outside the map),
    above the threshold and at least ``exclude_border`` (default d) from the border, best first
    (brute force in NumPy on the smoothed quality)."""
    from hybgrax.models.grconvnet import _gaussian, postprocess

    rng = np.random.default_rng(3)
    maps = {k: rng.random((40, 56)).astype(np.float32) for k in ("quality", "cos", "sin", "width")}
    q = np.asarray(_gaussian(jnp.asarray(maps["quality"]), 2.0))
    pad = np.pad(q, 3, constant_values=-np.inf)
    win = np.lib.stride_tricks.sliding_window_view(pad, (7, 7)).max(axis=(2, 3))
    rows, cols = np.indices(q.shape)
    for border in (3, 0, 6):
        g = postprocess(maps, n=6, min_distance=3, threshold=0.2,
                        exclude_border=None if border == 3 else border)
        inside = ((rows >= border) & (rows < q.shape[0] - border) & (cols >= border)
                  & (cols < q.shape[1] - border))
        ys, xs = np.nonzero((q >= win) & (q > 0.2) & inside)
        order = np.argsort(-q[ys, xs], kind="stable")[:6]
        assert order.size >= 2  # the check has peaks to compare
        np.testing.assert_array_equal(np.asarray(g.y)[:order.size], ys[order])
        np.testing.assert_array_equal(np.asarray(g.x)[:order.size], xs[order])


def test_grasp_targets_mark_the_centre_third_of_each_rectangle():
    """GR-ConvNet's training targets (its paper, §IV-B): the quality map is 1 on the centre
    third of each rectangle along the closing axis and on its full height across it; θ and
    the width are written there. Hand-derived pixel blocks for θ = 0 and θ = 90°."""
    from hybgrax.models.grconvnet import WIDTH_SCALE, grasp_targets

    rows, cols = np.mgrid[0:48, 0:64]
    for theta, along, across in ((0.0, cols - 30, rows - 20), (np.pi / 2, rows - 20, cols - 30)):
        rect = np.array([[30.0, 20.0, theta, 33.0, 13.0]], np.float32)  # edges between pixels
        t = {k: np.asarray(v) for k, v in grasp_targets(rect, np.array([True]), (48, 64)).items()}
        want = (np.abs(along) <= 5) & (np.abs(across) <= 6)  # 33 / 3 / 2 = 5.5; 13 / 2 = 6.5
        np.testing.assert_array_equal(t["quality"] == 1, want)
        np.testing.assert_allclose(t["cos"][want], np.cos(2 * theta), atol=1e-6)
        np.testing.assert_allclose(t["width"][want], 33.0 / WIDTH_SCALE, rtol=1e-6)
        assert not t["quality"][~want].any()


def _correlate_np(x, k):
    """A stride-1 'SAME' cross-correlation (what nn.Conv computes), written out tap by tap."""
    r = k.shape[0] // 2
    pad = np.pad(x.astype(np.float64), ((0, 0), (r, r), (r, r), (0, 0)))
    h, w = x.shape[1:3]
    out = np.zeros(x.shape[:3] + (k.shape[-1],))
    for a in range(k.shape[0]):
        for b in range(k.shape[1]):
            out += pad[:, a:a + h, b:b + w] @ k[a, b].astype(np.float64)
    return out


@pytest.mark.parametrize("k,b,ci,co", [(9, 2, 4, 8), (9, 4, 8, 8), (5, 2, 3, 2), (3, 2, 1, 5)])
def test_blocked_conv_matches_a_numpy_correlation(k, b, ci, co):
    rng = np.random.default_rng(k * 10 + b)
    x = rng.standard_normal((2, 12, 16, ci)).astype(np.float32)
    kern = rng.standard_normal((k, k, ci, co)).astype(np.float32)
    got = np.asarray(jax.jit(blocked_conv, static_argnums=2)(x, kern, b))
    np.testing.assert_allclose(got, _correlate_np(x, kern), rtol=0, atol=2e-4)


@pytest.mark.parametrize("k,ci,co", [(4, 3, 2), (2, 2, 3), (3, 1, 2), (5, 2, 2)])
def test_subpixel_conv_transpose_is_flaxs_transposed_convolution(k, ci, co):
    """Against nn.ConvTranspose(strides 2, 'SAME') itself and against a NumPy scatter: input
    pixel i adds x[i]·kernel[j] to output 2i + p − j, p = lax's 'SAME' front padding."""
    import flax.linen as nn

    rng = np.random.default_rng(k)
    x = rng.standard_normal((2, 5, 6, ci)).astype(np.float32)
    kern = rng.standard_normal((k, k, ci, co)).astype(np.float32)
    got = np.asarray(jax.jit(subpixel_conv_transpose)(x, kern))
    mod = nn.ConvTranspose(co, (k, k), strides=(2, 2), padding="SAME", use_bias=False)
    ref = np.asarray(mod.apply({"params": {"kernel": kern}}, x))
    assert got.shape == ref.shape == (2, 10, 12, co)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-5)
    p = k - 1 if 2 > k - 1 else -(-k // 2)  # lax: pad_len = k + s − 2 = k, front ⌈k/2⌉
    out = np.zeros((2, 10, 12, co))
    for i in range(5):
        for j in range(k):
            for a in range(6):
                for b in range(k):
                    r, c = 2 * i + p - j, 2 * a + p - b
                    if 0 <= r < 10 and 0 <= c < 12:
                        out[:, r, c] += x[:, i, a] @ kern[j, b].astype(np.float64)
    np.testing.assert_allclose(got, out, rtol=0, atol=1e-4)


def test_grconvnet_blocked_layers_are_the_plain_network():
    """The 9×9 layers by ``blocked_conv`` and the up-sampling ones by
    ``subpixel_conv_transpose`` (default) against nn.Conv / nn.ConvTranspose: the same
    parameter tree and initial weights, the same maps up to float32 rounding."""
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 255, (2, 32, 40, 3)).astype(np.uint8)
    depth = rng.uniform(0.5, 0.6, (2, 32, 40)).astype(np.float32)
    cfg = GRConvNetConfig(channels=4, res_blocks=1)
    fast, plain = GRConvNet(cfg), GRConvNet(cfg, blocked=False)
    key = jax.random.key(0, impl="rbg")
    v = jax.jit(fast.init)(key, rgb, depth)
    vp = jax.jit(plain.init)(key, rgb, depth)
    assert jax.tree.structure(v) == jax.tree.structure(vp)
    for a, b in zip(jax.tree.leaves(v), jax.tree.leaves(vp)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    v = jax.tree.map(lambda a: a + 0.1 * rng.standard_normal(a.shape).astype(np.float32), v)
    out, ref = (jax.jit(lambda v, net=net: net.apply(v, rgb, depth, train=True,
                                                     mutable=["batch_stats"]))(v)
                for net in (fast, plain))  # the maps and the BatchNorm statistics
    for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(ref)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-4)
