"""Bad input at the edges (issue 14): every case a clear answer, every --json stdout JSON."""

import json
import os
import subprocess
import sys

from hybgrax.sim.objects import write_box_urdf

import strict_json
from strict_json import last_json


def _cli(*argv, cwd=None):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    return subprocess.run([sys.executable, "-m", "hybgrax.cli", *argv], capture_output=True,
                          text=True, timeout=300, cwd=cwd, env=env)


def test_eval_sim_json_stays_json_when_pybullet_complains(tmp_path):
    """pybullet prints its URDF parser errors (b3Error …) from C to descriptor 1; with
    ``--json`` stdout must hold our JSON and nothing else (pybullet's lines go to stderr)."""
    objs = tmp_path / "objs"
    objs.mkdir()
    write_box_urdf(str(objs / "box.urdf"), (0.03, 0.03, 0.04))
    (objs / "broken.urdf").write_text('<?xml version="1.0"?><robot name="b"><link name="l">'
                                      '<visual><geometry><box size="0.1 0.1"/></geometry>'
                                      '</visual></link><joint></robot>')
    r = _cli("eval", "sim", "--objects", str(objs), "--gripper", "2f", "--method",
             "rule-oracle", "--trials", "2", "--no-progress", "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1, r.stdout  # nothing of pybullet's
    res = strict_json.loads(lines[0])
    assert res["trials"] == 1 and "broken.urdf" in json.dumps(res["broken"])
    assert "XML_ERROR" in r.stderr  # pybullet's message is moved to stderr, not swallowed


def test_a_folder_of_only_broken_objects_is_an_error_not_sr_0(tmp_path):
    objs = tmp_path / "objs"
    objs.mkdir()
    (objs / "broken.urdf").write_text('<?xml version="1.0"?><robot name="b"></robot')
    r = _cli("eval", "sim", "--objects", str(objs), "--gripper", "2f", "--method",
             "rule-oracle", "--trials", "2", "--no-progress", "--json")
    assert r.returncode == 2 and r.stdout.strip() == "", (r.stdout, r.stderr[-2000:])
    last = r.stderr.strip().splitlines()[-1]
    assert "no trial could be graded (1 broken object(s)" in last and str(objs) in last, last


def test_out_that_is_a_file_and_unreadable_mask_files_get_one_line(tmp_path, monkeypatch,
                                                                   capsys):
    """``--out`` naming an existing file (synth, label) and an empty or text ``.npy`` given
    to ``train drlr`` end in one line naming the path (they were tracebacks)."""
    from hybgrax.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "empty.npy").write_bytes(b"")
    (tmp_path / "text.npy").write_text("abcd")
    cases = [(["synth", "--out", "afile", "--scenes", "1"], "afile"),
             (["train", "drlr", "--gripper", "2f", "--data", "empty.npy", "--workdir", "w",
               "--updates", "1"],
              "empty.npy: not a readable mask file"),
             (["train", "drlr", "--gripper", "2f", "--data", "text.npy", "--workdir", "w",
               "--updates", "1"],
              "text.npy: not a readable mask file")]
    for argv, needle in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, (argv, err)


def test_label_out_that_is_a_file_is_one_line(tmp_path, monkeypatch, capsys):
    from data_fixtures import write_dataset

    from hybgrax.cli import main

    write_dataset(tmp_path / "ds", n_objects=1, n_images=1, size=128)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    assert main(["label", "--dataset", "ds", "--gripper", "2f", "--out", "afile"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == ("hybgrax label: error: File exists: afile (expected a folder that "
                           "does not exist yet or an existing folder)")
    assert (tmp_path / "afile").read_text() == "x"


def test_synth_rerun_with_other_settings_is_refused_and_leaves_the_set_alone(tmp_path, capsys):
    from hybgrax.cli import main

    out = tmp_path / "sy"

    def synth(seed, size):
        return main(["synth", "--out", str(out), "--scenes", "1", "--size", size, "--seed", seed,
                     "--no-progress"])

    assert synth("1", "64") == 0
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    for seed, size, said in (("2", "64", "seed 1 (now 2)"), ("1", "96", "image_size 64 (now 96)")):
        assert synth(seed, size) == 2
        err = capsys.readouterr().err
        assert err.strip() == (f"hybgrax synth: error: {out} holds scenes made with other "
                               f"settings: {said}; use another --out or the same settings")
    after = {p.name: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    assert after == before  # camera.json and the scenes untouched


def test_cli_warnings_are_one_line():
    """A warning under the CLI (a damaged checkpoint skipped) is one line naming the command,
    not Python's two lines with the warning's source line."""
    import warnings

    from hybgrax.cli import main

    saved = warnings.formatwarning
    try:
        assert main(["gripper", "list"]) == 0
        assert warnings.formatwarning("a/b/9: damaged checkpoint (x); trying step 6",
                                      UserWarning, "common.py", 206) == (
            "hybgrax gripper: warning: a/b/9: damaged checkpoint (x); trying step 6\n")
    finally:
        warnings.formatwarning = saved


def test_flat_and_tiny_meshes_are_refused_before_vhacd(tmp_path, monkeypatch):
    """A 3-vertex or a planar OBJ is refused at once, naming the file (V-HACD used to run on
    it for 5 minutes first); a solid one goes on to V-HACD."""
    import time

    import pytest

    from hybgrax.sim import meshes as objects  # the mesh half of the loader

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    tri = tmp_path / "tri.obj"
    tri.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    t0 = time.perf_counter()
    for path, needle in ((tri, "fewer than 4"), (flat, "flat")):
        with pytest.raises(objects.ObjectLoadError, match=needle) as e:
            objects.convex_decomposition(str(path), client=None)
        assert str(path) in str(e.value)
    assert time.perf_counter() - t0 < 5
    called = []
    monkeypatch.setattr(objects.subprocess, "run", lambda *a, **k: called.append(a))
    tet = tmp_path / "tet.obj"
    tet.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    objects.convex_decomposition(str(tet), client=None)  # V-HACD "fails" (mocked): hull
    assert len(called) == 2  # on the file, then on its plain rewrite (``read_obj``)


def test_vhacd_past_its_time_limit_falls_back_to_the_hull_with_a_warning(tmp_path,
                                                                         monkeypatch):
    """V-HACD runs in a child process with a time limit (``VHACD_TIMEOUT``); past it the child
    is killed, the mesh's convex hull is used, a warning names the file, and the cache
    remembers it (the next load does not wait again)."""
    import time
    import warnings

    from hybgrax.sim import meshes

    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(meshes, "VHACD_TIMEOUT", 0.05)  # less than a Python start
    tet = tmp_path / "tet.obj"
    tet.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    for attempt in range(2):
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            visual, collision = meshes.convex_decomposition(str(tet), client=None)
        assert (visual, collision) == (str(tet), None)  # None: the hull
        assert time.perf_counter() - t0 < 5
        said = [str(w.message) for w in caught]
        assert said == ([f"{tet}: V-HACD took over 0.05 s"] if attempt == 0 else [])


def _files(tmp_path):
    import cv2
    import numpy as np

    cv2.imwrite(str(tmp_path / "rgb.png"), np.full((64, 64, 3), 128, np.uint8))
    np.save(tmp_path / "nan.npy", np.full((64, 64), np.nan, np.float32))
    np.save(tmp_path / "neg.npy", np.full((64, 64), -1.0, np.float32))
    np.save(tmp_path / "mm.npy", np.full((64, 64), 700, np.uint16))
    np.save(tmp_path / "tenths.npy", np.full((64, 64), 7000, np.uint16))
    np.save(tmp_path / "cm.npy", np.full((64, 64), 70, np.uint16))
    np.save(tmp_path / "rgbd.npy", np.full((64, 64, 3), 0.7, np.float32))
    np.save(tmp_path / "small.npy", np.full((32, 32), 0.7, np.float32))
    np.save(tmp_path / "mmf.npy", np.full((64, 64), 700.0, np.float32))
    np.save(tmp_path / "posinf.npy", np.full((64, 64), np.inf, np.float32))
    np.save(tmp_path / "neginf.npy", np.full((64, 64), -np.inf, np.float32))
    np.save(tmp_path / "zero.npy", np.zeros((64, 64), np.float32))
    np.save(tmp_path / "u8.npy", np.full((64, 64), 70, np.uint8))
    (tmp_path / "empty.npy").write_bytes(b"")
    (tmp_path / "text.npy").write_text("abcd")
    (tmp_path / "outdir").mkdir()


# (depth file, extra argv, what the one-line message must say)
PREDICT_CASES = [
    ("nan.npy", [], "no valid reading"),
    ("neg.npy", [], "no valid reading"),
    ("mm.npy", [], "median reading 700: in millimetres that is 0.7 m; give --depth-scale 0.001"),
    ("tenths.npy", [], "in tenths of a millimetre that is 0.7 m; give --depth-scale 0.0001"),
    ("cm.npy", [], "in centimetres that is 0.7 m; give --depth-scale 0.01"),
    ("rgbd.npy", [], "single-channel"),
    ("small.npy", [], "sizes differ"),
    ("mmf.npy", [], "median reading is 700 m, not a camera's distance to a table (0.05–20 m; "
                    "median reading 700: in millimetres that is 0.7 m; give --depth-scale 0.001"),
    ("posinf.npy", [], "no valid reading (all NaN, ±inf or ≤ 0)"),
    ("neginf.npy", [], "no valid reading (all NaN, ±inf or ≤ 0)"),
    ("zero.npy", [], "no valid reading (all NaN, ±inf or ≤ 0)"),
    ("u8.npy", [], "got uint8 (median reading 70: in centimetres that is 0.7 m; give "
                   "--depth-scale 0.01)"),
    ("empty.npy", [], "empty file"),
    ("text.npy", [], "no .npy header"),
    ("missing.npy", [], "file not found"),
    ("rgb.png", [], "single-channel"),
    (None, ["--out", "{tmp}/outdir"], "is a directory"),
    (None, ["--out", "{tmp}/x.xyz"], "could not write image"),
    (None, ["--out", "{tmp}/nodir/x.png"], "does not exist"),
]


import pytest  # noqa: E402


@pytest.mark.parametrize("depth,extra,needle", PREDICT_CASES)
def test_predict_bad_input_one_line_exit_2(capsys, tmp_path, depth, extra, needle):
    from hybgrax.cli import main

    _files(tmp_path)
    argv = ["predict", "--gripper", "2f", "--json"]
    if depth is not None:
        argv += ["--rgb", str(tmp_path / "rgb.png"), "--depth", str(tmp_path / depth)]
    argv += [a.format(tmp=tmp_path) for a in extra]
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    assert needle in err and len(err.strip().splitlines()) == 1, err
    named = depth if depth is not None else extra[-1].split("/")[-1]
    assert named in err  # the message names the input
    assert not list(tmp_path.rglob("*.tmp*"))  # nothing left behind


GOOD_FINGERS = "\n[[fingers]]\nangle_deg = 0\nlength = 8\nthickness = 6\n" \
               "\n[[fingers]]\nangle_deg = 180\nlength = 8\nthickness = 6\n"
# (file name, TOML text or None for a directory, what the one-line message must say)
TOML_CASES = [
    ("dir.toml", None, "is a directory"),
    ("latin1.toml", b"name = \"gr\xe9ifer\"\nwidth_min = 9\nwidth_max = 49\n", "not UTF-8"),
    ("nowidth.toml", GOOD_FINGERS, "needs width_min and width_max"),
    ("huge.toml", "width_min = 9\nwidth_max = 1e7\n" + GOOD_FINGERS, "within [1, 1000] px"),
    ("inf.toml", "width_min = 9\nwidth_max = inf\n" + GOOD_FINGERS, "must be finite"),
    ("tiny.toml", "width_min = 1e-6\nwidth_max = 49\n" + GOOD_FINGERS, "within [1, 1000] px"),
    ("list.toml", "width_min = 9\nwidth_max = 49\n[[fingers]]\nangle_deg = 0\nlength = [8.0]\n"
                  "thickness = 6\n", "fingers[0].length must be a number"),
    ("word.toml", "width_min = 9\nwidth_max = 49\n[[fingers]]\nangle_deg = 0\n"
                  "length = \"eight\"\nthickness = 6\n", "fingers[0].length must be a number"),
    ("inffinger.toml", "width_min = 9\nwidth_max = 49\n[[fingers]]\nangle_deg = 0\n"
                       "length = inf\nthickness = 6\n", "fingers[0].length must be finite"),
    ("big.toml", "width_min = 9\nwidth_max = 49\n[[fingers]]\nangle_deg = 0\n"
                 "length = 5000\nthickness = 6\n", "at most 1000 px"),
    ("Upper.TOML", "width_min = 9\nwidth_max = 1e7\n" + GOOD_FINGERS, "within [1, 1000] px"),
    ("palmword.toml", "width_min = 9\nwidth_max = 49\n" + GOOD_FINGERS
     + "\n[palm]\ncenter = \"x\"\nsize = [4, 2]\n", "palm.center must be two numbers"),
    ("palminf.toml", "width_min = 9\nwidth_max = 49\n" + GOOD_FINGERS
     + "\n[palm]\ncenter = [0, 0]\nsize = [inf, 2]\n", "palm.size[0] must be finite"),
    ("palmneg.toml", "width_min = 9\nwidth_max = 49\n" + GOOD_FINGERS
     + "\n[palm]\ncenter = [0, 0]\nsize = [4, -2]\n", "palm.size[1] must be positive"),
    ("nameint.toml", "name = 42\nwidth_min = 9\nwidth_max = 49\n" + GOOD_FINGERS,
     "name must be a string, got 42"),
    # beyond float32 (the spec's arrays): they were "at most 1000 px" and "finger 0 has 0"
    ("f32big.toml", "width_min = 9\nwidth_max = 49\n[[fingers]]\nangle_deg = 0\n"
                    "length = 1e39\nthickness = 6\n", "fingers[0].length = 1e+39 is outside "
                                                       "float32's range"),
    ("f32tiny.toml", "width_min = 9\nwidth_max = 49\n[[fingers]]\nangle_deg = 0\n"
                     "length = 1e-46\nthickness = 6\n", "fingers[0].length = 1e-46 is outside"),
]


@pytest.mark.parametrize("name,text,needle", TOML_CASES)
def test_gripper_toml_bad_input_one_line_exit_2(capsys, tmp_path, name, text, needle):
    from hybgrax.cli import main

    path = tmp_path / name
    if text is None:
        path.mkdir()
    elif isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    code = main(["score", "--gripper", str(path)])
    _, err = capsys.readouterr()
    assert code == 2, err
    assert needle in err and name in err and len(err.strip().splitlines()) == 1, err


def test_a_good_gripper_toml_still_loads(tmp_path):
    import jax
    import numpy as np

    from hybgrax.grippers import load_gripper

    (tmp_path / "ok.TOML").write_text("width_min = 9\nwidth_max = 49\n" + GOOD_FINGERS)
    spec = load_gripper(tmp_path / "ok.TOML")
    assert float(spec.width_max) == 49.0 and spec.finger_angle.shape == (2,)
    from hybgrax.cli import main  # an upper-case .TOML is a file to the CLI too, not a preset

    assert main(["gripper", "show", str(tmp_path / "ok.TOML"), "--out",
                 str(tmp_path / "ok.png")]) == 0
    assert (tmp_path / "ok.png").stat().st_size > 0
    # a UTF-8 byte-order mark (Windows editors write one) is read past, not "Invalid statement"
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "ok.TOML").read_bytes())
    bom = load_gripper(tmp_path / "bom.toml")
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(bom), jax.tree.leaves(spec)))


ARG_CASES = [
    (["sim", "trial", "--gripper", "2f", "--objects", "named", "--x", "nan", "--width", "0.05"],
     "--x: 'nan' is not a finite number"),
    (["sim", "trial", "--gripper", "2f", "--objects", "named", "--theta", "inf", "--width",
      "0.05"], "--theta: 'inf' is not a finite number"),
    (["sim", "trial", "--gripper", "2f", "--objects", "named", "--width", "-1"],
     "--width: '-1' is not a finite number > 0"),
    (["synth", "--out", "o", "--scenes", "1", "--size", "0"], "--size: '0' is not an integer"),
    (["synth", "--out", "o", "--scenes", "1", "--candidates", "-5"], "--candidates: '-5'"),
    (["gripper", "show", "2f", "--widths", "-5", "--out", "x.png"], "--widths: '-5'"),
    (["gripper", "show", "2f", "--widths", "nan", "--out", "x.png"], "--widths: 'nan'"),
    (["gripper", "show", "2f", "--thetas", "inf", "--out", "x.png"], "--thetas: 'inf'"),
    (["sim", "trial", "--gripper", "2f", "--object", "random_9999", "--width", "0.05"],
     "unknown random object 'random_9999': random objects are random_000"),
    (["eval", "sim", "--objects", "random-dev", "--gripper", "2f"],
     "the random sets are random, random-train, random-val and random-test"),
    (["gripper", "show", "2f", "--widths", "20", "1000", "--out", "x.png"],
     "--widths 1000: outside 2f's opening range 9-49 px"),
    (["predict", "--gripper", "2f", "--k", "0"], "--k: '0' is not an integer in [1, 64]"),
    (["sim", "trial", "--gripper", "2f", "--objects", "named", "--x", "100", "--width", "0.05"],
     "--x: '100' is not a finite number in [-0.16, 0.16]"),
    (["eval", "sim", "--objects", "named", "--gripper", "2f", "--trials", "zero"],
     "--trials: 'zero' is not an integer"),
    (["score", "--gripper", "2f", "--margin", "-1"], "--margin: '-1' is not a finite number in"),
    (["score", "--gripper", "2f", "--margin", "nan"], "--margin: 'nan' is not a finite number"),
    (["score", "--gripper", "2f", "--q", "mine"], "--q: invalid choice: 'mine'"),
    (["label", "--dataset", ".", "--gripper", "2f", "--out", "p", "--margin", "9"],
     "--margin: '9' is not a finite number in [0, 8]"),
    (["synth", "--out", "o", "--scenes", "1", "--look", "kitchen"],
     "--look: invalid choice: 'kitchen'"),
    (["eval", "sim", "--objects", "named", "--gripper", "2f", "--physics", "camera=1"],
     "--physics 'camera=1': expected KEY=VALUE with KEY one of time_step"),
    (["eval", "sim", "--objects", "named", "--gripper", "2f", "--physics", "finger_force"],
     "--physics 'finger_force': expected KEY=VALUE"),
    (["eval", "sim", "--objects", "named", "--gripper", "2f", "--physics",
      "finger_spinning_friction=nan"], "finger_spinning_friction must be finite and ≥ 0"),
    (["sim", "trial", "--gripper", "2f", "--object", "cube_small", "--width", "0.05",
      "--physics", "solver_iterations=2.5"], "solver_iterations must be an integer, got '2.5'"),
    (["sim", "trial", "--gripper", "2f", "--object", "cube_small", "--width", "0.05",
      "--physics", "time_step=0"], "time_step must be finite and > 0"),
    (["train", "grconvnet", "--synthetic", "4", "--workdir", "w", "--min-grasps", "-1"],
     "--min-grasps: '-1' is not an integer"),
    (["train", "grconvnet", "--synthetic", "4", "--size", "32", "--workdir", "w", "--init",
      "nowhere"], "GR-ConvNet checkpoint not found: nowhere/checkpoints"),
    (["predict", "--gripper", "2f", "--px-per-m", "5"],
     "would be 22400×22400 px at the training scale (500 px/m), outside [16, 1024] px a side"),
    (["predict", "--gripper", "2f", "--px-per-m", "1e-300"], "px at the training scale"),
    (["predict", "--gripper", "2f", "--px-per-m", "1e308"], "outside [16, 1024] px a side"),
    (["eval", "sim", "--objects", "named", "--gripper", "2f", "--trials", "1000000000"],
     "--trials: '1000000000' is not an integer in [1, 1e+06]"),
    (["sim", "trial", "--gripper", "2f", "--object", "duck_vhacd", "--theta", "1e308",
      "--width", "0.05"], "--theta: '1e308' is not a finite number in [-3600, 3600]"),
    (["train", "grconvnet", "--synthetic", "4", "--workdir", "w", "--steps", "0"],
     "--steps: '0' is not an integer ≥ 1"),
    (["train", "grconvnet", "--synthetic", "4", "--workdir", "w", "--lr", "nan"],
     "--lr: 'nan' is not a finite number in (0, 1]"),
    (["train", "grconvnet", "--synthetic", "-5", "--workdir", "w"], "--synthetic: '-5'"),
    (["train", "gadanext", "--synthetic", "8", "--workdir", "w", "--batch-size", "0"],
     "--batch-size: '0' is not an integer in [1, 65536]"),
    (["train", "gadanext", "--synthetic", "8", "--workdir", "w", "--n-neg", "-1"],
     "--n-neg: '-1' is not an integer in [1, 256]"),
    (["train", "drlr", "--gripper", "2f", "--workdir", "w", "--lr", "nan"], "--lr: 'nan'"),
    (["train", "drlr", "--gripper", "2f", "--workdir", "w", "--num-envs", "0"],
     "--num-envs: '0'"),
    (["demo", "--seed", "-1"], "--seed: '-1' is not an integer ≥ 0"),
    (["eval", "sim", "--objects", "named", "--gripper", "2f", "--records", "."],
     "--records: output is a directory, not a file: ."),
    (["eval", "sim", "--objects", "named", "--gripper", "2f", "--records", "no/r.jsonl"],
     "--records: output directory does not exist"),
    (["sim", "trial", "--gripper", "2f", "--object", "duck_vhacd", "--width", "0.05",
      "--mass", "1e308"], "--mass: '1e308' is not a finite number in (0, 1000]"),
    (["gripper", "show", "2f", "--thetas", "1e308", "--out", "x.png"], "--thetas: '1e308'"),
    (["score", "--gripper", "2f", "--out", "x.xyz"], "could not write image x.xyz"),
    (["label", "--dataset", ".", "--gripper", "2f", "--out", "p", "--span", "1e308"],
     "--span: '1e308' is not a finite number in [1, 8192]"),
    (["predict", "--gripper", "2f", "--depth-scale", "1e308"],  # overflowed to "no reading"
     "--depth-scale: '1e308' is not a finite number in (0, 1000]"),
]


@pytest.mark.parametrize("argv,needle", ARG_CASES)
def test_nonsense_arguments_are_refused_in_one_line(capsys, tmp_path, monkeypatch, argv,
                                                    needle):
    from hybgrax.cli import main

    monkeypatch.chdir(tmp_path)
    code = main(argv)
    _, err = capsys.readouterr()
    assert code == 2
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("out,needle", [("nodir/x.png", "output directory does not exist"),
                                         ("x.xyz", "could not write image x.xyz"),
                                         (".", "output is a directory")])
def test_demo_checks_its_picture_path_before_the_physics(capsys, tmp_path, monkeypatch, out,
                                                         needle):
    import hybgrax.eval.demo
    from hybgrax.cli import main

    def ran(**kwargs):
        raise AssertionError("the demo ran before its output path was checked")

    monkeypatch.setattr(hybgrax.eval.demo, "run_demo", ran)
    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--quick", "--out", out]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())


def test_workers_die_with_their_parent(tmp_path):
    """A grandchild that called die_with_parent() is gone soon after its parent is SIGKILLed
    (what synth, label and eval sim workers do in their initializers)."""
    import signal
    import time

    pidfile = tmp_path / "child.pid"
    parent_code = (
        "import subprocess, sys, time\n"
        "c = subprocess.Popen([sys.executable, '-c', 'from hybgrax.workers import "
        "die_with_parent; die_with_parent(); import sys, time; print(1, flush=True); "
        "time.sleep(60)'], stdout=subprocess.PIPE)\n"
        "c.stdout.readline()\n"  # the child has called die_with_parent
        f"open({str(pidfile)!r}, 'w').write(str(c.pid))\n"
        "time.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, "-c", parent_code])
    for _ in range(300):
        if pidfile.exists() and pidfile.read_text():
            break
        time.sleep(0.1)
    child = int(pidfile.read_text())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    for _ in range(50):
        if not _running(child):
            break
        time.sleep(0.1)
    else:
        os.kill(child, signal.SIGKILL)
        raise AssertionError("the worker outlived its parent")


def test_a_script_without_a_main_guard_fails_instead_of_hanging(tmp_path):
    """``spawn_map`` (the pools of eval sim and synth) in a user's script: without ``if
    __name__ == "__main__":`` every spawned worker re-imports the script and dies, and the
    call fails with ``WorkerError`` saying so (a ``multiprocessing.Pool`` waited for ever).
    With the guard the results come back in order, and an error in the work is raised as it
    is."""
    body = ("from hybgrax.workers import spawn_map\n"
            "def square(x):\n"
            "    if x < 0:\n"
            "        raise ValueError(f'negative {x}')\n"
            "    return x * x\n")
    (tmp_path / "unguarded.py").write_text(body + "print(list(spawn_map(square, range(5), 2)))\n")
    (tmp_path / "guarded.py").write_text(
        body + "if __name__ == '__main__':\n"
        "    print(list(spawn_map(square, range(5), 2)))\n"
        "    try:\n"
        "        list(spawn_map(square, [1, -2, 3], 2))\n"
        "    except ValueError as e:\n"
        "        print('raised', e)\n")
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    bad = subprocess.run([sys.executable, str(tmp_path / "unguarded.py")], capture_output=True,
                         text=True, timeout=240, env=env)
    assert bad.returncode != 0
    assert "WorkerError: a worker process stopped" in bad.stderr
    assert 'needs `if __name__ == "__main__":`' in bad.stderr
    good = subprocess.run([sys.executable, str(tmp_path / "guarded.py")], capture_output=True,
                          text=True, timeout=240, env=env)
    assert good.returncode == 0, good.stderr[-2000:]
    assert good.stdout.splitlines() == ["[0, 1, 4, 9, 16]", "raised negative -2"]


def _stat(pid):
    """(state, parent pid) of a process from /proc, or None once it is gone."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return fields[0], int(fields[1])


def _running(pid):
    """Alive and not a zombie (a zombie has exited; init reaps it later)."""
    st = _stat(pid)
    return st is not None and st[0] != "Z"


def _children(pid):
    kids = []
    for d in os.listdir("/proc"):
        st = _stat(d) if d.isdigit() else None
        if st is not None and st[0] != "Z" and st[1] == pid:
            kids.append(int(d))
    return kids


def test_synth_workers_stop_writing_when_synth_is_killed(tmp_path):
    """The real pool: SIGKILL ``synth --workers 2`` once its workers are writing scenes; the
    workers are gone within seconds and nothing more is written."""
    import signal
    import time

    out = tmp_path / "sy"
    proc = subprocess.Popen([sys.executable, "-m", "hybgrax.cli", "synth", "--out", str(out),
                             "--scenes", "400", "--size", "64", "--workers", "2",
                             "--no-progress"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=dict(os.environ, JAX_PLATFORMS="cpu"))
    try:
        for _ in range(600):  # until both workers exist and scenes are being written
            workers = _children(proc.pid)
            if len(workers) >= 2 and len(list(out.rglob("*_RGB.png"))) >= 2:
                break
            time.sleep(0.1)
        else:
            raise AssertionError("synth's workers never started writing")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    t0, alive = time.perf_counter(), workers
    while alive and time.perf_counter() - t0 < 10:
        alive = [w for w in alive if _running(w)]
        time.sleep(0.01)
    gone = time.perf_counter() - t0
    for w in alive:
        os.kill(w, signal.SIGKILL)
    # killed with it (≈ 0.05 s here), not after finishing their scenes (≈ 1.3 s without
    # die_with_parent, the pool noticing its pipe closed)
    assert not alive and gone < 0.5, f"synth's workers outlived it by {gone:.2f} s"
    written = len(list(out.rglob("*")))
    time.sleep(1.0)
    assert len(list(out.rglob("*"))) == written  # nothing written after


def test_label_refuses_a_folder_with_nothing_to_label(capsys, tmp_path):
    """An empty folder, a patch set and the wrong --format used to label 0 images, exit 0."""
    from hybgrax.cli import main

    (tmp_path / "empty").mkdir()
    (tmp_path / "patches").mkdir()
    (tmp_path / "patches" / "manifest.json").write_text("{}")
    for data, needle in (("empty", "wrong --format?"), ("patches", "labelled patch set")):
        code = main(["label", "--data", str(tmp_path / data), "--out", str(tmp_path / "o"),
                     "--gripper", "2f"])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and data in err, err
        assert len(err.strip().splitlines()) == 1
    from data_fixtures import write_dataset  # a real Jacquard-format set, read as Cornell

    write_dataset(tmp_path / "jq", n_objects=1, n_images=1, size=64)
    code = main(["label", "--dataset", str(tmp_path / "jq"), "--format", "cornell", "--out",
                 str(tmp_path / "o"), "--gripper", "2f"])
    err = capsys.readouterr().err
    assert code == 2 and err.strip() == (
        f"hybgrax label: error: {tmp_path / 'jq'}: no complete cornell images to label (wrong "
        f"--format? this is cornell, the other is jacquard)"), err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # 22 s (two predictions); CI runs it
def test_predict_depth_scale_reads_millimetres_as_the_same_scene(capsys, tmp_path):
    """A uint16 millimetre PNG with ``--depth-scale 0.001`` gives the grasp of the same scene in
    float metres; without it the file is refused (never read as metres)."""
    import cv2
    import numpy as np

    from hybgrax.cli import main
    from hybgrax.images import read_depth, sample_scene_paths

    rgb, depth, _ = sample_scene_paths()
    d = read_depth(depth)
    mm = np.round(np.where(np.isfinite(d), d, 0) * 1000).astype(np.uint16)
    cv2.imwrite(str(tmp_path / "mm.png"), mm)
    np.save(tmp_path / "m.npy", mm.astype(np.float32) / 1000)
    outs = []
    for f, extra in (("m.npy", []), ("mm.png", ["--depth-scale", "0.001"])):
        assert main(["predict", "--gripper", "2f", "--json", "--rgb", rgb,
                     "--depth", str(tmp_path / f)] + extra) == 0
        outs.append(last_json(capsys.readouterr().out))
    a, b = outs[0]["grasps"], outs[1]["grasps"]  # the same pose; scores to float rounding
    pose = ("x", "y", "theta_deg", "width", "width_px", "feasible")
    assert [[g[k] for k in pose] for g in a] == [[g[k] for k in pose] for g in b]
    for g, h in zip(a, b):
        assert g["quality"] == pytest.approx(h["quality"], rel=1e-5)
        assert g["score"] == pytest.approx(h["score"], rel=1e-5)
    assert main(["predict", "--gripper", "2f", "--rgb", rgb, "--depth",
                 str(tmp_path / "mm.png")]) == 2
    assert "--depth-scale 0.001" in capsys.readouterr().err
    assert main(["predict", "--gripper", "2f", "--rgb", rgb, "--depth", str(tmp_path / "mm.png"),
                 "--depth-scale", "-1"]) == 2
    assert "--depth-scale" in capsys.readouterr().err


@pytest.mark.parametrize("side,needle", [(1, "smaller than the closed 2f gripper"),
                                         (20, "smaller than the closed 2f gripper"),
                                         (4000, "at most 256 px"),
                                         (64, "the mask has no object pixel")])
def test_score_refuses_masks_it_cannot_judge(capsys, tmp_path, side, needle):
    """A 1×1 mask used to get "feasible" candidates (its fingers on unseen pixels); a 4000 px
    one ended in a JaxRuntimeError."""
    import cv2
    import numpy as np

    from hybgrax.cli import main

    m = np.zeros((side, side), np.uint8)
    if side != 64:  # 64: an empty mask
        m[side // 2, side // 2] = 255
    cv2.imwrite(str(tmp_path / "m.png"), m)
    assert main(["score", "--gripper", "2f", "--mask", str(tmp_path / "m.png"), "--json"]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert f"error: {tmp_path / 'm.png'}: " in err  # names the file


def test_score_warns_when_openings_outgrow_the_mask():
    """A 40 px mask and the 2f's 49 px widest opening: the widest poses put both fingers
    outside the mask, on unseen pixels taken as free (it was silent). 64 px, the patch, is
    quiet."""
    import warnings

    import numpy as np

    from hybgrax.commands.score import score_mask
    from hybgrax.grippers import get_gripper

    for side, warns in ((40, True), (64, False)):
        m = np.zeros((side, side), bool)
        m[side // 2 - 5:side // 2 + 5, side // 2 - 10:side // 2 + 10] = True
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always")
            score_mask(m, get_gripper("2f"), top=1)
        said = [str(w.message) for w in got if "mask is" in str(w.message)]
        assert len(said) == int(warns), (side, said)
        if warns:
            assert ("mask is 40×40 px, narrower than the 2f gripper's widest opening (49 px): "
                    "openings from 40 px on put its fingers outside the mask") in said[0]


def _bad_sample(root, case):
    import cv2
    import numpy as np

    from data_fixtures import make_sample
    from hybgrax.data.jacquard import sample_path
    from hybgrax.data.jacquard_writer import write_sample

    s = make_sample("obj", 0, seed=1, size=64)
    write_sample(root, s)
    if case == "mm":
        cv2.imwrite(str(sample_path(root, "obj", 0, "perfect_depth.tiff")),
                    np.full((64, 64), 1000, np.uint16))
    elif case == "size":
        cv2.imwrite(str(sample_path(root, "obj", 0, "perfect_depth.tiff")),
                    np.ones((32, 32), np.float32))
    elif case == "holes":
        cv2.imwrite(str(sample_path(root, "obj", 0, "perfect_depth.tiff")),
                    np.full((64, 64), -1.0, np.float32))
    elif case == "outside":
        with open(sample_path(root, "obj", 0, "grasps.txt"), "a") as fh:
            fh.write("80.0;10.0;0.0;10.0;5.0\n")


@pytest.mark.parametrize("case,needle", [
    ("mm", "depth must be float metres, got uint16"),
    ("size", "perfect_depth is 32×32 px but RGB.png is 64×64"),
    ("holes", "no valid reading"),
    ("outside", "centre (80, 10) outside the 64×64 px image")])
def test_jacquard_reader_refuses_what_would_mislabel(tmp_path, case, needle):
    """Depth in millimetres, of another size than the RGB, without a valid reading, and grasp
    centres off the image: one message naming the file (label names the sample and goes on;
    ``--strict`` stops), never labels made from them."""
    from hybgrax.data.jacquard import DatasetFormatError, read_sample

    _bad_sample(tmp_path, case)
    with pytest.raises(DatasetFormatError, match="obj") as e:
        read_sample(tmp_path, ("obj", 0), parts=("rgb", "perfect_depth", "mask"))
    assert needle in str(e.value) and len(str(e.value).splitlines()) == 1


def test_label_names_a_sample_it_cannot_read(capsys, tmp_path):
    from hybgrax.cli import main

    _bad_sample(tmp_path / "data", "mm")
    code = main(["label", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "o"),
                 "--gripper", "2f", "--strict"])
    err = capsys.readouterr().err
    assert code == 2 and "uint16" in err and "perfect_depth.tiff" in err, err


def test_the_trial_cameras_field_is_the_x_y_range():
    from hybgrax.commands.sim import VIEW_M
    from hybgrax.sim.camera import Camera

    assert VIEW_M == pytest.approx(Camera().size / Camera().px_per_m / 2)


def test_predict_names_a_too_small_image(capsys, tmp_path):
    import cv2
    import numpy as np

    from hybgrax.cli import main

    cv2.imwrite(str(tmp_path / "tiny.png"), np.zeros((8, 12, 3), np.uint8))
    np.save(tmp_path / "tiny.npy", np.full((8, 12), 0.7, np.float32))
    code = main(["predict", "--gripper", "2f", "--rgb", str(tmp_path / "tiny.png"),
                 "--depth", str(tmp_path / "tiny.npy")])
    err = capsys.readouterr().err
    assert code == 2 and "image too small" in err and "tiny.png is 12×8 px" in err, err


def test_training_on_nothing_names_the_data(capsys, tmp_path, monkeypatch):
    """A patch set without patches (its only image has no grasp), a file given as a dataset
    folder, and mask stacks no DRLR environment can run on (1 px; 600 px, beyond 512 px, where
    4000 px asked for 116 GB) end in one line naming the input, before any workdir exists."""
    import numpy as np

    from data_fixtures import make_sample
    from hybgrax.cli import main
    from hybgrax.data.jacquard import sample_path
    from hybgrax.data.jacquard_writer import write_sample

    monkeypatch.chdir(tmp_path)
    write_sample("ds", make_sample("obj", 0, seed=1, size=64))
    with open(sample_path("ds", "obj", 0, "grasps.txt"), "w"):
        pass
    assert main(["label", "--dataset", "ds", "--gripper", "2f", "--out", "p0",
                 "--no-progress", "--json"]) == 0
    assert '"patches": 0' in capsys.readouterr().out
    (tmp_path / "afile").write_text("x")
    np.save("one.npy", np.ones((3, 1, 1), bool))
    np.save("big.npy", np.zeros((1, 600, 600), bool))
    cases = [(["train", "gadanext", "--data", "p0", "--workdir", "w", "--steps", "1"],
              "p0: the patch set holds no patches (its 1 labelled image(s) have no grasp"),
             (["train", "grconvnet", "--data", "afile", "--workdir", "w", "--steps", "1"],
              "dataset folder afile is a file, not a folder"),
             (["train", "gadanext", "--data", "afile", "--workdir", "w", "--steps", "1"],
              "patch set folder afile is a file, not a folder"),
             (["label", "--dataset", "afile", "--gripper", "2f", "--out", "o"],
              "dataset folder afile is a file, not a folder"),
             (["train", "drlr", "--gripper", "2f", "--data", "one.npy", "--workdir", "w",
               "--updates", "1"], "one.npy: masks are 1×1 px; DRLR trains on 16–512 px"),
             (["train", "drlr", "--gripper", "2f", "--data", "big.npy", "--workdir", "w",
               "--updates", "1"], "big.npy: masks are 600×600 px")]
    for argv, needle in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, (argv, err)
        assert not (tmp_path / "w").exists() and not (tmp_path / "o").exists(), argv


@pytest.mark.slow  # ≈ 20 s; CI runs it
def test_predict_on_a_4000_px_image_is_brought_down_not_an_abort(capsys, tmp_path):
    """A 4000×4000 image (``std::bad_alloc``, exit 134, once): resized to the working scale
    before any array of its size reaches the networks; one strict-JSON grasp on the object."""
    import cv2
    import numpy as np

    from hybgrax.cli import main

    rgb = np.full((4000, 4000, 3), 110, np.uint8)
    depth = np.full((4000, 4000), 0.8, np.float32)
    rgb[1700:2300, 1500:2500] = (40, 160, 200)
    depth[1700:2300, 1500:2500] = 0.75  # a 5 cm box, 1000 × 600 px
    cv2.imwrite(str(tmp_path / "rgb.png"), rgb)
    np.save(tmp_path / "depth.npy", depth)
    assert main(["predict", "--gripper", "2f", "--rgb", str(tmp_path / "rgb.png"), "--depth",
                 str(tmp_path / "depth.npy"), "--json"]) == 0
    g = last_json(capsys.readouterr().out)
    assert 1500 <= g["x"] < 2500 and 1700 <= g["y"] < 2300, g


def test_label_skips_and_names_a_too_small_image(capsys, tmp_path):
    """A 12×12 image is not labelled (its patches would be all padding): skipped, and named with
    the reason in the summary, also under --json."""

    from data_fixtures import make_sample
    from hybgrax.cli import main
    from hybgrax.data.jacquard_writer import write_sample

    write_sample(tmp_path / "ds", make_sample("obj", 0, seed=1, size=64))
    write_sample(tmp_path / "ds", make_sample("dot", 0, seed=2, size=12))
    code = main(["label", "--dataset", str(tmp_path / "ds"), "--gripper", "2f", "--out",
                 str(tmp_path / "p"), "--no-progress", "--json"])
    out = last_json(capsys.readouterr().out)
    assert code == 0 and out["images_skipped"] == 1 and out["images_labelled"] == 1
    (skip,) = out["skipped"]
    assert "dot" in skip["image"] and skip["why"].startswith("image too small: 12×12 px"), skip


def test_fifos_and_symlink_loops_are_named_not_waited_on(capsys, tmp_path):
    """A FIFO would block ``open`` until something writes to it (the CLI hung); a symlink loop
    was "file not found". Both get one line naming the path."""
    from hybgrax.cli import main

    os.mkfifo(tmp_path / "g.toml")
    os.mkfifo(tmp_path / "d.tiff")
    os.symlink(tmp_path / "loop2", tmp_path / "loop1")
    os.symlink(tmp_path / "loop1", tmp_path / "loop2")
    rgb = os.path.join(os.path.dirname(__file__), "..", "hybgrax", "assets",
                       "sample_scene_rgb.png")
    for argv, needle in (
            (["score", "--gripper", str(tmp_path / "g.toml")], "g.toml is not a regular file"),
            (["predict", "--gripper", "2f", "--rgb", rgb, "--depth", str(tmp_path / "d.tiff")],
             "d.tiff is not a regular file (a FIFO, socket or device)"),
            (["predict", "--gripper", "2f", "--rgb", str(tmp_path / "loop1"), "--depth",
              str(tmp_path / "d.tiff")], "loop1 cannot be read (too many levels of symbolic")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, err


def test_sim_trial_json_stdout_holds_nothing_of_pybullets(tmp_path):
    """A URDF pybullet cannot load: its C destructor's "Error: InMemoryFile…" line went to
    stdout after the error; now stdout is empty and stderr ends with our one line."""
    (tmp_path / "empty.urdf").write_text("")
    r = _cli("sim", "trial", "--gripper", "2f", "--width", "0.05", "--json", "--object",
             str(tmp_path / "empty.urdf"))
    assert r.returncode == 2 and r.stdout == "", (r.stdout, r.stderr)
    assert r.stderr.strip().splitlines()[-1].startswith("hybgrax sim: error: ")
    assert "pybullet build time" not in r.stderr  # the import banner is dropped


def test_weights_with_nan_are_refused_at_load(tmp_path):
    """A run trained with a diverging learning rate saved NaN weights, which predict read as
    "no grasp found" (or, for DRLR, as a silently different pose)."""
    import shutil

    import jax
    import numpy as np

    from importlib import resources

    from hybgrax.rl.io import load_policy, save_policy
    from hybgrax.train.common import check_finite

    pol = load_policy(str(resources.files("hybgrax") / "checkpoints" / "drlr" / "2f"))
    bad = jax.tree.map(lambda v: np.full_like(np.asarray(v), np.nan), pol.params)
    save_policy(str(tmp_path / "nan"), bad, pol.meta)
    with pytest.raises(ValueError, match=r"DRLR policy .*nan: its weights hold NaN or inf"):
        load_policy(str(tmp_path / "nan"))
    check_finite(pol.params, "the shipped policy")  # finite: no error
    shutil.rmtree(tmp_path / "nan")


def test_files_of_the_wrong_kind_are_named_for_what_they_are(tmp_path, monkeypatch, capfd):
    """A float depth TIFF given as ``--rgb``, a truncated TIFF, an image given as an object
    and a float mask with NaN: one line each, naming the file and what it holds, and none of
    OpenCV's or libtiff's log lines before it (they were "not an image", two ``TIFF_Error``
    lines, "must name one object, got 0" and a silent all-object mask)."""
    import cv2
    import numpy as np

    from hybgrax.images import sample_scene_paths

    rgb, depth, _ = sample_scene_paths()
    cv2.imwrite(str(tmp_path / "float.tiff"), np.full((64, 64), 0.7, np.float32))
    (tmp_path / "trunc.tiff").write_bytes((tmp_path / "float.tiff").read_bytes()[:200])
    cv2.imwrite(str(tmp_path / "image.png"), np.zeros((32, 32, 3), np.uint8))
    m = np.zeros((64, 64), np.float32)
    m[20:40, 20:40], m[0, 0] = 1.0, np.nan
    cv2.imwrite(str(tmp_path / "nanmask.tiff"), m)
    np.savez(tmp_path / "depth.npz", d=np.full((64, 64), 0.7, np.float32))
    cases = [
        (["predict", "--gripper", "2f", "--rgb", rgb, "--depth", "depth.npz"],
         "depth.npz (a NumPy .npz archive: save the array with numpy.save as .npy)"),
        (["predict", "--gripper", "2f", "--rgb", "float.tiff", "--depth", depth],
         "float.tiff: holds 1-channel float32 pixels, which cannot be read as a colour image"),
        (["predict", "--gripper", "2f", "--rgb", rgb, "--depth", "trunc.tiff"],
         "not an image (or an unsupported format, or truncated): trunc.tiff"),
        (["sim", "trial", "--gripper", "2f", "--object", "image.png", "--width", "0.05"],
         "image.png: not an object file (objects are .urdf, .xml, .obj, .stl, .ply, .off, .glb, "
         ".gltf files, an .xml being MJCF"),
        (["eval", "sim", "--objects", "image.png", "--gripper", "2f", "--trials", "1"],
         "image.png: not an object file"),
        (["score", "--gripper", "2f", "--mask", "nanmask.tiff"],
         "mask holds NaN or inf (a float mask must be 0 = free, non-zero = object): "
         "nanmask.tiff"),
    ]
    from hybgrax.cli import main

    monkeypatch.chdir(tmp_path)
    for argv, needle in cases:  # capfd: OpenCV's log lines are C writes to descriptor 2
        code = main(argv)
        err = capfd.readouterr().err
        assert code == 2, (argv, err)
        assert needle in err and len(err.strip().splitlines()) == 1, (argv, err)


def test_a_target_pushed_off_by_clutter_is_said_to_be(tmp_path):
    """Sixteen ducks in one scene push the target out of the camera's view: the skip says so
    and points at ``--clutter`` (it said only "does not settle")."""
    r = _cli("eval", "sim", "--objects", "duck_vhacd", "--gripper", "2f", "--trials", "1",
             "--clutter", "16", "--method", "rule-oracle", "--no-progress")
    assert r.returncode == 2, r.stderr
    assert "it left the camera's view, |x|, |y| ≤ 0.15 m, pushed by the 15 other objects " \
           "(fewer: --clutter)" in r.stderr, r.stderr


def test_train_grconvnet_names_the_samples_it_skips_and_strict_fails(monkeypatch, tmp_path,
                                                                     capsys):
    """Issue 11's bad input through ``hybgrax train grconvnet``: a sample without its depth
    is skipped and named on stderr, never silently dropped; ``--strict`` fails on it in one
    line, before any workdir exists."""
    from data_fixtures import make_sample
    from hybgrax.cli import main
    from hybgrax.data.jacquard import sample_path
    from hybgrax.data.jacquard_writer import write_sample

    monkeypatch.chdir(tmp_path)
    for i in range(3):
        write_sample("ds", make_sample("obj", i, seed=i, size=32))
    sample_path("ds", "obj", 1, "perfect_depth.tiff").unlink()
    argv = ["train", "grconvnet", "--data", "ds", "--size", "32", "--steps", "1",
            "--batch-size", "2", "--channels", "2", "--no-progress"]
    assert main(argv + ["--workdir", "strict", "--strict"]) == 2
    err = capsys.readouterr().err
    assert "obj/1: missing perfect_depth.tiff" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "strict").exists()
    # without --strict the loader goes on: the skipped sample is named before training
    # starts (an --init that does not exist then stops the run before anything compiles)
    assert main(argv + ["--workdir", "w", "--init", "nowhere"]) == 2
    err = capsys.readouterr().err
    assert "skipped obj/1: missing perfect_depth.tiff" in err
    assert "1 samples skipped, 2 images kept" in err and "nowhere" in err
