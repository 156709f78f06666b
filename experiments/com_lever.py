"""Where the pipeline's grasps sit relative to the object's centre of mass, per trial outcome:
why grasps on thin-barred objects (the household frame family) slip.

For each trial the object settles, HybGrasp proposes from the rendered RGB-D image alone (as
``hybgrax eval sim --method hybgrasp``), and the trial runs. The script then reports, beside
the outcome:

* ``d``, the horizontal distance from the grasp centre to the object's centre of mass
  (pybullet's base position: the inertial frame);
* ``|cos|``, the alignment of the closing axis (the grasp's yaw θ) with the direction to the
  centre of mass (1: the axis points at it);
* ``arm = d·|sin|``, the centre of mass's distance from the closing axis. Gravity then turns
  the object about that axis, and only the finger pads' torsional friction resists it.

It prints the means per outcome.

    python experiments/com_lever.py --objects household-dev:frame --gripper 2f --trials 36

Fourteenth session (2026-12-20), that command: 28 ok (mean d 5.1 cm, |cos| 0.86, arm 2.2
cm) and 8 slipped (d 7.6 cm, |cos| 0.26, arm 6.8 cm). Six of the slips were trivets grasped
on an outer bar, the closing axis nearly perpendicular to the direction of the centre of
mass (|cos| ≤ 0.13, arm 7.2–8.3 cm). The other two had the axis toward it: a trivet closed at
2.2 cm and a picture frame, with arms of 3.5 and 4.0 cm. On two of those trivets (trials 13
and 16) no point near the centroid had a feasible pose on the observed mask. The exhaustive
rule, tried there as a fallback after DRLR (not kept), found none there either. It only
moved trial 16's grasp to another outer bar.

Choosing by the lever does not help. I tried a cascade that did not stop at a feasible pose
whose lever exceeded 3 cm (15 px) and took the feasible pose with the shortest lever (not
kept). Over the frame family's dev objects, 200 trials per gripper (`tune_pipeline_dev.py
--trials 200 --objects household-dev:frame`), it scored 74.5 % mean against 75.0 %: 2f 73.5 →
71.0, 3f-v1 88.0 → 86.0, 3f-v2 89.0 → 89.5, 4f-v1 66.0 → 67.0, 4f-v2 58.5 → 59.0. The
lever goes with the slips, but the short-lever grasps on offer were no better.
"""

from __future__ import annotations

import argparse
import math

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="household-dev:frame")
    ap.add_argument("--gripper", default="2f")
    ap.add_argument("--trials", type=int, default=36)
    ap.add_argument("--seed", type=int, default=1000, help="trial i settles with seed + i")
    ap.add_argument("--method", default="hybgrasp")
    args = ap.parse_args()

    import pybullet as p

    from hybgrax.eval.methods import get_method
    from hybgrax.grippers import get_gripper
    from hybgrax.sim.objects import object_set
    from hybgrax.sim.trials import Scene

    objs = object_set(args.objects)
    spec = get_gripper(args.gripper)
    method = get_method(args.method)
    scene = Scene()
    rows = []
    try:
        for i in range(args.trials):
            obj = objs[i % len(objs)]
            obs = scene.setup([obj], args.seed + i, grippers=(spec,))
            com, _ = p.getBasePositionAndOrientation(obs.object_ids[0],
                                                     physicsClientId=scene.client)
            prop = method.propose(obs, spec, scene.trial)
            g = prop.grasp
            cause = "abstained" if prop.abstain else scene.trial(spec, g, z=prop.z).cause
            dx, dy = com[0] - g.x, com[1] - g.y
            d = math.hypot(dx, dy)
            phi = math.atan2(dy, dx) - g.theta
            cos, arm = (abs(math.cos(phi)), d * abs(math.sin(phi))) if d > 1e-4 else (1.0, 0.0)
            rows.append((cause, d, cos, arm))
            print(f"{i:4d} {obj.name:14s} {cause:10s} d {100 * d:5.1f} cm  |cos| {cos:.2f}  "
                  f"arm {100 * arm:4.1f} cm  width {100 * g.width:4.1f} cm", flush=True)
    finally:
        scene.close()
    for cause in sorted({r[0] for r in rows}):
        sel = np.array([r[1:] for r in rows if r[0] == cause])
        print(f"{cause:10s} {len(sel):4d} trials: mean d {100 * sel[:, 0].mean():.1f} cm, "
              f"|cos| {sel[:, 1].mean():.2f}, arm {100 * sel[:, 2].mean():.1f} cm")


if __name__ == "__main__":
    main()
