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
