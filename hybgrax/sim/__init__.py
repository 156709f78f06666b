"""The physics substrate in pybullet: gripper URDFs from specs, object sets, camera, trials.

``gripper_urdf`` builds a URDF from a ``GripperSpec``; ``objects`` provides the object sets
(random_urdfs split by ``split_of``, named objects, user folders); ``camera`` renders top-down
RGB-D; ``trials.Scene`` settles a scene, renders it and runs grasp trials. It sits below
``hybgrax.data`` (synthesis uses it); the grasp-proposing methods and the runner that measures
SR and CFR are evaluation, above the pipeline, in ``hybgrax.eval``.
"""

from hybgrax.sim.camera import Camera, crop_world_patch
from hybgrax.sim.gripper_urdf import write_gripper_urdf
from hybgrax.sim.objects import (ObjectLoadError, ObjectSpec, folder_objects, named_objects,
                                 object_set, random_objects, split_of)
from hybgrax.sim.trials import Grasp, Observation, Scene, SimParams, TrialResult

__all__ = [
    "Camera", "Grasp", "ObjectLoadError", "ObjectSpec", "Observation", "Scene", "SimParams",
    "TrialResult", "crop_world_patch", "folder_objects", "named_objects", "object_set",
    "random_objects", "split_of", "write_gripper_urdf",
]
# hybgrax.sim.gripper_urdf stays the module (its function gripper_urdf is not re-exported).
