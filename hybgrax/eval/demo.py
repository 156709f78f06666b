"""The demo: HybGrasp from RGB-D alone, in pybullet, for every paper gripper, with a picture.

``run_demo`` settles a few household test objects (``hybgrax.sim.household``: generated from
code that ships with the package), runs the shipped pipeline (``PipelineMethod("hybgrasp")``)
on each scene's rendered RGB-D image for each gripper, executes the grasp (descend, close, lift
20 cm, hold) and returns the per-gripper success rate, collision-fail rate and pipeline
milliseconds per grasp, plus a picture: one row per gripper, for each scene the top-down image
with the chosen grasp drawn, then the lifted frame (green border: held, red: failed).
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from hybgrax.grippers import PAPER_GRIPPERS, get_gripper

__all__ = ["DEMO_OBJECTS", "run_demo"]

# one of each kind of difficulty, from the household test split (never tuned on)
DEMO_OBJECTS = ("mug_3", "hammer_4", "box_3", "ball_5", "bowl_4", "block_3")


def _tile(img, size, ok=None):
    img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
    if ok is not None:
        cv2.rectangle(img, (1, 1), (size - 2, size - 2), (0, 170, 0) if ok else (200, 0, 0), 3)
    return img


def run_demo(*, grippers=PAPER_GRIPPERS, scenes: int = 3, seed: int = 0, variant="hybgrasp",
             progress: bool = True, size: int = 200) -> tuple[dict, np.ndarray]:
    """Run the demo.

    Args:
      grippers: preset names. scenes: how many of ``DEMO_OBJECTS`` (1–6). seed: scene seed.
      variant: the pipeline variant. progress: a tqdm bar on stderr. size: tile side, px.

    Returns:
      (results, picture): results = {gripper: {sr, cfr, trials, causes, ms_per_grasp, trials_detail}}
      with ``ms_per_grasp`` the median pipeline time after the first (compiling) call;
      picture = (G·size, 2·scenes·size, 3) uint8 RGB.
    """
    from hybgrax.eval.rgbd import PipelineMethod
    from hybgrax.eval.runner import _rates as rates, outcome  # as eval sim counts them
    from hybgrax.sim.household import household_objects
    from hybgrax.sim.trials import Scene
    from hybgrax.viz.overlay import draw_grasp

    if not 1 <= scenes <= len(DEMO_OBJECTS):
        raise ValueError(f"scenes must be in [1, {len(DEMO_OBJECTS)}], got {scenes}")
    by_name = {o.name: o for o in household_objects("test")}
    objs = [by_name[n] for n in DEMO_OBJECTS[:scenes]]
    specs = [get_gripper(g) for g in grippers]
    method = PipelineMethod(variant)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(specs) * len(objs), desc="demo", unit="grasp", leave=False)
    scene, results, rows = Scene(), {}, []
    try:
        for spec in specs:
            tiles, recs, times = [], [], []
            for i, obj in enumerate(objs):
                obs = scene.setup([obj], seed * 1_000_003 + i, grippers=[spec])
                t0 = time.perf_counter()
                prop = method.propose(obs, spec, scene.trial)
                times.append(1e3 * (time.perf_counter() - t0))
                frames: list = []
                r = scene.trial(spec, prop.grasp, z=prop.z, frames=frames)
                rec = dict(object=obj.name, **outcome(prop, r))
                recs.append(rec)
                info = prop.info
                top = obs.frame.rgb
                if "col" in info:
                    top = draw_grasp(top, spec, info["col"], info["row"],
                                     np.radians(info["theta_deg"]), info["width_px"])[..., ::-1]
                tiles += [_tile(top, size), _tile(frames[-1], size, rec["success"])]
                if bar is not None:
                    bar.set_postfix_str(f"{spec.name} {obj.name}: {rec['cause']}")
                    bar.update(1)
            rows.append(np.concatenate(tiles, axis=1))
            results[spec.name] = dict(
                rates(recs), trials_detail=recs,
                ms_per_grasp=float(np.median(times[1:] if len(times) > 1 else times)))
    finally:
        scene.close()
        if bar is not None:
            bar.close()
    return results, np.concatenate(rows, axis=0)
