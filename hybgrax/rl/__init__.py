"""DRLR: the refinement environment (gymnax), in-JAX PPO, greedy refinement and its driver.

Pure, jittable core: ``RefineEnv`` / ``EnvParams`` (``env``), ``make_train`` / ``PPOConfig`` /
``PPOHParams`` (``ppo``), ``refine`` (``refine``), mask generation (``masks``). All file I/O in
one edge module, ``io``: runner checkpoints and the metrics log (through
``hybgrax.train.common``'s, the one mechanism of every trainer), ``save_policy`` /
``load_policy``, ``load_mask_set``; ``train_chunked`` (``driver``) calls it between chunks.
"""

from hybgrax.rl.driver import TrainResult, train_chunked
from hybgrax.rl.env import (ACTIONS, EnvParams, EnvState, RefineEnv, apply_action,
                            compute_weak_labels, make_env_params, sample_initial_pose)
from hybgrax.rl.io import Policy, load_mask_set, load_policy, save_policy
from hybgrax.rl.masks import MaskSet, shape_bank, shape_mask, split_indices
from hybgrax.rl.networks import ConvActorCritic, PatchActorCritic, make_network
from hybgrax.rl.ppo import (PPOConfig, PPOHParams, RunnerState, compute_gae, make_train,
                            make_trainer, stack_hparams)
from hybgrax.rl.refine import RefineResult, evaluate_refinement, refine, refine_policy

__all__ = [
    "ACTIONS", "ConvActorCritic", "EnvParams", "EnvState", "MaskSet", "PPOConfig", "PPOHParams",
    "PatchActorCritic", "Policy", "RefineEnv", "RefineResult", "RunnerState", "TrainResult",
    "apply_action", "compute_gae", "compute_weak_labels", "evaluate_refinement",
    "load_mask_set", "load_policy", "make_env_params", "make_network", "make_train",
    "make_trainer", "refine", "refine_policy", "sample_initial_pose", "save_policy",
    "shape_bank", "shape_mask", "split_indices", "stack_hparams", "train_chunked",
]
