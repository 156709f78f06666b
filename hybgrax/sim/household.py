"""A household object set built from primitives: full-size shapes that are hard for grippers.

``household_objects(split)`` returns ``ObjectSpec``s of procedurally generated URDFs (written once
into the cache, ``hybgrax.cache``: ``HYBGRAX_CACHE`` or ``~/.cache/hybgrax``; named by a hash of
their text), each one rigid link made of boxes, cylinders and spheres, so that pybullet collides
exactly the geometry the camera sees (a compound of convex primitives: no hull fills a concavity).
Sizes are those of real objects; the paper grippers open 9.8 cm at most.

Families (each a category of Table III, ``household-<category>``), six instances each with
their dimensions drawn from a seeded range; instances 0–2 are the **dev** split, 3–5 the
**test** split (tune on dev only); instances 6–17 are a **train** split, for training data
(``hybgrax synth --look jacquard``), never evaluated on:

=============  ===========  ================================================================
family         category     shape
=============  ===========  ================================================================
mug            concave      thin cylindrical wall (Ø 7–9 cm, 8–10 cm tall) + base + C handle
cup            concave      wall only, no handle (Ø 6–8 cm, 7–10 cm), wall 3–5 mm
bowl           concave      three stacked rings widening upwards (Ø 12–16 cm at the top),
                            each overlapping the one below, so no slit shows the table
pitcher        tall         wall Ø 10–12 cm (wider than any opening), 14–18 cm, handle, spout
bottle         tall         body Ø 6–7 cm, 16–20 cm tall (may topple: then it lies and rolls)
hammer         tool         handle 16–19 × 2.4 × 2 cm, head 3 × 8–10 × 2.6 cm at one end
screwdriver    tool         lying: handle Ø 2.5–3 cm × 9–11 cm, shaft Ø 6 mm × 7–9 cm
spatula        tool         handle 14–16 × 1.6 × 1.2 cm, blade 8 × 6 × 0.3 cm (too thin to grip)
box            box          12–16 × 6–8.5 × 4–7 cm (longer than the opening: across only)
block          block        toy blocks: L- or T-shaped pairs of 2.5–3.5 cm beams
ball           round        sphere Ø 5–7 cm (rolls)
can            round        lying cylinder Ø 5.5–7 cm × 9–12 cm (rolls about its axis)
ladder         frame        lying: rails 1–1.5 cm square, 16–21 cm, 5–8 cm apart, 3–4 rungs
                            of 8–12 mm bars on top, ends 5–10 mm past the rails
trivet         frame        a lying grid 12–16 cm square of 8–10 mm bars, 3 × 3 openings
                            (wider than any opening: held only at a bar)
frame          frame        a picture frame 12–18 × 10–14 cm, sides 1.5–2.5 cm wide and
                            1.2–2 cm thick, a hole in the middle
=============  ===========  ================================================================

The frame family (added 2026-12-20) is the thin-structured furniture and kitchenware that
much of Jacquard's object set is made of (its ShapeNet ladders, racks, chairs and tables): a
grasp must close on one bar, and the object's centroid lies in a hole.

The URDF puts each element on its own line: pybullet 3.2.7's URDF reader failed to parse some
of these files (``XML_ERROR_PARSING_ATTRIBUTE``) when the whole robot was one long line, and
then only after other files had been loaded in the same process. Every body's frame is at its
centre of mass, so the settle check of ``Scene`` reads where the
object is. Round objects (and the screwdriver, whose round handle otherwise rolls it off the
table in a circle) get a rolling friction typical of a ball on a table (``ROLLING``), which the
scene applies unless ``SimParams.rolling_friction`` is larger. The camera sees 32 cm, so the
longest objects are about 22 cm.
"""

from __future__ import annotations

import hashlib
import math
import os
import zlib

import numpy as np

from hybgrax.cache import cache_dir
from hybgrax.sim.objects import ObjectSpec

__all__ = ["FAMILIES", "household_objects", "household_urdf", "ROLLING"]

INSTANCES, DEV, TRAIN = 6, 3, 12
ROLLING = 0.002  # rolling friction of the round family (a rubber ball on wood: 1e-3..1e-2)
FAMILIES = {"mug": "concave", "cup": "concave", "bowl": "concave", "pitcher": "tall",
            "bottle": "tall", "hammer": "tool", "screwdriver": "tool", "spatula": "tool",
            "box": "box", "block": "block", "ball": "round", "can": "round",
            "ladder": "frame", "trivet": "frame", "frame": "frame"}


def _box(size, xyz, yaw=0.0):
    return ("box", tuple(size), tuple(xyz), (0.0, 0.0, yaw))


def _cyl(r, length, xyz, rpy=(0.0, 0.0, 0.0)):
    return ("cylinder", (r, length), tuple(xyz), tuple(rpy))


def _ring(r, h, wall, z0, n=20):
    """A cylindrical wall of ``n`` tangent boxes, outer radius r, from z0 to z0 + h."""
    seg = 2 * math.pi * r / n * 1.08
    rc = r - wall / 2
    return [_box((wall, seg, h), (rc * math.cos(a), rc * math.sin(a), z0 + h / 2), a)
            for a in np.arange(n) * 2 * math.pi / n]


def _handle(r, h, z0, reach=0.028, t=0.008):
    """A C handle on the +x side of a wall of radius r, between heights z0 + 0.2h and 0.8h."""
    lo, hi = z0 + 0.2 * h, z0 + 0.8 * h
    return [_box((reach, 0.012, t), (r + reach / 2 - 0.002, 0, lo)),
            _box((reach, 0.012, t), (r + reach / 2 - 0.002, 0, hi)),
            _box((t, 0.012, hi - lo + t), (r + reach - t / 2, 0, (lo + hi) / 2))]


def _shape(family: str, rng: np.random.Generator):
    u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
    if family == "mug":
        r, h, wall = u(0.035, 0.045), u(0.08, 0.10), 0.005
        return _ring(r, h, wall, 0.006) + [_cyl(r, 0.006, (0, 0, 0.003))] + _handle(r, h, 0)
    if family == "cup":
        r, h, wall = u(0.03, 0.04), u(0.07, 0.10), u(0.003, 0.005)
        return _ring(r, h, wall, 0.005) + [_cyl(r, 0.005, (0, 0, 0.0025))]
    if family == "bowl":
        rt, h, wall = u(0.06, 0.08), u(0.04, 0.06), 0.005
        rb = 0.55 * rt
        parts = [_cyl(rb, 0.006, (0, 0, 0.003))]
        for i in range(3):  # each ring reaches in over the one below: no slit to see or reach
            r, r_below = rb + (rt - rb) * (i + 1) / 3, rb + (rt - rb) * i / 3  # the table through
            parts += _ring(r, h / 3, r - r_below + wall, 0.004 + i * h / 3, n=28)
        return parts
    if family == "pitcher":
        r, h, wall = u(0.05, 0.06), u(0.14, 0.18), 0.006
        return (_ring(r, h, wall, 0.008, n=24) + [_cyl(r, 0.008, (0, 0, 0.004))]
                + _handle(r, h, 0, reach=0.035)
                + [_box((0.025, 0.03, 0.006), (-r - 0.008, 0, h - 0.01))])
    if family == "bottle":
        r, h = u(0.03, 0.035), u(0.16, 0.20)
        body = 0.72 * h
        return [_cyl(r, body, (0, 0, body / 2)), _cyl(0.6 * r, 0.1 * h, (0, 0, body + 0.05 * h)),
                _cyl(0.4 * r, h - 1.1 * body + 0.01, (0, 0, (1.1 * body + h) / 2))]
    if family == "hammer":
        length, head = u(0.16, 0.19), u(0.08, 0.10)
        return [_box((length, 0.024, 0.02), (0, 0, 0.013)),
                _box((0.03, head, 0.026), (length / 2 + 0.012, 0, 0.013))]
    if family == "screwdriver":
        rh, lh, ls = u(0.0125, 0.015), u(0.09, 0.11), u(0.07, 0.09)
        side = (0.0, math.pi / 2, 0.0)  # the cylinders' axes along x
        return [_cyl(rh, lh, (0, 0, rh), side), _cyl(0.003, ls, (lh / 2 + ls / 2, 0, rh), side)]
    if family == "spatula":
        lh = u(0.14, 0.16)
        return [_box((lh, 0.016, 0.012), (0, 0, 0.006)),
                _box((0.08, 0.06, 0.003), (lh / 2 + 0.04, 0, 0.0015))]
    if family == "box":
        return [_box((u(0.12, 0.16), u(0.06, 0.085), u(0.04, 0.07)), (0, 0, 0))]
    if family == "block":
        a, b, t = u(0.05, 0.07), u(0.025, 0.035), u(0.025, 0.035)
        if rng.random() < 0.5:  # L
            return [_box((a, b, t), (0, 0, t / 2)), _box((b, a - b, t), ((a - b) / 2, a / 2, t / 2))]
        return [_box((a, b, t), (0, 0, t / 2)), _box((b, a, t), (0, (a + b) / 2, t / 2))]
    if family == "ball":
        r = u(0.025, 0.035)
        return [("sphere", (r,), (0.0, 0.0, r), (0.0, 0.0, 0.0))]
    if family == "can":
        r, length = u(0.0275, 0.035), u(0.09, 0.12)
        return [_cyl(r, length, (0, 0, r), (math.pi / 2, 0.0, 0.0))]
    if family == "ladder":
        length, gap, t = u(0.16, 0.21), u(0.05, 0.08), u(0.010, 0.015)
        rung, over = u(0.008, 0.012), u(0.005, 0.010)
        y = gap / 2 + t / 2
        parts = [_box((length, t, t), (0, sgn * y, t / 2)) for sgn in (-1, 1)]
        n = int(rng.integers(3, 5))
        for x in (np.arange(n) - (n - 1) / 2) * (length - 0.04) / max(n - 1, 1):
            parts.append(_box((rung, gap + 2 * t + 2 * over, rung), (float(x), 0, t + rung / 2)))
        return parts
    if family == "trivet":
        side, bar = u(0.12, 0.16), u(0.008, 0.010)
        at = (np.arange(4) - 1.5) * (side - bar) / 3
        return ([_box((side, bar, bar), (0, float(y), bar / 2)) for y in at]
                + [_box((bar, side, bar), (float(x), 0, bar * 1.5)) for x in at])
    if family == "frame":
        a, b, side, t = u(0.12, 0.18), u(0.10, 0.14), u(0.015, 0.025), u(0.012, 0.02)
        return [_box((a, side, t), (0, sgn * (b - side) / 2, t / 2)) for sgn in (-1, 1)] + [
            _box((side, b - 2 * side, t), (sgn * (a - side) / 2, 0, t / 2)) for sgn in (-1, 1)]
    raise ValueError(f"unknown household family {family!r}; known: {', '.join(FAMILIES)}")


def _volume(kind, dims):
    if kind == "box":
        return dims[0] * dims[1] * dims[2]
    if kind == "cylinder":
        return math.pi * dims[0] ** 2 * dims[1]
    return 4 / 3 * math.pi * dims[0] ** 3


def _geometry(kind, dims):
    if kind == "box":
        return f'<box size="{dims[0]:.5f} {dims[1]:.5f} {dims[2]:.5f}"/>'
    if kind == "cylinder":
        return f'<cylinder radius="{dims[0]:.5f}" length="{dims[1]:.5f}"/>'
    return f'<sphere radius="{dims[0]:.5f}"/>'


def household_urdf(family: str, instance: int, mass: float = 0.15) -> tuple[str, str]:
    """(name, URDF text) of one instance (deterministic: seeded by its name)."""
    name = f"{family}_{instance}"
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    parts = _shape(family, rng)
    vols = np.array([_volume(k, d) for k, d, _, _ in parts])
    com = (vols[:, None] * np.array([xyz for _, _, xyz, _ in parts])).sum(0) / vols.sum()
    colour = rng.uniform(0.15, 0.9, 3)
    ext = np.ptp(np.array([xyz for _, _, xyz, _ in parts]), axis=0) + 0.03
    ixx, iyy, izz = (mass * (a * a + b * b) / 12 for a, b in ((ext[1], ext[2]), (ext[0], ext[2]),
                                                             (ext[0], ext[1])))
    rolling = ROLLING if FAMILIES[family] == "round" or family == "screwdriver" else 0.0
    body = []
    for kind, dims, xyz, rpy in parts:
        o = (f'<origin xyz="{xyz[0] - com[0]:.5f} {xyz[1] - com[1]:.5f} {xyz[2] - com[2]:.5f}" '
             f'rpy="{rpy[0]:.5f} {rpy[1]:.5f} {rpy[2]:.5f}"/>')
        g = f"<geometry>{_geometry(kind, dims)}</geometry>"
        body.append(f'<visual>{o}{g}<material name="c"><color rgba="{colour[0]:.3f} '
                    f'{colour[1]:.3f} {colour[2]:.3f} 1"/></material></visual>'
                    f"<collision>{o}{g}</collision>")
    text = (f'<?xml version="1.0"?>\n<robot name="{name}"><link name="base">'
            f'<contact><lateral_friction value="1.0"/><rolling_friction value="{rolling}"/>'
            f'<spinning_friction value="{rolling}"/></contact>\n'
            f'<inertial><origin xyz="0 0 0"/><mass value="{mass}"/><inertia ixx="{ixx:.6g}" '
            f'iyy="{iyy:.6g}" izz="{izz:.6g}" ixy="0" ixz="0" iyz="0"/></inertial>'
            + "\n" + "\n".join(body) + "\n</link></robot>\n")
    return name, text


def _cache_dir() -> str:
    return cache_dir("household")


def household_objects(split: str | None = None, families=None) -> list[ObjectSpec]:
    """The household set's ``dev``, ``test`` or ``train`` split (or dev + test, None), URDFs
    written on first use.

    Args:
      split: "dev" (instances 0–2), "test" (3–5), "train" (6–17) or None (0–5).
      families: restrict to these family names (default: all, in ``FAMILIES`` order).
    """
    if split not in (None, "dev", "test", "train"):
        raise ValueError(f"household split must be dev, test or train, got {split!r}")
    fams = list(FAMILIES) if families is None else list(families)
    for f in fams:
        if f not in FAMILIES:
            raise ValueError(f"unknown household family {f!r}; known: {', '.join(FAMILIES)}")
    inst = {"dev": range(DEV), "test": range(DEV, INSTANCES), None: range(INSTANCES),
            "train": range(INSTANCES, INSTANCES + TRAIN)}[split]
    folder = _cache_dir()
    os.makedirs(folder, exist_ok=True)
    out = []
    for i in inst:  # instance-major, so that a short run still sees every family
        for f in fams:
            name, text = household_urdf(f, i)
            digest = hashlib.sha256(text.encode()).hexdigest()[:12]
            path = os.path.join(folder, f"{name}-{digest}.urdf")
            if not os.path.isfile(path):
                tmp = f"{path}.{os.getpid()}.tmp"
                with open(tmp, "w") as fh:
                    fh.write(text)
                os.replace(tmp, path)
            out.append(ObjectSpec(name=name, path=path, category=f"household-{FAMILIES[f]}"))
    return out
