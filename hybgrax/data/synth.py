"""Jacquard-format datasets generated in pybullet, with physics-verified parallel-gripper labels.

Scene ``i`` of a split: object ``objects[i % n]`` (``split_objects(split)``), image index
``i // n``, seed ``seed · 1_000_003 + i``; the object is dropped with a random pose and settled
(``hybgrax.sim.trials.Scene``), then rendered top-down and labelled the Jacquard way:

1. **Candidates** (``antipodal_candidates``): centres drawn from the object mask eroded by 2 px,
   closing directions at random; along each direction the chord of the mask through the centre
   gives the two contact points, and a candidate is kept when the mask's outward normals there
   (gradient of the blurred mask) lie within ``ANTIPODAL_DEG`` (30°) of the closing axis — an
   antipodal pair. The grasp centre moves to the chord's midpoint; opening = chord + 2 cm.
2. **Verification**: every candidate is tried with the middle jaw size in a physics trial of a
   parallel gripper (``jaw_gripper``: two 16 mm deep fingers whose thickness is the jaw size),
   the same trial as the simulation benchmark (descend → close → lift 20 cm → hold). Successes
   are tried again with the other jaw sizes; every successful (grasp, jaw size) becomes one line
   of ``grasps.txt``, so one grasp appears at the jaw sizes that work, as in Jacquard.

Objects: ``random_urdfs`` by ``hybgrax.sim.objects.split_of(id)`` and, with ``named=True``, the
named tabletop objects with ids ``1000 + k`` (k = their order in ``NAMED_OBJECTS``) under the same
rule: k = 0..7 train, k = 8 (domino) val. Folder = object name (``random_019``, ``duck_vhacd``).

Camera (written to ``<out>/camera.json``): 224×224, 1 m above the table, f = 500 px, i.e.
2 mm per pixel on the table (the presets' patch scale, so ``hybgrax label``'s metric rule crops
1:1 there), principal point (112, 111) (pybullet TinyRenderer's, see ``hybgrax.sim.camera``);
a real perspective camera, unlike the simulation benchmark's near-orthographic one.

Images: ``RGB.png``; ``perfect_depth.tiff`` = rendered planar depth, metres; ``mask.png`` = the
object's segmentation; ``stereo_depth.tiff`` = a stereo-like sensor (``stereo_depth``): depth
noise σ(z) = 1.5 mm · z² (z in m; the quadratic law of triangulation, Kinect-v1-like at 1 m),
spatially correlated (white noise blurred 3×3 and rescaled to σ), quantised to 1 mm; no
measurement (NaN) at 50 % of the pixels on depth edges (|Δz| > 1 cm to a 4-neighbour: occlusion
shadows) and at 0.2 % of the others (speckle). All seeded.

Looks (``SynthConfig.look``): ``"plain"`` is all of the above (random_urdfs at half scale, the
simulator's checkerboard, the objects' own colours). ``"jacquard"`` makes data that looks like
Jacquard: full-size objects (every random_urdf scaled so that its longest side is 6–20 cm, drawn
per scene; the household families' ``train`` instances at their real size ×0.9–1.1 — ``dev``
for val, ``test`` for test; the named objects ×0.9–1.1), rendered with the randomized floor,
colours, light, shadow and sensor of ``hybgrax.data.looks`` (its docstring says what each is
and why), and stereo depth that marks invalid pixels −1, as Jacquard's does. Geometry, labels
and their physics verification are the same for both. The household families include the
frame category (ladders, trivets, picture frames) since 2026-12-20; data made before has none.

Deterministic for a seed (whatever the worker count), resumable (a scene whose ``grasps.txt``
exists is skipped), atomic writes (``hybgrax.data.jacquard_writer.write_sample``), ``shard=(I, N)`` runs
the scenes with ``i % N == I``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import cv2
import numpy as np

from hybgrax.data.jacquard import Intrinsics
from hybgrax.data.jacquard import Grasps, JacquardSample
from hybgrax.data.jacquard_writer import sample_complete, write_camera, write_sample
from hybgrax.grippers import GripperSpec, make_gripper

__all__ = ["SynthConfig", "split_objects", "full_size", "jaw_gripper", "antipodal_candidates",
           "stereo_depth", "make_scene_sample", "synthesize", "ANTIPODAL_DEG"]

ANTIPODAL_DEG = 30.0


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """What to generate. jaws: jaw sizes (finger thickness) in metres; opening_margin: added to
    the chord, metres, both for the physics trial that verifies a candidate and for the label
    written (``hybgrax synth --opening-margin``; 80 val scenes, seed 5: at 0.02, 9323 labels
    in 77 of 79 scenes, at 0.004 4239 in 77, so a tight opening still labels nearly every
    scene); candidates: antipodal candidates verified per scene."""

    split: str = "train"
    seed: int = 0
    image_size: int = 224
    named: bool = True
    candidates: int = 48
    jaws: tuple = (0.01, 0.02, 0.03)
    opening_margin: float = 0.02
    max_opening: float = 0.12
    look: str = "plain"

    def __post_init__(self):
        from hybgrax.data.looks import LOOKS
        if not (0 <= self.opening_margin < self.max_opening):
            raise ValueError(f"opening_margin must be metres in [0, max_opening = "
                             f"{self.max_opening}), got {self.opening_margin!r}")
        if self.look not in LOOKS:
            raise ValueError(f"look must be one of {', '.join(LOOKS)}, got {self.look!r}")


HOUSEHOLD_SPLIT = {"train": "train", "val": "dev", "test": "test"}
FULL_SIZE_M = (0.06, 0.20)  # longest side of a random_urdf in the "jacquard" look


def split_objects(split: str, named: bool = True, look: str = "plain"):
    """Objects of one split: random_urdfs by ``split_of(id)``, named ones with ids 1000 + k;
    with ``look="jacquard"`` also the household set's instances of ``HOUSEHOLD_SPLIT[split]``."""
    from hybgrax.sim.objects import named_objects, random_objects, split_of

    if split not in ("train", "val", "test"):
        raise ValueError(f"split must be train, val or test, got {split!r}")
    objs = random_objects(split)
    if named:
        objs += [o for k, o in enumerate(named_objects()) if split_of(1000 + k) == split]
    if look == "jacquard":
        from hybgrax.sim.household import household_objects
        objs += household_objects(HOUSEHOLD_SPLIT[split])
    return objs


def full_size(obj, rng: np.random.Generator):
    """``obj`` at the "jacquard" look's size (module docstring): a random_urdf scaled so that
    its mesh's longest side is ``FULL_SIZE_M`` (uniform), any other object ×0.9–1.1."""
    from hybgrax.sim.objects import mesh_extent

    if obj.kind == "hull":
        ext = mesh_extent(obj)
        if ext > 0:
            return obj._replace(scale=float(rng.uniform(*FULL_SIZE_M)) / ext)
    return obj._replace(scale=obj.scale * float(rng.uniform(0.9, 1.1)))


def jaw_gripper(jaw: float, px_per_m: float = 500.0) -> GripperSpec:
    """The verifying parallel gripper: two 16 mm deep fingers ``jaw`` metres thick."""
    t = jaw * px_per_m
    return make_gripper([(0, 0, 8, t), (180, 0, 8, t)], width_range=(4.0, 75.0),
                        px_per_m=px_per_m, name=f"jaw-{jaw * 1000:.0f}mm")


def _camera(size: int):
    from hybgrax.sim.camera import Camera
    return Camera(size=size, px_per_m=500.0, height=1.0, near=0.5, far=1.1)


def antipodal_candidates(mask: np.ndarray, n: int, rng: np.random.Generator, *,
                         max_chord_px: float, tries: int = 20) -> np.ndarray:
    """Antipodal candidates from an object mask (see module docstring).

    Args:
      mask: (H, W) bool object mask.
      n: how many to return (fewer if not found within ``tries · n`` draws).
      rng: numpy Generator.
      max_chord_px: longest chord kept, image px.

    Returns:
      (K, 4) float64 rows (col, row, theta, chord_px), K ≤ n; θ in DESIGN's convention
      (counter-clockwise as seen in the image).
    """
    m = mask.astype(np.uint8)
    inner = cv2.erode(m, np.ones((5, 5), np.uint8))
    pts = np.argwhere(inner > 0)
    if pts.size == 0:
        return np.zeros((0, 4))
    blur = cv2.GaussianBlur(m.astype(np.float32), (7, 7), 1.5)
    gy, gx = np.gradient(blur)  # towards the object; outward normal = −gradient
    h, w = m.shape
    cos_lim = math.cos(math.radians(ANTIPODAL_DEG))
    out = []
    for _ in range(tries * n):
        if len(out) >= n:
            break
        r0, c0 = pts[rng.integers(len(pts))]
        th = rng.uniform(0, math.pi)
        u = np.array([math.cos(th), -math.sin(th)])  # (dcol, drow) of the closing axis
        ends = []
        for sgn in (1, -1):
            t, last = 0.0, 0.0
            while t < max_chord_px:
                t += 0.5
                c, r = c0 + sgn * t * u[0], r0 + sgn * t * u[1]
                ci, ri = int(round(c)), int(round(r))
                if not (0 <= ci < w and 0 <= ri < h):
                    break
                if m[ri, ci]:
                    last = t
            ends.append(last)
        chord = ends[0] + ends[1] + 1.0
        if chord > max_chord_px:
            continue
        ok = True
        for sgn, e in zip((1, -1), ends):
            c, r = c0 + sgn * (e + 0.5) * u[0], r0 + sgn * (e + 0.5) * u[1]
            ci, ri = int(np.clip(round(c), 0, w - 1)), int(np.clip(round(r), 0, h - 1))
            nrm = -np.array([gx[ri, ci], gy[ri, ci]])
            ln = np.linalg.norm(nrm)
            if ln < 1e-6 or np.dot(nrm / ln, sgn * u) < cos_lim:
                ok = False
                break
        if ok:
            mid = (ends[0] - ends[1]) / 2
            out.append((c0 + mid * u[0], r0 + mid * u[1], th, chord))
    return np.asarray(out, np.float64).reshape(-1, 4)


def stereo_depth(depth: np.ndarray, rng: np.random.Generator,
                 offset: float = 0.0) -> np.ndarray:
    """A stereo-like noisy copy of a perfect depth image (module docstring's noise model):
    (H, W) float metres → (H, W) float32 metres, NaN where a reading is dropped. The noise law
    reads the range as ``depth − offset``: the physics benchmark's camera renders from 10 m
    (near-orthographic) and passes ``offset = 9`` for a sensor 1 m above the table."""
    d = depth.astype(np.float64)
    z = d - float(offset)
    white = rng.standard_normal(d.shape)
    corr = cv2.blur(white, (3, 3)) * 3.0  # a 3×3 mean has σ = 1/3
    noisy = np.round((d + 0.0015 * z * z * corr) * 1000.0) / 1000.0
    pad = np.pad(d, 1, mode="edge")
    jump = np.zeros(d.shape, bool)
    for dr, dc in ((0, 1), (2, 1), (1, 0), (1, 2)):
        jump |= np.abs(pad[dr:dr + d.shape[0], dc:dc + d.shape[1]] - d) > 0.01
    drop = np.where(jump, rng.random(d.shape) < 0.5, rng.random(d.shape) < 0.002)
    noisy[drop] = np.nan
    return noisy.astype(np.float32)


def make_scene_sample(scene, obj, index: int, object_id: str, seed: int,
                      cfg: SynthConfig) -> tuple[JacquardSample, dict]:
    """Settle, render and label one scene; the sample and a stats dict."""
    from hybgrax.sim.trials import Grasp

    cam = scene.params.camera
    jaws = [jaw_gripper(j, cam.px_per_m) for j in cfg.jaws]
    t0 = time.perf_counter()
    look = None
    if cfg.look == "jacquard":
        from hybgrax.data.looks import sample_look
        look_rng = np.random.default_rng([seed, 11])
        obj = full_size(obj, look_rng)
        look = sample_look(look_rng)
    obs = scene.setup([obj], seed, grippers=jaws)
    rng = np.random.default_rng([seed, 7])
    mask = obs.frame.seg == obs.target
    rgb = obs.frame.rgb
    if look is not None:
        from hybgrax.data.looks import render_look
        rgb = render_look(look, cam, scene.client, scene.plane, scene.objects, obs.frame.seg,
                          obs.frame.height)
    cands = antipodal_candidates(mask, cfg.candidates, rng,
                                 max_chord_px=(cfg.max_opening - cfg.opening_margin)
                                 * cam.px_per_m)
    mid = len(jaws) // 2
    order = [mid] + [k for k in range(len(jaws)) if k != mid]
    rows, n_trials = [], 0
    for col, row, th, chord in cands:
        ri = int(np.clip(round(row), 0, cam.size - 1))
        ci = int(np.clip(round(col), 0, cam.size - 1))
        x, y = cam.pixel_to_world(col, row, z=float(obs.frame.height[ri, ci]))
        opening = chord / cam.px_per_m + cfg.opening_margin
        grasp = Grasp(float(x), float(y), float(th), opening)
        for rank, k in enumerate(order):
            n_trials += 1
            if scene.trial(jaws[k], grasp).success:
                rows.append((col, row, th, opening * cam.px_per_m, cfg.jaws[k] * cam.px_per_m))
            elif rank == 0:
                break
    grasps = Grasps.from_array(np.asarray(rows, np.float64).reshape(-1, 5))
    depth = obs.frame.depth.astype(np.float32)
    stereo = stereo_depth(depth, rng)
    if look is not None:
        stereo[np.isnan(stereo)] = -1.0  # Jacquard's mark of an invalid stereo pixel
    sample = JacquardSample(object_id=object_id, index=index, rgb=rgb,
                            perfect_depth=depth, stereo_depth=stereo,
                            mask=mask, grasps=grasps)
    n_grasps = len({(r[0], r[1], r[2]) for r in rows})
    return sample, dict(candidates=len(cands), trials=n_trials, grasps=n_grasps,
                        lines=len(rows), seconds=time.perf_counter() - t0)


def jacquard_camera(size: int, look: str = "plain") -> Intrinsics:
    """The intrinsics written beside the data."""
    cam = _camera(size)
    u, v = cam.principal_point
    return Intrinsics(fx=cam.focal, fy=cam.focal, cx=u, cy=v, width=size, height=size,
                   extra=dict(height_m=cam.height, px_per_m_table=cam.px_per_m,
                              generator="hybgrax.data.synth",
                              stereo_noise="sigma = 1.5 mm * z^2, 3x3-correlated, 1 mm steps; "
                                           "invalid (NaN, or -1 in the jacquard look): 50% of "
                                           "depth-edge pixels, 0.2% elsewhere", look=look))


_W: dict = {}


def _init_worker(cfg):
    from hybgrax.workers import die_with_parent

    die_with_parent()
    _init(cfg)


def _init(cfg):
    from hybgrax.sim.trials import Scene, SimParams
    _W.update(scene=Scene(SimParams(camera=_camera(cfg.image_size))), cfg=cfg)


def _job(args):
    i, obj, oid, index, seed, out = args
    from hybgrax.sim.objects import ObjectLoadError
    try:
        sample, stats = make_scene_sample(_W["scene"], obj, index, oid, seed, _W["cfg"])
    except ObjectLoadError as e:
        return dict(scene=i, object=oid, error=str(e))
    write_sample(out, sample)
    return dict(scene=i, object=oid, index=index, **stats)


SETTINGS = "synth.json"


def _check_settings(out: Path, cfg: SynthConfig) -> None:
    """Record ``cfg`` in ``out/synth.json``; on resume, refuse a folder made with other
    settings (the old scenes would be kept and mixed with new ones). A folder from before
    this record existed is taken as it is and gets one."""
    import dataclasses
    import json

    now = json.loads(json.dumps(dataclasses.asdict(cfg)))  # tuples as lists, as stored
    default = json.loads(json.dumps(dataclasses.asdict(SynthConfig())))
    path = out / SETTINGS
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            raise ValueError(f"{path}: unreadable settings of an earlier run; remove it only if "
                             f"the folder's scenes were made with the current ones") from None
        # a field added after the folder was made reads as its default (the old behaviour)
        diff = {k: (old.get(k, default[k]), v) for k, v in now.items()
                if old.get(k, default[k]) != v}
        if diff:
            said = ", ".join(f"{k} {a!r} (now {b!r})" for k, (a, b) in sorted(diff.items()))
            raise ValueError(f"{out} holds scenes made with other settings: {said}; use "
                             f"another --out or the same settings")
        return
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(now, indent=1) + "\n")
    tmp.replace(path)


def synthesize(out, n_scenes: int, cfg: SynthConfig = SynthConfig(), *, workers: int = 1,
               shard: tuple[int, int] = (0, 1), progress: bool = False) -> dict:
    """Generate scenes ``0 .. n_scenes−1`` of ``cfg.split`` (this shard's) into ``out``.

    Returns:
      A summary: scenes done / skipped (already complete) / failed (with reasons), verified
      grasps per scene (median), trials, wall seconds.
    """
    i_shard, n_shard = shard
    if not (0 <= i_shard < n_shard):
        raise ValueError(f"shard must be I/N with 0 ≤ I < N, got {i_shard}/{n_shard}")
    if n_scenes < 1 or workers < 1:
        raise ValueError(f"scenes and workers must be ≥ 1, got {n_scenes}, {workers}")
    objs = split_objects(cfg.split, cfg.named, cfg.look)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _check_settings(out, cfg)
    write_camera(out, jacquard_camera(cfg.image_size, cfg.look))
    jobs, skipped = [], 0
    for i in range(i_shard, n_scenes, n_shard):
        obj = objs[i % len(objs)]
        index = i // len(objs)
        if sample_complete(out, obj.name, index):
            skipped += 1
            continue
        jobs.append((i, obj, obj.name, index, cfg.seed * 1_000_003 + i, str(out)))
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(jobs), desc=f"synth {cfg.split}", unit="scene", leave=False)
    t0 = time.perf_counter()
    results = []
    if workers == 1:
        _init(cfg)
        try:
            for j in jobs:
                results.append(_job(j))
                if bar is not None:
                    bar.update(1)
        finally:
            _W.pop("scene").close()
    else:
        from hybgrax.workers import spawn_map

        for r in spawn_map(_job, jobs, workers, _init_worker, (cfg,)):
            results.append(r)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    done = [r for r in results if "error" not in r]
    failed = {r["object"]: r["error"] for r in results if "error" in r}
    g = [r["grasps"] for r in done]
    return dict(out=str(out), split=cfg.split, scenes=len(done), skipped=skipped,
                failed=len(failed), failures=failed,
                median_grasps=float(np.median(g)) if g else 0.0,
                zero_grasp_scenes=sum(v == 0 for v in g),
                lines=sum(r["lines"] for r in done), trials=sum(r["trials"] for r in done),
                wall_s=wall, scenes_per_s=len(done) / wall if wall > 0 else 0.0)
