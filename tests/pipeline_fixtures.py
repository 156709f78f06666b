"""Module fixtures of the pipeline tests (``test_pipeline.py``, ``test_pipeline_parts.py``):
the packaged sample scene and the shipped 3f-v1 HybGrasp. Two files rather than one so
that ``--dist loadfile`` gives the two test workers one half each: in one file they were
one worker's critical path, about 590 s of a 662 s cold run (2026-12-22)."""

import cv2
import numpy as np
import pytest

from hybgrax.images import read_image, read_mask, sample_scene_paths
from hybgrax.pipeline import HybGrasp


@pytest.fixture(scope="module")
def scene():
    r, d, m = sample_scene_paths()
    rgb = cv2.cvtColor(read_image(r, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return rgb, read_image(d).astype(np.float32), read_mask(m)


@pytest.fixture(scope="module")
def hybgrasp():
    return HybGrasp.shipped("3f-v1", k=3)


@pytest.fixture(scope="module")
def every_peak(hybgrasp):
    """Threshold 0: every local maximum of the sample scene is a point (one compile, shared)."""
    return hybgrasp.configured(threshold=0.0)


def near_object(mask, x, y, tol=2.0):
    ys, xs = np.nonzero(mask)
    return np.min(np.hypot(xs - x, ys - y)) <= tol
