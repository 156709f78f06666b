"""Run many physics trials of one method and gripper over an object set, in worker processes.

Trial ``i`` uses object ``objects[i % len(objects)]`` on a scene seeded ``seed * 1_000_003 + i``
(so a run is deterministic for a seed, whatever the number of workers): settle, observe,
``method.propose``, one graded trial. Objects that cannot be loaded or do not settle are reported
by name and counted in ``EvalReport.broken`` (load errors) or ``EvalReport.unsettled`` (scenes
that did not settle: an object fell or was pushed off the table); those trials are left out of
SR and CFR.

SR = successes / graded trials. CFR = collision failures / failures (the paper's "collision fail
rate"; 0 when there is no failure).

A method may **abstain** (``Proposal.abstain``: it finds no grasp it expects to be collision-free,
e.g. a box longer than every opening of a four-finger gripper). An abstained trial is a failure
with cause ``abstained`` — not a collision, since a robot that declines never touches the
object. Its best guess is still executed, for the record only: the record's ``executed``
holds that outcome, and ``EvalReport.executed`` the SR and CFR had every grasp been executed
(what a method that never abstains would have scored), so both policies are read off one run.

Clutter (``clutter=K > 1``): each scene holds the trial's object (the target, whose mask centroid
the methods grasp at) and K − 1 others drawn from the set with the scene's seed, dropped within
±(4 + 2(K − 1)) cm; a trial succeeds when *any* object is lifted (the bin-picking criterion), and
any contact during the descent, with any object, is a collision.

Look (``look="jacquard"``, ``hybgrax eval sim --look jacquard``): the frame the method sees is
re-rendered with a Jacquard-like appearance (``hybgrax.data.looks``: a procedural floor, one
object colour, light, a soft shadow, sensor noise) drawn from the trial's seed, after the scene
has settled, and its depth is tilted as a camera tilted by up to 25° would see the table
(``looks.tilt_ramp``; Jacquard's camera: about 18°); mask and physics are unchanged. It
measures what the look of the training data costs the system (the methods' networks see
colours they were not trained on) and whether the pipeline takes a tilted table in its
stride (they learnt level ones).

Sensor (``sensor="stereo"``, ``hybgrax eval sim --sensor stereo``): the depth the method sees
is read through the stereo model of our synthetic data (``with_sensor``: noise, 1 mm steps,
holes marked −1 on depth edges and as speckle), as a sensor 1 m above the table would give
it; the real Jacquard's stereo depth has such holes. The executor still reads the true scene.

Workers are ``multiprocessing`` *spawn* processes (JAX must not be forked), each with its own
``Scene`` (pybullet DIRECT) and its own copy of the method; ``workers=1`` runs in this process.
"""

from __future__ import annotations

import time
from typing import NamedTuple

from hybgrax.grippers import GripperSpec
from hybgrax.sim.objects import ObjectLoadError, ObjectSpec, SettleError
from hybgrax.sim.trials import Scene, SimParams

__all__ = ["EvalReport", "SENSORS", "evaluate", "outcome", "run_task", "summarize", "with_look",
           "with_sensor", "write_records"]


class EvalReport(NamedTuple):
    """sr, cfr: floats in [0, 1]; trials: graded trials; by_category: {cat: {sr, cfr, trials}};
    broken: {object name: message}; unsettled: {object name: message} of scenes that did not
    settle; records: one dict per trial; seconds: wall time; executed: {sr, cfr, trials,
    causes} had the abstained grasps been executed (module docstring)."""

    sr: float
    cfr: float
    trials: int
    by_category: dict
    broken: dict
    unsettled: dict
    records: list
    seconds: float
    executed: dict | None = None

    def to_json(self) -> dict:
        """The report as a JSON-able dict, without the per-trial records."""
        return dict(sr=self.sr, cfr=self.cfr, trials=self.trials, by_category=self.by_category,
                    broken=self.broken, unsettled=self.unsettled, seconds=round(self.seconds, 2),
                    executed=self.executed)


_WORKER: dict = {}


def _init(spec, method, params, look, max_tilt_deg, sensor):
    from hybgrax.workers import die_with_parent

    die_with_parent()
    _WORKER.update(scene=Scene(params), spec=spec, method=method, look=look,
                   max_tilt_deg=max_tilt_deg, sensor=sensor)


def with_look(scene: Scene, obs, look: str, seed: int, max_tilt_deg: float | None = None):
    """``obs`` in ``look`` (the module docstring), drawn from ``seed``: the RGB re-rendered and
    the depth tilted by up to ``max_tilt_deg`` (default ``hybgrax.data.looks.MAX_TILT_DEG``;
    0: none); ``"plain"`` returns ``obs`` itself. ``frame.height``, which the executor reads,
    stays the scene's."""
    if look == "plain":
        return obs
    import numpy as np

    from hybgrax.data.looks import MAX_TILT_DEG, render_look, sample_look, sample_tilt, tilt_ramp

    cam = scene.params.camera
    drawn = sample_look(np.random.default_rng([seed, 11]))
    rgb = render_look(drawn, cam, scene.client, scene.plane, scene.objects,
                      obs.frame.seg, obs.frame.height)
    tilt = sample_tilt(np.random.default_rng([seed, 13]),
                       MAX_TILT_DEG if max_tilt_deg is None else max_tilt_deg)
    depth = obs.frame.depth + tilt_ramp(tilt, cam.size, cam.px_per_m, cam.principal_point)
    return obs._replace(frame=obs.frame._replace(rgb=rgb, depth=depth.astype(np.float32)))


SENSORS = ("perfect", "stereo")


def with_sensor(obs, sensor: str, seed: int):
    """``obs`` with the depth the method sees read by ``sensor``: ``"perfect"`` returns it as
    rendered; ``"stereo"`` through the synthetic data's stereo model
    (``hybgrax.data.synth.stereo_depth``: noise σ = 1.5 mm at a 1 m range, correlated over
    3 × 3 pixels, 1 mm steps; half the pixels on depth edges and 0.2 % elsewhere dropped, as
    −1, Jacquard's mark), drawn from ``seed``. ``frame.height``, which the executor reads,
    stays the scene's."""
    if sensor == "perfect":
        return obs
    import numpy as np

    from hybgrax.data.synth import stereo_depth

    cam = obs.camera
    d = stereo_depth(obs.frame.depth, np.random.default_rng([seed, 17]),
                     offset=cam.height - 1.0)
    d[np.isnan(d)] = -1.0
    return obs._replace(frame=obs.frame._replace(depth=d))


def run_task(scene: Scene, spec: GripperSpec, method, index: int, obj: ObjectSpec | list,
             seed: int, look: str = "plain", max_tilt_deg: float | None = None,
             sensor: str = "perfect") -> dict:
    """One trial: settle ``obj`` (or a list, the first being the target) with ``seed``, let
    ``method`` propose on the frame rendered in ``look`` (``with_look``), grade it. A dict
    record."""
    t0 = time.perf_counter()
    objs = [obj] if isinstance(obj, ObjectSpec) else list(obj)
    obj = objs[0]
    try:
        obs = scene.setup(objs, seed, grippers=(spec,) + tuple(method.extra_grippers(spec)))
    except ObjectLoadError as e:
        return dict(index=index, object=e.object_name or obj.name, error=str(e),
                    error_kind="settle" if isinstance(e, SettleError) else "load")
    obs = with_sensor(with_look(scene, obs, look, seed, max_tilt_deg), sensor, seed)
    t1 = time.perf_counter()
    prop = method.propose(obs, spec, scene.trial)
    t2 = time.perf_counter()
    r = scene.trial(spec, prop.grasp, z=prop.z)
    t3 = time.perf_counter()
    g = prop.grasp
    return dict(index=index, object=obj.name, category=scene.categories[0], seed=seed,
                **outcome(prop, r),
                grasp=[round(float(v), 5) for v in (g.x, g.y, g.theta, g.width)],
                z=round(r.z, 4), rise=round(r.rise, 4), info=prop.info,
                seconds=dict(setup=t1 - t0, propose=t2 - t1, trial=t3 - t2))


def outcome(prop, result) -> dict:
    """A trial's graded outcome {success, cause, hit}: the executed result's, or, when the
    method abstained, a failure ``abstained`` with the executed result kept under
    ``executed`` for the record (module docstring)."""
    out = dict(success=bool(result.success), cause=result.cause, hit=result.hit)
    if prop.abstain:
        return dict(success=False, cause="abstained", hit="", executed=out)
    return out


def _task(args):
    index, obj, seed = args
    return run_task(_WORKER["scene"], _WORKER["spec"], _WORKER["method"], index, obj, seed,
                    _WORKER["look"], _WORKER["max_tilt_deg"], _WORKER["sensor"])


CAUSES = ("collision", "empty", "slipped", "abstained")


def _rates(recs):
    n = len(recs)
    succ = sum(r["success"] for r in recs)
    fails = n - succ
    coll = sum(r["cause"] == "collision" for r in recs)
    causes = {c: sum(r["cause"] == c for r in recs) for c in CAUSES}
    return dict(sr=succ / n if n else 0.0, cfr=coll / fails if fails else 0.0, trials=n,
                causes=causes)


def _as_executed(r):
    return dict(r, **r["executed"]) if "executed" in r else r


def summarize(records: list, seconds: float = 0.0) -> EvalReport:
    """Aggregate trial records (from ``run_task``) into an EvalReport."""
    graded = [r for r in records if "error" not in r]
    broken = {r["object"]: r["error"] for r in records if r.get("error_kind") == "load"}
    unsettled = {r["object"]: r["error"] for r in records if r.get("error_kind") == "settle"}
    cats = sorted({r["category"] for r in graded})
    by_cat = {c: _rates([r for r in graded if r["category"] == c]) for c in cats}
    tot = _rates(graded)
    return EvalReport(sr=tot["sr"], cfr=tot["cfr"], trials=tot["trials"], by_category=by_cat,
                      broken=broken, unsettled=unsettled,
                      records=sorted(records, key=lambda r: r["index"]),
                      seconds=seconds, executed=_rates([_as_executed(r) for r in graded]))


def _scene_objects(objects, i, seed, clutter):
    if clutter == 1:
        return objects[i % len(objects)]
    import numpy as np
    rng = np.random.default_rng([seed, 11])
    others = rng.choice(len(objects), size=clutter - 1, replace=len(objects) < clutter)
    return [objects[i % len(objects)]] + [objects[int(k)] for k in others]


def evaluate(objects: list[ObjectSpec], spec: GripperSpec, method, *, trials: int | None = None,
             seed: int = 0, workers: int = 1, params: SimParams = SimParams(),
             clutter: int = 1, progress: bool = False, look: str = "plain",
             max_tilt_deg: float | None = None, sensor: str = "perfect") -> EvalReport:
    """Run ``trials`` trials (default: one per object) and summarise them.

    Args:
      objects: the object set (``hybgrax.sim.objects.object_set``).
      spec: the gripper under test.
      method: a grasp-proposing method (``hybgrax.eval.methods``).
      trials: number of trials; objects are cycled.
      seed: integer seed of the run.
      workers: worker processes (1: in this process).
      params: simulation parameters.
      clutter: objects per scene (see module docstring).
      progress: show a tqdm progress bar (stderr).
      look: ``"plain"`` (the simulator's own render) or ``"jacquard"`` (module docstring).
      max_tilt_deg: the jacquard look's camera tilt range (``with_look``; None: the look's
        default, 25°).
      sensor: ``"perfect"`` (the rendered depth) or ``"stereo"`` (``with_sensor``).
    """
    if not objects:
        raise ValueError("no objects to evaluate on")
    n = len(objects) if trials is None else int(trials)
    if n < 1 or workers < 1:
        raise ValueError(f"trials and workers must be >= 1, got {n}, {workers}")
    if clutter < 1:
        raise ValueError(f"clutter must be >= 1, got {clutter}")
    from hybgrax.data.looks import LOOKS
    if look not in LOOKS:
        raise ValueError(f"look must be one of {', '.join(LOOKS)}, got {look!r}")
    if sensor not in SENSORS:
        raise ValueError(f"sensor must be one of {', '.join(SENSORS)}, got {sensor!r}")
    if max_tilt_deg is not None and not 0.0 <= max_tilt_deg < 90.0:
        raise ValueError(f"max_tilt_deg must be in [0, 90) degrees, got {max_tilt_deg}")
    if clutter > 1:
        import dataclasses
        params = dataclasses.replace(params, drop_region=params.drop_region + 0.02 * (clutter - 1))
    tasks = [(i, _scene_objects(objects, i, seed * 1_000_003 + i, clutter), seed * 1_000_003 + i)
             for i in range(n)]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n, desc=f"{method.name}/{spec.name}", unit="trial", leave=False)
    t0 = time.perf_counter()
    records = []
    if workers == 1:
        scene = Scene(params)
        try:
            for i, obj, s in tasks:
                records.append(run_task(scene, spec, method, i, obj, s, look, max_tilt_deg,
                                        sensor))
                if bar is not None:
                    bar.update(1)
        finally:
            scene.close()
    else:
        from hybgrax.workers import spawn_map

        init = (spec, method, params, look, max_tilt_deg, sensor)
        for rec in spawn_map(_task, tasks, workers, _init, init):
            records.append(rec)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return summarize(records, time.perf_counter() - t0)


def write_records(path: str, report: EvalReport) -> None:
    """Every trial record as one line of strict JSON (``hybgrax.jsonio``; atomic write)."""
    import os

    from hybgrax.images import check_output
    from hybgrax.jsonio import json_line

    check_output(path, image=False)
    tmp = f"{path}.tmp"
    with open(tmp, "w") as fh:
        for r in report.records:
            fh.write(json_line(r) + "\n")
    os.replace(tmp, path)
