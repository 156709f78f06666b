"""Evaluation above the pipeline: physics methods, the trial runner, the demo.

* ``rgbd``: the pipeline's variants as physics methods that see only the RGB-D image
  (``hybgrasp``, ``gadanext``, ``drlr``, ``rule``, ``pm``);
* ``methods``: the method interface, ``get_method`` / ``register_method``, and the oracles that
  see the true mask or its centroid (``rule-oracle``, ``pm-oracle``, ``gadanext-oracle``, …);
* ``runner``: ``evaluate`` — SR and CFR of a method over an object set, in worker processes;
* ``demo``: ``run_demo``, behind ``hybgrax demo``.
"""

from hybgrax.eval.methods import Method, Proposal, get_method, register_method
from hybgrax.eval.runner import EvalReport, evaluate

__all__ = ["EvalReport", "Method", "Proposal", "evaluate", "get_method", "register_method"]
