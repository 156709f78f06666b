"""Bad input at the edges (issue 14): every case a clear answer, every --json stdout JSON."""

import json
import os
import subprocess
import sys

from hybgrax.sim.objects import write_box_urdf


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
    res = json.loads(lines[0])
    assert res["trials"] == 1 and "broken.urdf" in json.dumps(res["broken"])
    assert "XML_ERROR" in r.stderr  # pybullet's message is moved to stderr, not swallowed


def test_flat_and_tiny_meshes_are_refused_before_vhacd(tmp_path, monkeypatch):
    """A 3-vertex or a planar OBJ is refused at once, naming the file (V-HACD used to run on
    it for 5 minutes first); a solid one goes on to V-HACD."""
    import time

    import pytest

    from hybgrax.sim import objects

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
    assert len(called) == 1


def _files(tmp_path):
    import cv2
    import numpy as np

    cv2.imwrite(str(tmp_path / "rgb.png"), np.full((64, 64, 3), 128, np.uint8))
    np.save(tmp_path / "nan.npy", np.full((64, 64), np.nan, np.float32))
    np.save(tmp_path / "neg.npy", np.full((64, 64), -1.0, np.float32))
    np.save(tmp_path / "mm.npy", np.full((64, 64), 700, np.uint16))
    np.save(tmp_path / "rgbd.npy", np.full((64, 64, 3), 0.7, np.float32))
    np.save(tmp_path / "small.npy", np.full((32, 32), 0.7, np.float32))
    (tmp_path / "empty.npy").write_bytes(b"")
    (tmp_path / "text.npy").write_text("abcd")
    (tmp_path / "outdir").mkdir()


# (depth file, extra argv, what the one-line message must say)
PREDICT_CASES = [
    ("nan.npy", [], "no valid reading"),
    ("neg.npy", [], "no valid reading"),
    ("mm.npy", [], "float metres"),
    ("rgbd.npy", [], "single-channel"),
    ("small.npy", [], "sizes differ"),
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
