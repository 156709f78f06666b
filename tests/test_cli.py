import subprocess
import sys

import cv2
import numpy as np
import pytest

from hybgrax.cli import main
from hybgrax.grippers import get_gripper, save_gripper

import strict_json


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_score_json_sample_mask_matches_library(capsys):
    code, out, _ = run(capsys, "score", "--gripper", "2f", "--json", "--top", "5")
    assert code == 0
    d = strict_json.loads(out)
    cands = d["candidates"]
    assert 1 <= len(cands) <= 5 and set(cands[0]) == {"theta_deg", "width_px", "q"}
    qs = [c["q"] for c in cands]
    assert qs == sorted(qs, reverse=True)
    # every printed candidate really is feasible on the mask
    from hybgrax.images import read_mask, sample_mask_path
    from hybgrax.quality import score_pose
    mask = read_mask(sample_mask_path())
    for c in cands:
        t = score_pose(mask, get_gripper("2f"), np.deg2rad(c["theta_deg"]), c["width_px"])
        assert bool(t.feasible) and abs(float(t.q) - c["q"]) < 1e-3


def test_score_empty_result_and_text(capsys, tmp_path):
    full = tmp_path / "full.png"
    cv2.imwrite(str(full), np.full((64, 64), 255, np.uint8))
    code, out, _ = run(capsys, "score", "--gripper", "4f-v2", "--mask", str(full), "--json")
    assert code == 0 and strict_json.loads(out)["candidates"] == []
    code, out, _ = run(capsys, "score", "--gripper", "4f-v2", "--mask", str(full))
    assert code == 0 and "no feasible candidate" in out


def test_score_toml_gripper_and_exhaustive(capsys, tmp_path):
    path = tmp_path / "g.toml"
    save_gripper(get_gripper("3f-v1"), path)
    code, out, _ = run(capsys, "score", "--gripper", str(path), "--grid", "exhaustive", "--top",
                       "3", "--json")
    assert code == 0
    widths = {c["width_px"] for c in strict_json.loads(out)["candidates"]}
    assert widths <= {9.0, 29.0, 49.0}


@pytest.mark.parametrize("argv,needle", [
    (["score", "--gripper", "nope"], "unknown gripper"),
    (["score", "--gripper", "2f", "--mask", "/does/not/exist.png"], "file not found"),
    (["score", "--gripper", "2f", "--mask", __file__], "not an image"),
    (["score", "--gripper", "missing.toml"], "not found"),
    (["gripper", "show", "nope", "--out", "x.png"], "unknown gripper"),
])
def test_bad_input_one_line_exit_2(capsys, argv, needle):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert needle in err and len(err.strip().splitlines()) == 1


def test_non_square_mask(capsys, tmp_path):
    p = tmp_path / "rect.png"
    cv2.imwrite(str(p), np.zeros((32, 64), np.uint8))
    code, _, err = run(capsys, "score", "--gripper", "2f", "--mask", str(p))
    assert code == 2 and "square" in err


def test_gripper_show_writes_png(capsys, tmp_path):
    out = tmp_path / "g.png"
    code, _, _ = run(capsys, "gripper", "show", "4f-v1", "--out", str(out))
    assert code == 0
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 200
    # the picture is not blank: the dark footprint colour appears
    assert (np.abs(img.astype(int) - [130, 60, 20]).sum(-1) == 0).sum() > 100


@pytest.mark.slow  # 17 s (a fresh interpreter); CI runs it
def test_console_script_entry_point():
    """The installed ``hybgrax`` script (not only ``python -m``) reaches ``cli.main`` and its
    exit codes."""
    import os
    from importlib.metadata import entry_points

    (ep,) = entry_points(group="console_scripts", name="hybgrax")
    assert ep.value == "hybgrax.cli:main"
    script = os.path.join(os.path.dirname(sys.executable), "hybgrax")
    r = subprocess.run([script, "score", "--gripper", "2f", "--top", "1", "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and '"candidates"' in r.stdout, r.stderr
    r = subprocess.run([sys.executable, "-m", "hybgrax.cli", "score", "--gripper", "bad"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "unknown gripper 'bad'" in r.stderr, r.stderr


def test_compile_cache_goes_to_the_user_cache_unless_told_otherwise(monkeypatch, tmp_path):
    """``compile_cache``: ``$XDG_CACHE_HOME/hybgrax/jax`` by default (``$HYBGRAX_CACHE/jax``
    when that is set), bounded; a cache already
    chosen (the environment's or jax's config) is kept; ``HYBGRAX_NO_COMPILE_CACHE`` turns it
    off."""
    import jax

    from hybgrax.cli import COMPILE_CACHE_BYTES, compile_cache

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("HYBGRAX_CACHE", raising=False)
    before = (jax.config.jax_compilation_cache_dir, jax.config.jax_compilation_cache_max_size)
    try:
        monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", "/the/users/own")
        compile_cache()
        assert jax.config.jax_compilation_cache_dir == before[0]
        monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR")
        monkeypatch.setenv("HYBGRAX_NO_COMPILE_CACHE", "1")
        compile_cache()
        assert jax.config.jax_compilation_cache_dir == before[0]
        monkeypatch.delenv("HYBGRAX_NO_COMPILE_CACHE")
        jax.config.update("jax_compilation_cache_dir", None)
        compile_cache()
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "hybgrax" / "jax")
        assert jax.config.jax_compilation_cache_max_size == COMPILE_CACHE_BYTES
        jax.config.update("jax_compilation_cache_dir", None)
        monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "mine"))  # hybgrax's one cache root
        compile_cache()
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "mine" / "jax")
        monkeypatch.delenv("HYBGRAX_CACHE")
        jax.config.update("jax_compilation_cache_dir", None)
        monkeypatch.setenv("XDG_CACHE_HOME", "/proc/no-such-home")  # unwritable: no cache,
        compile_cache()  # rather than a warning at every compile
        assert jax.config.jax_compilation_cache_dir is None
        jax.config.update("jax_compilation_cache_dir", "/a/program/s/own")
        compile_cache()
        assert jax.config.jax_compilation_cache_dir == "/a/program/s/own"
    finally:
        jax.config.update("jax_compilation_cache_dir", before[0])
        jax.config.update("jax_compilation_cache_max_size", before[1])


@pytest.mark.slow  # two predictions in fresh processes, ~40 s; CI runs it
def test_a_second_prediction_loads_its_programs_from_the_cache(tmp_path):
    """The first ``hybgrax predict`` writes its compiled programs under XDG_CACHE_HOME; the
    second, in a new process, prints the same grasp, reading them (fewer files written)."""
    import os

    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(XDG_CACHE_HOME=str(tmp_path), JAX_PLATFORMS="cpu")
    argv = [sys.executable, "-m", "hybgrax.cli", "predict", "--gripper", "2f", "--json"]
    cache = tmp_path / "hybgrax" / "jax"
    first = subprocess.run(argv, capture_output=True, text=True, env=env)
    assert first.returncode == 0, first.stderr
    entries = sorted(p.name for p in cache.iterdir())
    assert entries, "nothing cached"
    second = subprocess.run(argv, capture_output=True, text=True, env=env)
    assert second.returncode == 0, second.stderr
    assert second.stdout == first.stdout
    assert sorted(p.name for p in cache.iterdir()) == entries  # all read, none new


def test_json_line_is_strict_json_and_names_what_was_not_finite():
    import warnings

    import numpy as np

    from hybgrax.cli import json_line

    obj = {"sr": float("nan"), "n": np.int64(3), "q": np.float32(0.5),
           "per": [{"cfr": float("inf")}, {"cfr": 0.25}], "arr": np.array([1.0, -np.inf])}
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        line = json_line(obj, sort_keys=True)
    assert strict_json.loads(line) == {"arr": [1.0, None], "n": 3, "per": [{"cfr": None},
                                       {"cfr": 0.25}], "q": 0.5, "sr": None}
    assert "\n" not in line and line.startswith('{"arr"')  # one line; kwargs reach json.dumps
    assert [str(x.message) for x in w] == [
        "not a finite number, written as null: sr (nan), per[0].cfr (inf), arr[1] (-inf)"]
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        assert json_line({"a": [1, 2.5, "x", None, True]}) == '{"a": [1, 2.5, "x", null, true]}'
    assert not w
    with pytest.raises(ValueError, match="not strict JSON: NaN"):
        strict_json.loads('{"a": NaN}')  # the tests' reader refuses what json.loads accepts


def test_metrics_logs_and_trial_records_are_strict_json_too(tmp_path):
    """A diverged loss in a training log and an undefined figure in a records file are written
    as null with a warning naming them, not as the bare NaN / Infinity json.dumps writes."""
    import warnings

    import jax.numpy as jnp

    from hybgrax.eval.runner import EvalReport, write_records
    from hybgrax.train.common import MetricsLog

    log = MetricsLog(tmp_path / "metrics.jsonl")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        log.write({"step": 1, "loss": jnp.float32(0.5)})
        log.write({"step": 2, "loss": jnp.float32(jnp.nan), "lr": np.float64(np.inf)})
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert [strict_json.loads(ln) for ln in lines] == [{"step": 1, "loss": 0.5},
                                                       {"step": 2, "loss": None, "lr": None}]
    assert [str(x.message) for x in w] == ["not a finite number, written as null: loss (nan), "
                                           "lr (inf)"]
    assert [r["step"] for r in log.read()] == [1, 2]  # and it reads its own file back

    recs = [{"index": 0, "rise": 0.2, "success": True},
            {"index": 1, "rise": float("-inf"), "success": False}]
    report = EvalReport(sr=0.5, cfr=0.0, trials=2, by_category={}, broken={}, unsettled={},
                        records=recs, seconds=1.0)
    out = tmp_path / "records.jsonl"
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        write_records(str(out), report)
    assert [strict_json.loads(ln) for ln in out.read_text().splitlines()] == [
        recs[0], {"index": 1, "rise": None, "success": False}]
    assert [str(x.message) for x in w] == ["not a finite number, written as null: rise (-inf)"]


def test_every_command_prints_its_json_through_json_line():
    """The strict-JSON contract has one implementation: no command calls json.dumps itself."""
    import pathlib
    import re

    import hybgrax.commands

    folder = pathlib.Path(hybgrax.commands.__file__).parent
    users = {p.name: len(re.findall(r"\bjson_line\(", p.read_text()))
             for p in sorted(folder.glob("*.py"))}
    direct = [p.name for p in folder.glob("*.py") if "json.dump" in p.read_text()]
    assert not direct
    assert {n for n, k in users.items() if k} >= {
        "data.py", "demo.py", "predict.py", "score.py", "sim.py", "synth.py", "train_drlr.py",
        "train_gadanext.py", "train_grconvnet.py"}


def test_every_cache_lives_under_one_root(monkeypatch, tmp_path):
    from hybgrax.cache import cache_dir

    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.delenv("HYBGRAX_CACHE", raising=False)
    assert cache_dir("vhacd") == str(tmp_path / "home" / ".cache" / "hybgrax" / "vhacd")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir("jax") == str(tmp_path / "xdg" / "hybgrax" / "jax")
    monkeypatch.setenv("HYBGRAX_CACHE", str(tmp_path / "mine"))
    assert cache_dir("household") == str(tmp_path / "mine" / "household")
