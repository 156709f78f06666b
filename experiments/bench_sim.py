"""Benchmark: pybullet grasp trials per second, on 1 and 2 worker processes.

Each worker settles ``--scenes`` single-object scenes (random-test objects) and runs ``--grasps``
grasps on each (saved state restored before every grasp): random centre within 1 cm of the
object's mask centroid, random angle, random width in the gripper's range. Reported:

* ``trial/s``: grasps per second of trial time alone (restore → descend → close → lift → hold);
* ``physics trial/s``: the same for the trials that were simulated (no descent collision), the
  honest figure for a grasp that closes and lifts;
* ``with settle``: grasps per second including the settle + render of their scene;
* the 1- and 2-worker aggregate rates (grasps / the slowest worker's elapsed time, process
  start-up excluded) and their ratio.

Usage: ``python experiments/bench_sim.py [--gripper 3f-v1] [--scenes 20] [--grasps 20]``.

The ``hybgrax synth`` benchmark (scenes/s with verified labels) is in ``bench_data.py``.

``--calibration`` instead prints the calibration evidence quoted in ``hybgrax/sim/trials.py``:
outcomes of hand-placed grasps on the calibration box (8 × 3.5 × 4 cm, 0.1 kg) and a bar
(12 × 3.5 × 4 cm) for the default ``SimParams`` and a few alternatives.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time

import numpy as np


def _work(args):
    gripper, start, scenes, grasps, seed = args
    from hybgrax.grippers import get_gripper
    from hybgrax.sim.objects import random_objects
    from hybgrax.sim.trials import Grasp, Scene, SimParams

    t_start = time.perf_counter()
    spec = get_gripper(gripper)
    objs = random_objects("test")
    rng = np.random.default_rng(seed + start)
    scene = Scene(SimParams())
    t_setup = t_trial = t_phys = 0.0
    n = n_phys = 0
    causes = {}
    ppm = float(spec.px_per_m)
    for k in range(start, start + scenes):
        t0 = time.perf_counter()
        obs = scene.setup([objs[k % len(objs)]], seed=k, grippers=[spec])
        t_setup += time.perf_counter() - t0
        x, y = obs.target_centroid()
        for _ in range(grasps):
            g = Grasp(x + rng.uniform(-0.01, 0.01), y + rng.uniform(-0.01, 0.01),
                      rng.uniform(0, 2 * np.pi),
                      rng.uniform(float(spec.width_min), float(spec.width_max)) / ppm)
            t0 = time.perf_counter()
            r = scene.trial(spec, g)
            dt = time.perf_counter() - t0
            t_trial += dt
            n += 1
            causes[r.cause] = causes.get(r.cause, 0) + 1
            if r.cause != "collision":
                t_phys += dt
                n_phys += 1
    scene.close()
    return dict(n=n, n_phys=n_phys, t_setup=t_setup, t_trial=t_trial, t_phys=t_phys,
                causes=causes, elapsed=time.perf_counter() - t_start)


def run(gripper: str, workers: int, scenes: int, grasps: int, seed: int = 0) -> dict:
    per = scenes // workers
    jobs = [(gripper, i * per, per, grasps, seed) for i in range(workers)]
    t0 = time.perf_counter()
    if workers == 1:
        parts = [_work(jobs[0])]
    else:
        with mp.get_context("spawn").Pool(workers) as pool:
            parts = pool.map(_work, jobs)
    wall = time.perf_counter() - t0
    tot = {k: sum(p[k] for p in parts) for k in ("n", "n_phys", "t_setup", "t_trial", "t_phys")}
    causes = {}
    for p in parts:
        for c, v in p["causes"].items():
            causes[c] = causes.get(c, 0) + v
    return dict(workers=workers, wall=wall, causes=causes, **tot,
                per_core=tot["n"] / tot["t_trial"],
                phys_per_core=tot["n_phys"] / max(tot["t_phys"], 1e-9),
                with_settle=tot["n"] / (tot["t_trial"] + tot["t_setup"]),
                aggregate=tot["n"] / max(p["elapsed"] for p in parts))


CASES = [("centred", 0.0, 0.0, False), ("3 cm off, closing axis", 0.0, 0.03, False),
         ("long axis", 0.0, 0.0, True), ("2 cm off, long axis", 0.02, 0.0, False),
         ("3 cm off, long axis", 0.03, 0.0, False), ("4 cm off, long axis", 0.04, 0.0, False)]


def calibration():
    import dataclasses
    import math
    import tempfile

    import pybullet as p

    from hybgrax.grippers import get_gripper
    from hybgrax.sim.objects import ObjectSpec, write_box_urdf
    from hybgrax.sim.trials import Grasp, Scene, SimParams

    base = SimParams(drop_region=0.0)
    variants = [("default", {}), ("1/240 s", dict(time_step=1 / 240)),
                ("6 N, mu 0.6", dict(finger_force=6.0, object_friction=0.6)),
                ("mass 0.3 kg", dict(object_mass=0.3))]
    tmp = tempfile.mkdtemp()
    print("rows: object, params; columns: " + " | ".join(c[0] for c in CASES))
    for size in ((0.08, 0.035, 0.04), (0.12, 0.035, 0.04)):
        path = write_box_urdf(f"{tmp}/box_{size[0]}.urdf", size, 0.1)
        for label, kw in variants:
            scene = Scene(dataclasses.replace(base, **kw))
            for name in ("2f", "3f-v1"):
                spec = get_gripper(name)
                scene.setup([ObjectSpec("box", path)], seed=0, grippers=[spec])
                pos, orn = p.getBasePositionAndOrientation(scene.objects[0],
                                                           physicsClientId=scene.client)
                yaw = p.getEulerFromQuaternion(orn)[2]
                row = []
                for _, along, across, long_axis in CASES:
                    th = yaw + (0 if long_axis else math.pi / 2)
                    x = pos[0] + along * math.cos(yaw) - across * math.sin(yaw)
                    y = pos[1] + along * math.sin(yaw) + across * math.cos(yaw)
                    r = scene.trial(spec, Grasp(x, y, th, 0.06))
                    row.append(f"{r.cause}({r.rise * 100:.0f}cm)" if r.cause != "collision"
                               else "collision")
                print(f"{size[0] * 100:.0f} cm box, {name:5s} {label:12s}: " + " | ".join(row))
            scene.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gripper", default="3f-v1")
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--calibration", action="store_true", help="print the calibration cases")
    args = ap.parse_args()
    if args.calibration:
        return calibration()
    print(f"gripper {args.gripper}, {args.scenes} scenes x {args.grasps} grasps (random-test)")
    res = {}
    for w in (1, 2):
        r = res[w] = run(args.gripper, w, args.scenes, args.grasps)
        print(f"{w} worker(s): {r['per_core']:7.1f} trial/s per core (trial time), "
              f"{r['phys_per_core']:6.1f} physics trial/s per core ({r['n_phys']}/{r['n']} "
              f"simulated), {r['with_settle']:6.1f}/s per core with settle; aggregate "
              f"{r['aggregate']:6.1f} trial/s ({r['wall']:.1f} s wall incl. start-up); "
              f"causes {r['causes']}")
    print(f"2-worker / 1-worker aggregate: {res[2]['aggregate'] / res[1]['aggregate']:.2f}x")


if __name__ == "__main__":
    main()
