"""A pybullet URDF built from a ``GripperSpec`` at its physical scale.

Lengths in the spec are patch pixels; the URDF is in metres, ``m = px / spec.px_per_m``.

Kinematic tree (all joints prismatic, one body)::

    mount (fixed base, placed at the grasp's (x, y, yaw) on the table plane, z = 0)
      └─ lift  — prismatic along world +z; joint value = height of the fingertips' bottom
         palm
           ├─ finger_0 — prismatic along the finger's ray (outwards); value = inner-face distance
           ├─ finger_1      from the gripper's centre, i.e. w / 2 at opening width w
           └─ ...

Why a fixed base with a lift joint rather than a free body driven by a constraint: the base can
be teleported to any (x, y, θ) with ``resetBasePositionAndOrientation`` at no cost, the lift and
finger joints are position-controlled motors (stiff, force-limited, no constraint drift), and the
reduced-coordinate solver keeps the fingers exactly on their rays at large time steps. That is
what makes large steps (fast trials) stable.

Fingers are boxes: ``finger_length`` along the closing axis, ``finger_thickness`` across it and
``finger_height`` (default 5 cm) vertically, bottom at the lift joint's height. The finger's
inner face sits at the joint value, so opening to w means every finger joint at ``w / 2``; the
joint range is [close_distance, width_max / 2]. Synchronised closing (a self-centring chuck, like
a parallel gripper's linkage) is enforced by gear constraints finger_0 ↔ finger_i, added after
loading (``add_finger_gears``), plus a shared position target.

Palm: when the spec has one, a collision box of the same height as the fingers at the spec's
palm rectangle (the 2D spec treats it as part of the open footprint, so it must collide the same
way). Without one, the palm is a thin plate above the fingers with inertia and a visual only:
no collision, because the 2D spec knows nothing about it.
"""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np

from hybgrax.grippers import GripperSpec

__all__ = ["gripper_urdf", "write_gripper_urdf", "load_gripper_body", "FINGER_HEIGHT",
           "LIFT_JOINT", "finger_joints"]

FINGER_HEIGHT = 0.05  # m
LIFT_JOINT = 0  # joint index of the lift; fingers are joints 1..F
FINGER_MASS = 0.05  # kg
PALM_MASS = 0.3  # kg


def finger_joints(spec: GripperSpec) -> list[int]:
    """Joint indices of the fingers in the loaded body, in spec order."""
    return list(range(1, spec.num_fingers + 1))


def _box_inertia(mass, sx, sy, sz) -> str:
    ixx = mass * (sy * sy + sz * sz) / 12
    iyy = mass * (sx * sx + sz * sz) / 12
    izz = mass * (sx * sx + sy * sy) / 12
    return (f'<inertia ixx="{ixx:.6g}" iyy="{iyy:.6g}" izz="{izz:.6g}" '
            'ixy="0" ixz="0" iyz="0"/>')


def _box(tag, xyz, size, color=None, mat_name="m") -> str:
    x, y, z = xyz
    sx, sy, sz = size
    mat = ""
    if color is not None:
        mat = f'<material name="{mat_name}"><color rgba="{color}"/></material>'
    return (f'<{tag}><origin xyz="{x:.6g} {y:.6g} {z:.6g}" rpy="0 0 0"/>'
            f'<geometry><box size="{sx:.6g} {sy:.6g} {sz:.6g}"/></geometry>{mat}</{tag}>')


def gripper_urdf(spec: GripperSpec, *, finger_height: float = FINGER_HEIGHT,
                 finger_force: float = 20.0, finger_velocity: float = 0.25,
                 lift_force: float = 500.0, palm_plate: bool = True) -> str:
    """URDF text of ``spec`` (see module docstring for the frames).

    Args:
      spec: a concrete gripper.
      finger_height: vertical finger extent, metres.
      finger_force, finger_velocity: joint effort (N) and velocity (m/s) limits of the fingers.
      lift_force: effort limit of the lift joint, N.
      palm_plate: draw the (collision-free) palm plate above the fingers; off, the fingers can
        be seen from above (tests compare that view with ``render_pose``).

    Raises:
      ValueError: for a non-positive finger height.
    """
    spec.validate()
    if not finger_height > 0:
        raise ValueError(f"finger_height must be positive metres, got {finger_height!r}")
    ppm = float(spec.px_per_m)
    m = lambda v: float(v) / ppm  # noqa: E731
    h = float(finger_height)
    lo, hi = m(spec.close_distance), m(spec.width_max) / 2
    parts = [f'<?xml version="1.0"?>\n<robot name="{spec.name}">']
    parts.append('<link name="mount"><inertial><mass value="0"/>'
                 '<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>')
    # Palm.
    reach = max(m(spec.width_max) / 2 + m(ln) for ln in np.asarray(spec.finger_length))
    palm = [f'<link name="palm"><inertial><origin xyz="0 0 {h:.6g}"/><mass value="{PALM_MASS}"/>'
            f'{_box_inertia(PALM_MASS, 2 * reach, 2 * reach, 0.01)}</inertial>']
    if palm_plate:
        palm.append(_box("visual", (0, 0, h + 0.005), (2 * reach, 2 * reach, 0.01),
                         "0.35 0.35 0.4 1", "plate"))
    if spec.has_palm:
        c, s = np.asarray(spec.palm_center), np.asarray(spec.palm_size)
        for tag in ("visual", "collision"):
            palm.append(_box(tag, (m(c[0]), m(c[1]), h / 2), (m(s[0]), m(s[1]), h),
                             "0.4 0.4 0.4 1" if tag == "visual" else None, "palm"))
    palm.append("</link>")
    parts.append("".join(palm))
    parts.append(
        '<joint name="lift" type="prismatic"><parent link="mount"/><child link="palm"/>'
        '<origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>'
        f'<limit lower="-0.05" upper="1.5" effort="{lift_force:g}" velocity="2"/></joint>')
    for i, f in enumerate(spec.fingers()):
        a = math.radians(f.angle_deg)
        ln, t, off = m(f.length), m(f.thickness), m(f.offset)
        mass = FINGER_MASS
        geo = "".join(_box(tag, (ln / 2, 0, h / 2), (ln, t, h),
                           "0.85 0.45 0.1 1" if tag == "visual" else None, f"finger{i}")
                      for tag in ("visual", "collision"))
        parts.append(
            f'<link name="finger_{i}"><contact><lateral_friction value="1.0"/></contact>'
            f'<inertial><origin xyz="{ln / 2:.6g} 0 {h / 2:.6g}"/><mass value="{mass}"/>'
            f'{_box_inertia(mass, ln, t, h)}</inertial>{geo}</link>')
        ox, oy = -math.sin(a) * off, math.cos(a) * off
        parts.append(
            f'<joint name="finger_{i}" type="prismatic"><parent link="palm"/>'
            f'<child link="finger_{i}"/><origin xyz="{ox:.6g} {oy:.6g} 0" rpy="0 0 {a:.8g}"/>'
            f'<axis xyz="1 0 0"/><limit lower="{lo:.6g}" upper="{hi:.6g}" '
            f'effort="{finger_force:g}" velocity="{finger_velocity:g}"/></joint>')
    parts.append("</robot>\n")
    return "\n".join(parts)


def write_gripper_urdf(spec: GripperSpec, path: str | os.PathLike | None = None,
                       **kwargs) -> str:
    """Write ``gripper_urdf(spec, **kwargs)`` to ``path`` (a temp file when None), atomically.

    Returns:
      The path written.
    """
    text = gripper_urdf(spec, **kwargs)
    if path is None:
        fd, path = tempfile.mkstemp(prefix=f"hybgrax-{spec.name}-", suffix=".urdf")
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        return path
    path = os.fspath(path)
    tmp = f"{path}.tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)
    return path


def load_gripper_body(spec: GripperSpec, client: int, position=(0.0, 0.0, 0.0), yaw: float = 0.0,
                      *, finger_height: float = FINGER_HEIGHT, finger_force: float = 20.0,
                      finger_velocity: float = 0.25, friction: float = 1.0,
                      spinning_friction: float = 0.0, palm_plate: bool = True) -> int:
    """Load ``spec``'s URDF into pybullet ``client`` (fixed base) and add the finger gears.
    ``friction`` and ``spinning_friction`` are the fingers' (Bullet combines a contact's
    torsional friction as spin_a · μ_b + spin_b · μ_a, a length times the normal force).

    Returns:
      The body id; joint ``LIFT_JOINT`` is the lift, ``finger_joints(spec)`` the fingers.
    """
    from hybgrax.sim.bullet import p, quiet

    path = write_gripper_urdf(spec, finger_height=finger_height, finger_force=finger_force,
                              finger_velocity=finger_velocity, palm_plate=palm_plate)
    try:
        with quiet():
            g = p.loadURDF(path, list(position), p.getQuaternionFromEuler([0, 0, yaw]),
                           useFixedBase=True, physicsClientId=client)
    finally:
        os.unlink(path)
    fj = finger_joints(spec)
    for j in fj:
        p.changeDynamics(g, j, lateralFriction=friction, spinningFriction=spinning_friction,
                         physicsClientId=client)
    for j in fj[1:]:  # q_j = q_0: the fingers stay synchronised under contact
        cid = p.createConstraint(g, fj[0], g, j, p.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0],
                                 physicsClientId=client)
        p.changeConstraint(cid, gearRatio=-1, maxForce=10 * finger_force, erp=0.2,
                           physicsClientId=client)
    return g
