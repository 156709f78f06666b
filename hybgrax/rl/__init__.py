"""DRLR: the refinement environment (gymnax), in-JAX PPO, greedy refinement and its driver.

Pure, jittable core: ``RefineEnv`` (``env``; its pure parts ``EnvParams``, ``apply_action``, …
in ``mdp``), ``make_train`` / ``PPOConfig`` / ``PPOHParams`` (``ppo``), ``refine``
(``refine``), mask generation (``masks``). All file I/O in one edge module, ``io``: runner
checkpoints and the metrics log (through ``hybgrax.train.common``'s, the one mechanism of every
trainer), ``save_policy`` / ``load_policy``, ``load_mask_set``; ``train_chunked`` (``driver``)
calls it between chunks.

Inference (``refine``, gymnax-free) is imported with the package; the other names on first use
(PEP 562), so that the pipeline and the CLI do not import gymnax, PPO and the trainers
(≈ 2 s at every start); ``from hybgrax.rl import make_train`` works as before. ``refine`` is
imported eagerly also because it names both a submodule and its function: the function must
win, whichever is imported first.
"""

import importlib

from hybgrax.rl.refine import RefineResult, evaluate_refinement, refine, refine_policy

_EXPORTS = {
    "driver": ("TrainResult", "train_chunked"),
    "env": ("RefineEnv",),
    "mdp": ("ACTIONS", "EnvParams", "EnvState", "apply_action", "compute_weak_labels",
            "make_env_params", "sample_initial_pose"),
    "io": ("Policy", "load_mask_set", "load_policy", "save_policy"),
    "masks": ("MaskSet", "shape_bank", "shape_mask", "split_indices"),
    "networks": ("ConvActorCritic", "PatchActorCritic", "make_network"),
    "ppo": ("PPOConfig", "PPOHParams", "RunnerState", "compute_gae", "make_train",
            "make_trainer", "stack_hparams"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted([*_MODULE_OF, "RefineResult", "evaluate_refinement", "refine", "refine_policy"])


def __getattr__(name):
    if name in _MODULE_OF:
        value = getattr(importlib.import_module(f"hybgrax.rl.{_MODULE_OF[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'hybgrax.rl' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
