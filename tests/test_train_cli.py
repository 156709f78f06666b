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
    steps = [strict_json.loads(ln)["step"] for ln in (ga / "metrics.jsonl").read_text().splitlines()
             if strict_json.loads(ln)["split"] == "train"]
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
