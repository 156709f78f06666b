import jax
import numpy as np
import pytest

from hybgrax.grippers import (PRESETS, Finger, get_gripper, load_gripper, make_gripper,
                              resolve_gripper, save_gripper)


@pytest.mark.parametrize("name", PRESETS)
def test_presets_valid_and_roundtrip_toml(name, tmp_path):
    spec = get_gripper(name)
    path = tmp_path / f"{name}.toml"
    save_gripper(spec, path)
    back = load_gripper(path)
    assert back.name == name
    for a, b in zip(jax.tree.leaves(spec), jax.tree.leaves(back)):
        np.testing.assert_allclose(a, b, atol=1e-6)


def test_preset_finger_counts():
    counts = {n: get_gripper(n).num_fingers for n in PRESETS}
    assert counts == {"2f": 2, "3f-v1": 3, "3f-v2": 3, "4f-v1": 4, "4f-v2": 4,
                      "barrett-2f": 2, "robotiq-2f-85": 2, "barrett": 3, "barrett-b": 3,
                      "2f-authors": 2, "3f-authors": 3}


def test_palm_roundtrip(tmp_path):
    spec = make_gripper([Finger(0, 0, 8, 6), Finger(180, 0, 8, 6)], palm=((0, 0), (6, 20)))
    assert spec.has_palm
    save_gripper(spec, tmp_path / "p.toml")
    np.testing.assert_allclose(load_gripper(tmp_path / "p.toml").palm_size, [6, 20])


def test_spec_is_a_pytree_vmappable():
    spec = get_gripper("4f-v2")
    stacked = jax.tree.map(lambda a, b: np.stack([a, b]), spec, spec)
    out = jax.vmap(lambda s: s.finger_length.sum())(stacked)
    assert out.shape == (2,)


@pytest.mark.parametrize("kwargs,match", [
    (dict(fingers=[]), "at least one finger"),
    (dict(fingers=[(0, 0, -1, 5)]), "finger_length must be positive"),
    (dict(fingers=[(0, 0, 8, 0)]), "finger_thickness must be positive"),
    (dict(fingers=[(0, 0, 8, 5)], width_range=(20, 20)), "empty width range"),
    (dict(fingers=[(0, 0, 8, 5)], width_range=(-1, 20)), "width_min must be positive"),
    (dict(fingers=[(0, 0, 8, 10), (30, 0, 8, 10)]), "fingers 0 and 1 overlap"),
    (dict(fingers=[(180, 3, 8, 8), (180, -3, 8, 8)]), "fingers 0 and 1 overlap"),
    (dict(fingers=[(0, 0, 8, 5)], palm=((0, 0), (0, 5))), "palm size must be positive"),
    (dict(fingers=[(0, 0, 8)]), "expected"),
])
def test_invalid_specs(kwargs, match):
    fingers = kwargs.pop("fingers")
    with pytest.raises(ValueError, match=match):
        make_gripper(fingers, **kwargs)


def test_adjacent_fingers_that_only_touch_are_valid():
    # lateral ranges [0, 8] and [-8, 0] touch at l = 0 without overlapping
    make_gripper([(180, 4, 8, 8), (180, -4, 8, 8)])


def test_toml_errors(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        load_gripper(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_gripper(bad)
    typo = tmp_path / "typo.toml"
    typo.write_text('widht_min = 9.0\n[[fingers]]\nangle_deg = 0\nlength = 8\nthickness = 5\n')
    with pytest.raises(ValueError, match="unknown keys"):
        load_gripper(typo)
    overlap = tmp_path / "overlap.toml"
    overlap.write_text("[[fingers]]\nangle_deg = 0\nlength = 8\nthickness = 10\n"
                       "[[fingers]]\nangle_deg = 20\nlength = 8\nthickness = 10\n")
    with pytest.raises(ValueError, match="overlap"):
        load_gripper(overlap)
    with pytest.raises(ValueError, match="unknown gripper"):
        resolve_gripper("5f")


# Each preset's fingers as ``hybgrax/grippers.py``'s docstring states them (angle°, offset,
# length, thickness in px) and its width range: written from the text (the paper grippers'
# table, "8 px long" for every paper finger; the Table II bullets), not copied from the code.
DOCUMENTED = {
    "2f": ([(0, 0, 8, 10), (180, 0, 8, 10)], (9, 49)),
    "3f-v1": ([(0, 0, 8, 10), (180, 8, 8, 7), (180, -8, 8, 7)], (9, 49)),
    "3f-v2": ([(0, 0, 8, 16), (150, 0, 8, 4), (210, 0, 8, 4)], (9, 49)),
    "4f-v1": ([(0, 8, 8, 7), (0, -8, 8, 7), (180, 8, 8, 7), (180, -8, 8, 7)], (9, 49)),
    "4f-v2": ([(a, 0, 8, 6) for a in (0, 90, 180, 270)], (9, 49)),
    "robotiq-2f-85": ([(0, 0, 7, 11), (180, 0, 7, 11)], (9, 42.5)),  # 22 mm pads, 14 mm deep
    "barrett": ([(0, 0, 10, 12), (180, 12.5, 10, 12), (180, -12.5, 10, 12)], (9, 49)),
    "barrett-2f": ([(0, 0, 10, 12), (180, 0, 10, 12)], (9, 49)),
    "barrett-b": ([(0, 0, 10, 12), (150, 0, 10, 12), (210, 0, 10, 12)], (30, 49)),
}


@pytest.mark.parametrize("name", sorted(DOCUMENTED))
def test_each_preset_has_the_documented_fingers_and_widths(name):
    spec = get_gripper(name)
    fingers, (wmin, wmax) = DOCUMENTED[name]
    got = sorted(zip(*(np.asarray(getattr(spec, f"finger_{k}"), np.float64).round(6).tolist()
                       for k in ("angle", "offset", "length", "thickness"))))
    got_deg = sorted((round(float(np.degrees(a)) % 360, 4), o, ln, t) for a, o, ln, t in got)
    want_deg = sorted((float(a) % 360, float(o), float(ln), float(t)) for a, o, ln, t in fingers)
    assert got_deg == want_deg
    assert (float(spec.width_min), float(spec.width_max)) == (wmin, wmax)
    assert float(spec.px_per_m) == 500.0  # 2 mm per patch pixel
