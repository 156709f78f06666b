"""Users with the real Jacquard: ``train grconvnet --data ROOT`` and ``label --dataset ROOT`` on
the dataset's own layout (object folders of ``<i>_<id>_*`` files), on the official samples in
``../shared`` (skipped when they are absent: they are the dataset's, not ours to ship)."""

from pathlib import Path

import jax
import numpy as np
import pytest

from hybgrax.cli import main

from strict_json import last_json


JACQUARD = Path(__file__).resolve().parents[2] / "shared" / "data" / "jacquard-samples"
SHIPPED = Path(__file__).resolve().parents[1] / "hybgrax" / "checkpoints" / "grconvnet"
needs_samples = pytest.mark.skipif(
    not JACQUARD.is_dir(), reason="../shared/data/jacquard-samples is absent (the official "
                                  "samples are not ours to ship)")


@needs_samples
def test_label_reads_the_real_layout(tmp_path, capsys):
    assert main(["label", "--dataset", str(JACQUARD), "--gripper", "3f-v1", "--out",
                 str(tmp_path), "--json", "--no-progress"]) == 0
    s = last_json(capsys.readouterr().out)
    assert s["images_found"] == s["images_labelled"] == 8 and s["images_skipped"] == 0
    assert s["patches"] >= 8 * 10 and s["valid_labels"] > s["patches"]
    # no camera.json: Jacquard's own 1024 → 224 rule (the 64 px patch spans 292.6 px of 1024)
    assert s["scale"]["kind"] == "span" and s["scale"]["span"] == pytest.approx(1024 / 224 * 64)


@pytest.mark.slow  # 20 s; CI runs it (it skips without ../shared)
@needs_samples
def test_train_grconvnet_fine_tunes_the_shipped_model_on_the_real_layout(tmp_path, capsys):
    work = tmp_path / "run"
    assert main(["train", "grconvnet", "--data", str(JACQUARD), "--workdir", str(work),
                 "--size", "96", "--steps", "2", "--batch-size", "2", "--val-fraction", "0.25",
                 "--eval-every", "2", "--ckpt-every", "2", "--log-every", "1",
                 "--init", str(SHIPPED), "--no-progress"]) == 0
    out = last_json(capsys.readouterr().out)
    assert out["steps"] == 2 and 0.0 <= out["val"]["rect_accuracy"] <= 1.0
    assert out["skipped"] == 0  # every shared sample is complete
    from hybgrax.train import common
    from hybgrax.train.grconvnet import load_grconvnet
    ckpt = common.Checkpointer(work)
    try:
        assert ckpt.read_config()["init"] == str(SHIPPED)
    finally:
        ckpt.close()
    # started from the shipped weights: two Adam steps of lr 1e-3 move each by ≤ ~2e-3
    (_, a), (_, b) = load_grconvnet(SHIPPED), load_grconvnet(work)
    diff = max(float(np.abs(np.asarray(x) - np.asarray(y)).max())
               for x, y in zip(jax.tree.leaves(a["params"]), jax.tree.leaves(b["params"])))
    assert 0 < diff < 2.5e-3, diff
    assert main(["train", "grconvnet", "--data", str(JACQUARD), "--workdir",
                 str(tmp_path / "wide"), "--size", "96", "--steps", "1", "--channels", "16",
                 "--init", str(SHIPPED), "--no-progress"]) == 2
    assert "--channels" in capsys.readouterr().err
