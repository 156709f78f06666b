"""Physics trials in pybullet: gripper URDFs from specs, object sets, grasp trials, methods.

``gripper_urdf`` builds a URDF from a ``GripperSpec``; ``objects`` provides the object sets
(random_urdfs split by ``split_of``, named objects, user folders); ``trials.Scene`` settles a
scene, renders it and runs grasp trials; ``methods`` holds the grasp-proposing methods (rule-based,
parallel-model baseline) and ``runner.evaluate`` measures SR and CFR over many trials.
"""

from hybgrax.sim.camera import Camera, crop_patch
from hybgrax.sim.gripper_urdf import write_gripper_urdf
from hybgrax.sim.methods import (ParallelModel, Proposal, RuleBased, get_method, patch_at,
                                 register_method)
from hybgrax.sim.objects import (ObjectLoadError, ObjectSpec, folder_objects, named_objects,
                                 object_set, random_objects, split_of)
from hybgrax.sim.runner import EvalReport, evaluate
from hybgrax.sim.trials import Grasp, Observation, Scene, SimParams, TrialResult

__all__ = [
    "Camera", "EvalReport", "Grasp", "ObjectLoadError", "ObjectSpec", "Observation",
    "ParallelModel", "Proposal", "RuleBased", "Scene", "SimParams", "TrialResult", "crop_patch",
    "evaluate", "folder_objects", "get_method", "named_objects", "object_set",
    "patch_at", "random_objects", "register_method", "split_of", "write_gripper_urdf",
]
# hybgrax.sim.gripper_urdf stays the module (its function gripper_urdf is not re-exported).
