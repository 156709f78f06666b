"""Flax models: GR-ConvNet (where to grasp, parallel gripper) and GAdaNext (θ, w for a gripper)."""

from hybgrax.models.gadanext import (GAdaNext, GAdaNextConfig, count_params,
                                     gripper_mask_channel)
from hybgrax.models.grconvnet import (GRConvNet, GRConvNetConfig, GraspPeaks, grasp_targets,
                                      postprocess)

__all__ = ["GAdaNext", "GAdaNextConfig", "GRConvNet", "GRConvNetConfig", "GraspPeaks",
           "count_params", "grasp_targets", "gripper_mask_channel", "postprocess"]
