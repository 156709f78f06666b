import jax
import numpy as np

from hybgrax.depth import fill_depth_holes, object_mask_from_depth


def scene(tilt=0.0):
    rows, cols = np.mgrid[0:64, 0:64].astype(np.float32)
    d = 0.70 + tilt * (cols - 31.5) / 64  # table, optionally tilted
    obj = np.zeros((64, 64), bool)
    obj[24:40, 16:48] = True
    d = np.where(obj, d - 0.03, d)  # a 3 cm tall box
    return d.astype(np.float32), obj


def test_flat_and_tilted_table():
    for tilt in (0.0, 0.04):  # 4 cm across the patch: more than min_height
        d, obj = scene(tilt)
        m = np.asarray(object_mask_from_depth(d))
        assert (m == obj).all()


def test_holes_inside_object_are_filled_and_blind_region_is_object():
    d, obj = scene()
    d[30:33, 30:33] = np.nan      # a hole on the object
    d[5, 5] = 0.0                  # a zero on the table
    m = np.asarray(object_mask_from_depth(d))
    assert (m == obj).all()
    blind = np.full((64, 64), np.nan, np.float32)
    assert np.asarray(object_mask_from_depth(blind)).all()
    assert not np.asarray(object_mask_from_depth(blind, holes_are_object=False)).any()


def test_threshold_and_given_table_depth():
    d, obj = scene()
    assert not np.asarray(object_mask_from_depth(d, min_height=0.05)).any()
    m = np.asarray(object_mask_from_depth(d, table_depth=0.70))
    assert (m == obj).all()


def test_fill_matches_numpy_and_jit():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 0.8, (16, 16)).astype(np.float32)
    d[rng.random((16, 16)) < 0.3] = np.nan
    filled, valid = jax.jit(fill_depth_holes, static_argnums=1)(d, 1)
    # one round by hand
    ok = np.isfinite(d)
    ref = d.copy()
    for r in range(16):
        for c in range(16):
            if not ok[r, c]:
                nb = [d[rr, cc] for rr in range(r - 1, r + 2) for cc in range(c - 1, c + 2)
                      if 0 <= rr < 16 and 0 <= cc < 16 and (rr, cc) != (r, c) and ok[rr, cc]]
                ref[r, c] = np.mean(nb) if nb else np.nan
    np.testing.assert_allclose(np.asarray(filled)[np.isfinite(ref)], ref[np.isfinite(ref)],
                               rtol=1e-6)
    assert (np.asarray(valid) == np.isfinite(ref)).all()


def test_vmap_over_patches():
    d, obj = scene()
    batch = np.stack([d, d + 0.1])
    m = jax.vmap(object_mask_from_depth)(batch)
    assert (np.asarray(m) == obj).all()


def test_upper_quantile_matches_numpy_percentile():
    from hybgrax.depth import _upper_quantile
    rng = np.random.default_rng(1)
    d = rng.uniform(0.5, 0.9, (64, 64)).astype(np.float32)
    valid = rng.random((64, 64)) < 0.8
    got = float(_upper_quantile(d, valid, 0.05))
    vals = np.sort(d[valid])[::-1]
    k = int(np.ceil(0.05 * valid.sum()))
    assert vals[k - 1] - 1e-6 <= got <= vals[k - 1] + 1e-6  # the k-th largest valid value


def test_table_plane_recovers_a_tilted_table_under_objects():
    from hybgrax.depth import table_plane

    h, w = 40, 60
    rows, cols = np.indices((h, w), dtype=np.float32)
    plane = 1.2 + 0.001 * cols - 0.0005 * rows  # a tilted table, metres
    depth = plane.copy()
    depth[10:20, 15:30] -= 0.05  # a 5 cm box
    depth[30, 40] = np.nan  # a hole
    got = np.asarray(table_plane(depth))
    np.testing.assert_allclose(got, plane, atol=1e-4)


def test_level_table_flattens_the_table_keeps_heights_and_holes():
    """A tilted table comes out flat at the plane's mean depth, a box keeps its 5 cm, and the
    holes (NaN, a stereo sensor's −1) stay holes: a reader that levels before cropping must
    still see them."""
    from hybgrax.depth import level_table

    rows, cols = np.indices((40, 60), dtype=np.float32)
    plane = 1.2 + 0.001 * cols - 0.0005 * rows
    depth = plane.copy()
    depth[10:20, 15:30] -= 0.05
    depth[30, 40], depth[5, 50] = np.nan, -1.0
    got = np.asarray(level_table(depth))
    table = np.ones_like(depth, bool)
    table[10:20, 15:30] = table[30, 40] = table[5, 50] = False
    np.testing.assert_allclose(got[table], plane.mean(), atol=2e-4)
    np.testing.assert_allclose(got[10:20, 15:30], plane.mean() - 0.05, atol=2e-4)
    assert np.isnan(got[30, 40]) and got[5, 50] == -1.0


def _reach_reference(d, table, grasp_depth=0.03, tip=0.003, tol=0.002, min_height=0.01):
    """depth.reach_mask's rule in NumPy, for a known table depth."""
    h = table - d
    n = h.shape[0]
    starts = [n // 2 - 2, n // 2 - 1] if n % 2 == 0 else [(n - 1) // 2 - 1]  # 3 × 3 windows the
    c = min(h[r:r + 3, k:k + 3].max() for r in starts for k in starts)  # executor may read
    z = max(c - grasp_depth, tip)
    band = np.abs(h) <= min_height / 2
    floor = max(tol, 3 * 1.4826 * np.median(np.abs(h[band])))
    return h > max(z - tol, floor)


def cup(noise=0.0, seed=0):
    """A cup (Ø 40 px, 8 cm wall, 5 mm floor) on a table 0.7 m away; noise: table σ, metres."""
    rows, cols = np.mgrid[0:64, 0:64].astype(np.float32)
    r = np.hypot(rows - 31.5, cols - 31.5)
    h = np.where(r < 20, np.where(r >= 17, 0.08, 0.005), 0.0)
    h = h + np.random.default_rng(seed).normal(0, noise, h.shape) * (r >= 20)
    return (0.7 - h).astype(np.float32), r


def test_reach_mask_sees_a_cups_floor_under_a_centred_grasp_and_not_under_the_rim():
    from hybgrax.depth import reach_mask

    d, r = cup()
    plain = np.asarray(object_mask_from_depth(d))
    assert not plain[r < 16].any()  # the 5 mm floor is below the labeller's 1 cm
    centred = np.asarray(reach_mask(d))
    assert centred[r < 20].all() and not centred[r >= 21].any()  # fingers at 3 mm hit the floor
    np.testing.assert_array_equal(centred, _reach_reference(d, 0.7))
    rim = np.roll(d, (0, 18), axis=(0, 1))  # the patch centred on the wall: z = 5 cm
    m = np.asarray(reach_mask(rim, table_depth=0.7))
    np.testing.assert_array_equal(m, _reach_reference(rim, 0.7))
    wall = np.roll((r >= 17) & (r < 20), (0, 18), axis=(0, 1))
    assert (m == wall).all()  # only the wall reaches the fingertips
    assert (np.asarray(jax.jit(reach_mask)(d)) == centred).all()


def test_reach_mask_assumes_the_lowest_window_an_even_patch_straddles():
    """A stepped bowl: the point sits on a 22 mm step whose next step up (40 mm) starts one
    pixel left of the even patch's central 4 × 4 window's right-hand 3 × 3. The executor may
    read 22 mm (fingers to 3 mm: the 6 mm floor is in the way); the 4 × 4 maximum (40 mm, so
    fingers to 10 mm and a free floor) sent fingers onto the floor of household bowls."""
    from hybgrax.depth import reach_mask

    h = np.zeros((64, 64), np.float32)
    h[:, 20:31], h[:, 31:50], h[:, 52:60] = 0.040, 0.022, 0.006
    d = 0.7 - h
    m = np.asarray(reach_mask(d, table_depth=0.7))
    np.testing.assert_array_equal(m, _reach_reference(d, 0.7))
    assert m[:, 52:60].all() and m[:, 20:50].all() and not m[:, :20].any()
    odd = np.asarray(reach_mask(d[:63, 1:], table_depth=0.7))  # centre pixel on the 22 mm step
    np.testing.assert_array_equal(odd, _reach_reference(d[:63, 1:], 0.7))
    assert odd[:, 51:59].all()


def test_reach_mask_ignores_table_noise_but_not_objects():
    from hybgrax.depth import reach_mask

    d, r = cup(noise=0.002)  # stereo-like: a 2 mm σ table
    m = np.asarray(reach_mask(d, table_depth=0.7))
    np.testing.assert_array_equal(m, _reach_reference(d, 0.7))
    wall = (r >= 17) & (r < 20)
    assert m[wall].all() and m[r >= 21].mean() < 0.01  # 3σ = 6 mm: the table is not an obstacle
    assert not m[r < 16].any()  # and a 5 mm floor cannot be told from the noise
    own = np.asarray(reach_mask(d))  # with its own plane
    assert own[wall].all() and own[r >= 21].mean() < 0.01
