"""One grasp trial in pybullet: settle a scene, look at it, execute a planar grasp, judge it.

A ``Scene`` owns one pybullet client (DIRECT). ``Scene.setup(objects, seed, grippers)`` loads the
table plane, the grippers (parked far away) and the objects at seeded random poses, lets them
settle, saves the state and renders the top-down RGB-D ``Observation``. ``Scene.trial(spec,
grasp)`` restores that state — so many grasps reuse one settle — and runs:

1. **approach**: the gripper, open at width w, is placed above everything at (x, y, yaw θ);
2. **descend** to the fingertip height ``z = max(h − grasp_depth, clearance)``, h the surface
   height at (x, y) read from the depth image (max over 3×3 pixels). The descent is checked
   kinematically: the open gripper is placed at heights from the top down to z in steps smaller
   than the finger height (so the boxes cover the whole vertical sweep) and any contact with an
   object or the table is a **collision** failure (nothing else is simulated);
3. **close**: fingers driven to the closed position with force-limited, velocity-limited
   position control, kept synchronised by gear constraints; no finger–object contact at the
   end is an **empty** failure;
4. **lift** 20 cm and **hold**; success when an object is still in contact with a finger and
   has risen by at least ``lift_height − success_margin``; otherwise **slipped**.

Calibration (``SimParams`` defaults; evidence: ``python experiments/bench_sim.py --calibration``
and ``tests/test_sim_trials.py``):

* time step 1/120 s, 20 solver iterations: 1/240 s gives the same outcome on every calibration
  case and is ~2× slower;
* finger force 15 N per finger (velocity 0.2 m/s), finger μ 1.0, object μ 1.0 (bullet multiplies
  them), every object's mass set to 0.1 kg (``object_mass``; the files range from 0.02 kg to
  1 kg, the mug), 1 mm collision margins;
* a 6 N / μ 0.6 grip also holds the calibration boxes but let a third of the random-test
  objects slip out (20 of 60 rule-based ``2f`` trials): their convex-hull sides are wedges
  (contact normals far from horizontal), so
  the outcome would be about friction, not about where the fingers go. With 15 N / μ 1.0 slips
  fall to 1–11 % and the failures that remain are the ones the paper is about.

Outcomes on the calibration box (8 × 3.5 × 4 cm, 0.1 kg, opening 6 cm; ``2f`` and ``3f-v1``):
centred across the narrow axis: success (rises 20 cm); the same grasp 3 cm off centre along the
closing axis: collision (a finger lands on the box); closing along the long axis (8 cm > 6 cm):
collision; 2, 3 and 4 cm off centre *along the long axis*: still success — with flat 2 cm wide
finger pads and this grip the torque of the offset is held (at 6 N / μ 0.6 the 4 cm case
slips). Grasp dependence therefore comes from geometry (collisions, empty closes) and from the
object's shape (slips on wedge-like sides), not from lever arms on flat boxes.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields, replace
from typing import NamedTuple

import numpy as np
from hybgrax.sim.bullet import p, pybullet_data, quiet

from hybgrax.grippers import GripperSpec
import hybgrax.sim.gripper_urdf as gu
from hybgrax.sim.camera import RGBD, Camera, render
from hybgrax.sim.objects import (ObjectLoadError, ObjectSpec, SettleError, load_object,
                                 size_category)

__all__ = ["SimParams", "Grasp", "TrialResult", "Observation", "Scene", "CAUSES"]

CAUSES = ("ok", "collision", "empty", "slipped")
# a scene whose objects do not settle in view (a tall mesh that falls over and rolls out of
# the camera's ±15 cm, a target pushed off by clutter) is dropped again, at poses drawn
# next from the same seed, up to this many times before ``SettleError``
SETTLE_DROPS = 3


@dataclass(frozen=True)
class SimParams:
    """Physics and protocol constants (see the module docstring for the calibration)."""

    time_step: float = 1.0 / 120
    solver_iterations: int = 20
    finger_force: float = 15.0  # N per finger
    finger_velocity: float = 0.2  # m/s
    finger_friction: float = 1.0
    # torsional friction of the finger pads, m (× normal force; 0: Bullet's point contacts,
    # which resist a turn about the closing line only through several contact points)
    finger_spinning_friction: float = 0.0
    object_friction: float = 1.0
    object_mass: float | None = 0.1  # kg for every object; None keeps the files' masses
    rolling_friction: float = 1e-4  # objects, so that spheres settle
    finger_height: float = gu.FINGER_HEIGHT
    grasp_depth: float = 0.03  # m below the observed surface
    clearance: float = 0.003  # fingertips never go lower than this above the table
    lift_height: float = 0.20
    lift_velocity: float = 0.6  # m/s
    hold_time: float = 0.2  # s
    success_margin: float = 0.05  # m
    drop_region: float = 0.04  # objects dropped within ±this of the table centre, m
    settle_time: float = 2.0  # s at most
    camera: Camera = field(default_factory=Camera)

    def changed(self, settings) -> "SimParams":
        """A copy with fields set from ``"KEY=VALUE"`` strings (the CLI's ``--physics``), e.g.
        ``["finger_spinning_friction=0.001", "finger_force=10"]``. Every field but ``camera``
        may be set; values are finite numbers ≥ 0 (``time_step``, ``finger_force``,
        ``finger_velocity``, ``lift_velocity`` > 0; ``solver_iterations`` a positive
        integer; ``object_mass`` > 0 kg, or ``none`` to keep the object files' masses).

        Raises:
          ValueError: naming the setting, for an unknown field or a bad value.
        """
        names = [f.name for f in fields(self) if f.name != "camera"]
        positive = {"time_step", "finger_force", "finger_velocity", "lift_velocity",
                    "solver_iterations", "object_mass"}
        kw = {}
        for item in settings:
            key, eq, text = (part.strip() for part in str(item).partition("="))
            if not eq or key not in names:
                raise ValueError(f"--physics {item!r}: expected KEY=VALUE with KEY one of "
                                 f"{', '.join(names)}")
            if key == "object_mass" and text.lower() == "none":
                kw[key] = None
                continue
            try:
                value = int(text) if key == "solver_iterations" else float(text)
            except ValueError:
                kind = "an integer" if key == "solver_iterations" else "a number"
                raise ValueError(f"--physics {item!r}: {key} must be {kind}, got "
                                 f"{text!r}") from None
            if not math.isfinite(value) or value < 0 or (key in positive and value == 0):
                bound = "> 0" if key in positive else "≥ 0"
                raise ValueError(f"--physics {item!r}: {key} must be finite and {bound}")
            kw[key] = value
        return replace(self, **kw)


class Grasp(NamedTuple):
    """A planar grasp in the world: centre (x, y) m, yaw theta rad, opening width m."""

    x: float
    y: float
    theta: float
    width: float


class TrialResult(NamedTuple):
    """Outcome of one trial.

    success: bool. cause: one of CAUSES. hit: what a collision touched ("object", "table")
    and with which gripper link; z: fingertip height of the grasp, m; rise: how far the best
    object rose, m; width: the width actually used (clamped to the spec), m; steps: simulation
    steps; timings: wall seconds per phase (descend, close, lift).
    """

    success: bool
    cause: str
    hit: str
    z: float
    rise: float
    width: float
    steps: int
    timings: dict


class Observation(NamedTuple):
    """What a method sees: the frame, the camera and which body ids are objects."""

    frame: RGBD
    camera: Camera
    object_ids: tuple
    target: int  # the object to grasp (the first one)

    def object_mask(self, source: str = "seg", min_height: float = 0.005) -> np.ndarray:
        """(S, S) bool mask of all objects, from the segmentation or from depth heights."""
        if source == "seg":
            return np.isin(self.frame.seg, np.asarray(self.object_ids))
        if source == "depth":
            return self.frame.height > min_height
        raise ValueError(f"mask source must be 'seg' or 'depth', got {source!r}")

    def target_centroid(self) -> tuple[float, float]:
        """World (x, y) of the target's mask centroid (table-plane back-projection)."""
        rows, cols = np.nonzero(self.frame.seg == self.target)
        if rows.size == 0:
            raise ValueError("the target object is not visible in the frame")
        return tuple(float(v) for v in self.camera.pixel_to_world(cols.mean(), rows.mean()))


class Scene:
    """A pybullet world for trials. Not thread-safe; one per process (DIRECT mode)."""

    def __init__(self, params: SimParams = SimParams()):
        self.params = params
        with quiet():
            self.client = p.connect(p.DIRECT)
        self._grippers: dict[str, tuple[int, GripperSpec]] = {}
        self._state = None
        self.objects: list[int] = []
        self.specs: list[ObjectSpec] = []
        self.categories: list[str] = []
        self.obs: Observation | None = None

    def close(self):
        """Disconnect the pybullet client (idempotent)."""
        if self.client is not None:
            p.disconnect(self.client)
            self.client = None

    def __del__(self):  # best effort
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ world
    def _reset_world(self):
        c, prm = self.client, self.params
        p.resetSimulation(physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=prm.time_step,
                                    numSolverIterations=prm.solver_iterations,
                                    deterministicOverlappingPairs=1, physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        with quiet():
            self.plane = p.loadURDF(f"{pybullet_data.getDataPath()}/plane.urdf",
                                    physicsClientId=c)
        self._grippers = {}
        self._state = None

    def _add_gripper(self, spec: GripperSpec, slot: int) -> int:
        prm = self.params
        g = gu.load_gripper_body(spec, self.client, finger_height=prm.finger_height,
                                 finger_force=prm.finger_force,
                                 finger_velocity=prm.finger_velocity,
                                 friction=prm.finger_friction,
                                 spinning_friction=prm.finger_spinning_friction)
        self._park(g, spec, slot)
        return g

    def _park(self, g, spec, slot):
        c = self.client
        p.resetBasePositionAndOrientation(g, [5.0 + slot, 5.0, 0.0], [0, 0, 0, 1],
                                          physicsClientId=c)
        p.resetJointState(g, gu.LIFT_JOINT, 0.5, physicsClientId=c)
        for j in gu.finger_joints(spec):
            p.resetJointState(g, j, float(spec.width_max) / float(spec.px_per_m) / 2,
                              physicsClientId=c)

    def setup(self, objects: list[ObjectSpec], seed: int, grippers=()) -> Observation:
        """Build, settle, save and render a scene.

        Args:
          objects: one (or a few, cluttered) objects; the first is the target.
          seed: integer seed for the poses (deterministic).
          grippers: every GripperSpec the trials on this scene will use.

        Raises:
          ObjectLoadError: an object cannot be loaded or is degenerate; its subclass
            SettleError: the objects did not settle in view in ``SETTLE_DROPS`` drops
            (``object_name`` says which).
        """
        if not objects:
            raise ValueError("a scene needs at least one object")
        c, prm = self.client, self.params
        from hybgrax.grippers import gripper_to_dict
        seen = {}
        for spec in grippers:
            d = gripper_to_dict(spec)
            if spec.name in seen and seen[spec.name] != d:
                raise ValueError(f"two different grippers are both named {spec.name!r}; "
                                 f"give them distinct names")
            seen[spec.name] = d
        rng = np.random.default_rng(seed)
        for drop in range(1, SETTLE_DROPS + 1):  # the same rng: deterministic for a seed
            self._reset_world()
            for i, spec in enumerate({s.name: s for s in grippers}.values()):
                self._grippers[spec.name] = (self._add_gripper(spec, i), spec)
            self._drop(objects, rng)
            try:
                self._settle(rng)
                break
            except SettleError as e:
                if drop == SETTLE_DROPS:
                    e.args = (f"{e.args[0]}; {SETTLE_DROPS} drops tried",)
                    raise
        self._state = p.saveState(physicsClientId=c)
        frame = render(prm.camera, c)
        for body, obj in zip(self.objects, objects):  # size class from the visible extent
            rows, cols = np.nonzero(frame.seg == body)
            ext = (max(np.ptp(rows), np.ptp(cols)) + 1) / prm.camera.px_per_m if rows.size else 0
            self.categories.append(obj.category or size_category(ext))
        self.obs = Observation(frame=frame, camera=prm.camera, object_ids=tuple(self.objects),
                               target=self.objects[0])
        return self.obs

    def _drop(self, objects, rng):
        """Load ``objects`` above the table at poses drawn from ``rng``, each set down 5 mm
        above the last."""
        c, prm = self.client, self.params
        self.objects, self.specs, self.categories = [], list(objects), []
        for obj in objects:
            xy = rng.uniform(-prm.drop_region, prm.drop_region, 2)
            yaw = rng.uniform(-math.pi, math.pi)
            orn = p.getQuaternionFromEuler([0, 0, yaw])
            try:
                body = load_object(obj, c, [xy[0], xy[1], 0.5], orn)
            except ObjectLoadError as e:
                e.object_name = obj.name
                raise
            # the base pybullet reports and resets is the centre of mass, which a URDF's
            # inertial origin may put off the link origin it was loaded at (teddy_vhacd's:
            # 1.5 cm up at half scale): lift from where it is, not from 0.5 m
            lo, hi = p.getAABB(body, -1, physicsClientId=c)
            com = p.getBasePositionAndOrientation(body, physicsClientId=c)[0]
            z0 = com[2] - lo[2] + 0.005 + 0.1 * len(self.objects)
            p.resetBasePositionAndOrientation(body, [com[0], com[1], z0], orn,
                                              physicsClientId=c)
            if prm.object_mass is not None:
                p.changeDynamics(body, -1, mass=prm.object_mass, physicsClientId=c)
            own = p.getDynamicsInfo(body, -1, physicsClientId=c)  # the file's frictions
            roll, spin = max(prm.rolling_friction, own[6]), max(prm.rolling_friction, own[7])
            p.changeDynamics(body, -1, lateralFriction=prm.object_friction,
                             rollingFriction=roll, spinningFriction=spin, physicsClientId=c)
            self.objects.append(body)

    def _settle(self, rng):
        c, prm = self.client, self.params
        n_max = int(prm.settle_time / prm.time_step)
        still = 0
        for i in range(n_max):
            p.stepSimulation(physicsClientId=c)
            if i % 4:
                continue
            v = max(np.abs(np.r_[p.getBaseVelocity(b, physicsClientId=c)[0],
                                 p.getBaseVelocity(b, physicsClientId=c)[1]]).max()
                    for b in self.objects)
            still = still + 1 if v < 0.01 else 0
            if still >= 3:
                break
        for b, spec in zip(self.objects, self.specs):
            pos = p.getBasePositionAndOrientation(b, physicsClientId=c)[0]
            if abs(pos[0]) > 0.15 or abs(pos[1]) > 0.15 or pos[2] < -0.01:
                others = len(self.objects) - 1
                why = ("it fell through the table" if pos[2] < -0.01 else
                       "it left the camera's view, |x|, |y| ≤ 0.15 m" if not others else
                       f"it left the camera's view, |x|, |y| ≤ 0.15 m, pushed by the {others} "
                       f"other objects (fewer: --clutter)")
                err = SettleError(f"{spec.path}: object does not settle on the table "
                                  f"(ended at {np.round(pos, 3).tolist()}: {why})")
                err.object_name = spec.name
                raise err
        for b in self.objects:  # start trials from rest
            p.resetBaseVelocity(b, [0, 0, 0], [0, 0, 0], physicsClientId=c)

    # ------------------------------------------------------------------ trial
    def surface_height(self, x: float, y: float) -> float:
        """Max observed height (m) over the 3×3 pixels around world (x, y)."""
        cam, h = self.params.camera, self.obs.frame.height
        col, row = cam.world_to_pixel(x, y)
        r, cc = int(round(float(row))), int(round(float(col)))
        win = h[max(r - 1, 0):r + 2, max(cc - 1, 0):cc + 2]
        return float(win.max()) if win.size else 0.0

    def _contacts(self, g, bodies, links):
        c = self.client
        for b in bodies:
            for link in links:
                if p.getClosestPoints(g, b, 0.0, linkIndexA=link, physicsClientId=c):
                    return b, link
        return None

    def trial(self, spec: GripperSpec, grasp: Grasp, *, z: float | None = None,
              frames: list | None = None) -> TrialResult:
        """Execute ``grasp`` with gripper ``spec`` on the saved scene (see module docstring).

        Args:
          spec: a gripper passed to ``setup``.
          grasp: world grasp; width in metres (clamped to the spec's range).
          z: fingertip height override, m (default: from the depth image).
          frames: if a list, RGB pictures of the trial are appended to it ((240, 240, 3)
            uint8, ``picture``: after descent, close and lift, as far as the trial gets).

        Returns:
          TrialResult: ``cause`` one of CAUSES; z, rise, width in metres.
        """
        if self._state is None:
            raise ValueError("call setup() before trial()")
        if spec.name not in self._grippers:
            raise ValueError(f"gripper {spec.name!r} was not passed to setup()")
        c, prm = self.client, self.params
        g, spec = self._grippers[spec.name]
        fj = gu.finger_joints(spec)
        ppm = float(spec.px_per_m)
        lo, hi = float(spec.close_distance) / ppm, float(spec.width_max) / ppm / 2
        half = float(np.clip(grasp.width / 2, float(spec.width_min) / ppm / 2, hi))
        t0 = time.perf_counter()
        p.restoreState(self._state, physicsClientId=c)
        if z is None:
            z = max(self.surface_height(grasp.x, grasp.y) - prm.grasp_depth, prm.clearance)
        orn = p.getQuaternionFromEuler([0, 0, float(grasp.theta)])
        p.resetBasePositionAndOrientation(g, [grasp.x, grasp.y, 0.0], orn, physicsClientId=c)
        for j in fj:
            p.resetJointState(g, j, half, physicsClientId=c)
        top = max(p.getAABB(b, -1, physicsClientId=c)[1][2] for b in self.objects) + 0.01
        step = 0.8 * prm.finger_height
        levels = list(np.arange(max(top, z), z, -step)) + [z]
        links = [-1] + fj if spec.has_palm else fj
        hit = None
        for lv in levels:
            p.resetJointState(g, gu.LIFT_JOINT, float(lv), physicsClientId=c)
            hit = self._contacts(g, self.objects + [self.plane], links)
            if hit is not None:
                break
        t1 = time.perf_counter()
        res = dict(z=float(z), width=2 * half)
        if frames is not None:
            frames.append(self.picture())
        if hit is not None:
            what = "table" if hit[0] == self.plane else "object"
            part = "palm" if hit[1] == -1 else f"finger_{hit[1] - 1}"
            return TrialResult(False, "collision", f"{what}:{part}", rise=0.0, steps=0,
                               timings=dict(descend=t1 - t0, close=0.0, lift=0.0), **res)
        p.setJointMotorControl2(g, gu.LIFT_JOINT, p.POSITION_CONTROL, targetPosition=float(z),
                                force=500.0, maxVelocity=prm.lift_velocity, physicsClientId=c)
        p.setJointMotorControlArray(g, fj, p.POSITION_CONTROL, targetPositions=[lo] * len(fj),
                                    forces=[prm.finger_force] * len(fj), physicsClientId=c)
        for j in fj:
            p.setJointMotorControl2(g, j, p.POSITION_CONTROL, targetPosition=lo,
                                    force=prm.finger_force, maxVelocity=prm.finger_velocity,
                                    physicsClientId=c)
        steps = 0
        n_close = int(((half - lo) / prm.finger_velocity + 0.15) / prm.time_step)
        still = 0
        for k in range(n_close):
            p.stepSimulation(physicsClientId=c)
            steps += 1
            q = p.getJointState(g, fj[0], physicsClientId=c)
            if q[0] <= lo + 1e-3:
                break
            still = still + 1 if abs(q[1]) < 0.01 and k >= 3 else 0  # stopped by contact
            if still >= 4:
                break
        t2 = time.perf_counter()
        if frames is not None:
            frames.append(self.picture())
        if not any(p.getContactPoints(g, b, physicsClientId=c) for b in self.objects):
            return TrialResult(False, "empty", "", rise=0.0, steps=steps,
                               timings=dict(descend=t1 - t0, close=t2 - t1, lift=0.0), **res)
        z0 = [p.getBasePositionAndOrientation(b, physicsClientId=c)[0][2] for b in self.objects]
        p.setJointMotorControl2(g, gu.LIFT_JOINT, p.POSITION_CONTROL,
                                targetPosition=float(z) + prm.lift_height, force=500.0,
                                maxVelocity=prm.lift_velocity, physicsClientId=c)
        n_lift = int((prm.lift_height / prm.lift_velocity + prm.hold_time) / prm.time_step)
        for _ in range(n_lift):
            p.stepSimulation(physicsClientId=c)
            steps += 1
        t3 = time.perf_counter()
        if frames is not None:
            frames.append(self.picture())
        rises = [p.getBasePositionAndOrientation(b, physicsClientId=c)[0][2] - a
                 for b, a in zip(self.objects, z0)]
        held = [r >= prm.lift_height - prm.success_margin
                and bool(p.getContactPoints(g, b, physicsClientId=c))
                for b, r in zip(self.objects, rises)]
        ok = any(held)
        return TrialResult(ok, "ok" if ok else "slipped", "", rise=float(max(rises)),
                           steps=steps, timings=dict(descend=t1 - t0, close=t2 - t1,
                                                     lift=t3 - t2), **res)

    def picture(self, size: int = 240) -> np.ndarray:
        """(size, size, 3) uint8 RGB oblique view of the table centre (for README pictures)."""
        c = self.client
        view = p.computeViewMatrixFromYawPitchRoll([0, 0, 0.08], 0.5, 20, -15, 0, 2)
        proj = p.computeProjectionMatrixFOV(50, 1.0, 0.05, 3.0)
        img = p.getCameraImage(size, size, view, proj, renderer=p.ER_TINY_RENDERER,
                               physicsClientId=c)[2]
        return np.asarray(img, np.uint8).reshape(size, size, 4)[..., :3].copy()
