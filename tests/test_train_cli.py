"""End to end through the CLI: train both models on generated data, resume, predict (slow)."""

import cv2
import numpy as np
import pytest

from hybgrax.cli import main

import strict_json
from strict_json import last_json


@pytest.mark.slow
def test_train_resume_and_predict_via_cli(tmp_path, capsys):
    gr, ga = tmp_path / "gr", tmp_path / "ga"
    common = ["--no-progress", "--ckpt-every", "2", "--log-every", "1", "--eval-every", "4"]
    assert main(["train", "grconvnet", "--synthetic", "16", "--size", "48", "--workdir",
                 str(gr), "--steps", "4", "--batch-size", "4", "--channels", "4"] + common) == 0
    assert main(["train", "gadanext", "--synthetic", "16", "--gripper", "2f", "--gripper",
                 "4f-v2", "--workdir", str(ga), "--steps", "4", "--batch-size", "8", "--dim",
                 "8"] + common) == 0
    # rerunning with more steps continues from step 4
    assert main(["train", "gadanext", "--synthetic", "16", "--gripper", "2f", "--gripper",
                 "4f-v2", "--workdir", str(ga), "--steps", "6", "--batch-size", "8", "--dim",
                 "8"] + common) == 0
    log = [strict_json.loads(ln) for ln in (ga / "metrics.jsonl").read_text().splitlines()]
    steps = [r["step"] for r in log if r["split"] == "train"]
    assert steps == [1, 2, 3, 4, 5, 6]
    capsys.readouterr()
    from hybgrax.train.toy_data import synthetic_grasp_images
    d = synthetic_grasp_images(1, size=80, seed=3)
    cv2.imwrite(str(tmp_path / "rgb.png"), cv2.cvtColor(d.rgb[0], cv2.COLOR_RGB2BGR))
    np.save(tmp_path / "depth.npy", d.depth[0])
    assert main(["predict", "--rgb", str(tmp_path / "rgb.png"), "--depth",
                 str(tmp_path / "depth.npy"), "--gripper", "3f-v1", "--json", "--out",
                 str(tmp_path / "ov.png"), "--grconvnet-ckpt", str(gr), "--gadanext-ckpt",
                 str(ga)]) == 0
    res = last_json(capsys.readouterr().out)
    assert {"x", "y", "theta_deg", "width_px", "score", "grasps"} <= set(res)
    assert 0 <= res["x"] < 80 and 9 <= res["width_px"] <= 49
    assert cv2.imread(str(tmp_path / "ov.png")).shape == (80, 80, 3)
    predict = ["predict", "--rgb", str(tmp_path / "rgb.png"), "--depth",
               str(tmp_path / "depth.npy"), "--gripper", "3f-v1", "--json", "--grconvnet-ckpt",
               str(gr), "--gadanext-ckpt"]
    # the newest GAdaNext step damaged: one warning, the step before it is used
    for f in (ga / "checkpoints" / "6").rglob("*"):
        if f.is_file() and "state" in str(f) and f.stat().st_size > 64:
            f.write_bytes(f.read_bytes()[:16])
    import warnings

    with warnings.catch_warnings(record=True) as caught:  # (pytest would take them from stderr)
        warnings.simplefilter("always")
        assert main(predict + [str(ga)]) == 0
    assert last_json(capsys.readouterr().out)["gripper"] == "3f-v1"
    warned = [str(w.message) for w in caught if "damaged" in str(w.message)]
    assert len(warned) == 1, warned
    assert warned[0].startswith(f"{ga.absolute() / 'checkpoints' / '6'}: damaged checkpoint (")
    assert warned[0].endswith("trying step 4")
    # every step without its state: one line naming them, exit 2
    import shutil

    for d in (ga / "checkpoints").iterdir():
        if d.name.isdigit():
            shutil.rmtree(d / "state")
    assert main(predict + [str(ga)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "no intact checkpoint (steps 6, 4, 2 are all damaged; step 2: " in err[-1], err
    # a workdir of another model: named as such
    assert main(predict + [str(gr)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"hybgrax predict: error: {gr} is a 'grconvnet' checkpoint, not GAdaNext", err
