"""The package's public surface: what ``hybgrax`` exports, and that importing it stays light."""

import inspect
import subprocess
import sys

import pytest

import hybgrax


def test_public_api_is_exported_documented_and_the_pipeline_is_lazy():
    heavy = ("hybgrax.pipeline", "hybgrax.models.grconvnet", "gymnax", "optax",
             "orbax.checkpoint", "hybgrax.rl.ppo")
    seen = f"print(','.join(m for m in {heavy} if m in sys.modules) or '-')"
    r = subprocess.run([sys.executable, "-c",
                        f"import sys, hybgrax; {seen}; hybgrax.HybGrasp; {seen}; "
                        f"hybgrax.HybGrasp.shipped('2f'); {seen}"],
                       capture_output=True, text=True, check=True)
    # the pipeline and what it pulls in: on first use; orbax (and optax) only when a checkpoint
    # is read; gymnax and PPO (training) never, on the way to a prediction
    assert r.stdout.split() == [
        "-", "hybgrax.pipeline,hybgrax.models.grconvnet",
        "hybgrax.pipeline,hybgrax.models.grconvnet,optax,orbax.checkpoint"], r
    from hybgrax import pipeline

    assert hybgrax.HybGrasp is pipeline.HybGrasp and hybgrax.VARIANTS == pipeline.VARIANTS
    assert set(pipeline.VARIANTS) == {"hybgrasp", "gadanext", "drlr", "rule", "pm"}
    undocumented = [n for n in hybgrax.__all__ if (inspect.isclass(getattr(hybgrax, n)) or
                                                   inspect.isfunction(getattr(hybgrax, n)))
                    and not inspect.getdoc(getattr(hybgrax, n))]
    assert not undocumented
    assert len(set(hybgrax.__all__)) == len(hybgrax.__all__)
    assert set(hybgrax.PAPER_GRIPPERS) <= set(hybgrax.PRESETS)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        hybgrax.nope
