"""hybgrax: HybGrasp (gripper-adaptive planar grasping) in JAX.

The core is pure and jit/vmap-friendly: ``GripperSpec`` (what the gripper looks like from above),
``render_pose`` (its open footprint and closing sweep on a patch), ``score_candidates`` (the
heuristic Q of paper Eq. 2–3 over a (θ, w) grid) and ``weak_labels`` (the N_l best feasible
candidates). ``HybGrasp`` (``hybgrax.pipeline``) is the whole system: GR-ConvNet → GAdaNext →
DRLR on an RGB-D image; it is imported on first use (``hybgrax.HybGrasp``), because it pulls in
the models, optax, orbax and gymnax, which ``import hybgrax`` and every CLI command would
otherwise pay for (≈ 3 s on this 2-core CPU, on top of ≈ 2 s for JAX and Flax).
"""

from hybgrax.depth import fill_depth_holes, object_mask_from_depth
from hybgrax.grids import (CandidateGrid, coarse_grid, exhaustive_grid, fine_grid, make_grid,
                           named_grid, training_grid)
from hybgrax.grippers import (PAPER_GRIPPERS, PRESETS, SIM_GRIPPERS, Finger, GripperSpec,
                              get_gripper, load_gripper, make_gripper, resolve_gripper,
                              save_gripper)
from hybgrax.quality import (CandidateBank, QParams, QTerms, WeakLabels, compute_terms,
                             make_candidate_bank, score_bank, score_candidates, score_pose,
                             weak_labels)
from hybgrax.render import render_open, render_pose, render_sweep

__version__ = "0.1.0"

_PIPELINE = ("HybGrasp", "RankedGrasps", "VARIANTS")

__all__ = [
    "HybGrasp", "RankedGrasps", "VARIANTS",
    "CandidateBank", "CandidateGrid", "Finger", "GripperSpec", "PAPER_GRIPPERS", "PRESETS",
    "QParams", "QTerms", "SIM_GRIPPERS", "WeakLabels", "coarse_grid", "compute_terms",
    "exhaustive_grid", "fill_depth_holes", "fine_grid", "get_gripper", "load_gripper",
    "make_candidate_bank", "make_grid", "make_gripper", "named_grid", "object_mask_from_depth",
    "render_open", "render_pose", "render_sweep", "resolve_gripper", "save_gripper",
    "score_bank", "score_candidates", "score_pose", "training_grid", "weak_labels",
]


def __getattr__(name):  # the pipeline, imported on first use (module docstring)
    if name in _PIPELINE:
        from hybgrax import pipeline
        return getattr(pipeline, name)
    raise AttributeError(f"module 'hybgrax' has no attribute {name!r}")
