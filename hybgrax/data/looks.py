"""How a synthetic scene looks: the plain checkerboard of the simulator, or a Jacquard-like look.

``hybgrax synth --look jacquard`` renders every scene with the randomizations below, each drawn
per scene from its seed (``sample_look``). They exist because real Jacquard images (the
dataset's own renders of ShapeNet objects: ``../shared/data/jacquard-samples``) look nothing like
pybullet's default scene: a GR-ConvNet trained on small objects on a blue-and-white
checkerboard put its top grasp off the object on half of them. What each one is, and why:

================  ================================================================================
randomization     what, and why
================  ================================================================================
background        a procedural texture composited over the table's pixels (``background``):
                  *concrete* (grey 120–215 with fractal noise at 1–24 px and blotches: Jacquard's
                  own floor, half the scenes), *solid* (any colour, fine grain), *wood* (warped
                  stripes) and *checker* (random colours and square size, the old look). A network
                  must find objects by their shape and height, not by one floor's colour.
object colour     every visual shape tinted one colour: light grey/white in 40 % of scenes (most of
                  Jacquard's objects are untextured white renders), any hue otherwise.
lighting          light direction (elevation 40–90°, any azimuth), ambient 0.35–0.75, diffuse
                  0.3–0.7, specular 0–0.4 for the objects; the background's brightness from the
                  same ambient + diffuse·cos(zenith), so floor and object agree.
shadow            a soft drop shadow composited on the floor: the object's mask swept away from
                  the light by up to its mean height · tan(zenith), blurred (σ 1–4 px) and darkening by
                  10–45 %. pybullet's TinyRenderer shadow map is unusable at this camera distance
                  (bands across the floor at 1 m, nothing beyond), so the shadow is drawn here.
anti-aliasing     the RGB is rendered at twice the size and area-averaged down, as a 1024 px
                  Jacquard image brought to 224 px is. (The half-size grid's optical axis sits a
                  quarter pixel from the 1× camera's: the RGB and the depth may disagree by
                  0.25 px, under the labels' own rounding.)
sensor            brightness ×0.85–1.15, contrast ×0.85–1.15, Gaussian noise σ 0–3 grey levels.
================  ================================================================================

Geometry is not randomized here: the depth, mask and labels come from the scene as before.
One exception, used by the physics benchmark's look only (``hybgrax eval sim --look
jacquard``, ``hybgrax.eval.runner.with_look``), not by ``synth``: the **camera tilt**
(``sample_tilt``, ``tilt_ramp``). Jacquard's camera is tilted: its table recedes 14.2 cm from
the bottom row to the top one on all 8 shared samples (a plane fitted to the table's depth,
1 mm residual), about 18° over the 45 cm the image spans. The tilt drawn here is 0–25° about a
uniformly drawn axis, added to the depth the method sees as the plane a tilted camera sees
the table as: ``tan(tilt)`` metres of depth per metre of table along the tilt's direction
(``tilt_ramp``). That is its first-order effect, the one that matters to a method built on
a top-down depth (GR-ConvNet and GAdaNext learnt level tables, so the pipeline levels the plane
out: ``HybGrasp.network_depth``); the image's perspective (a far side up to 5 % smaller at
Jacquard's 1.5 m, objects foreshortened by cos tilt) is not modelled, and the simulator's
executor reads the untilted scene. ``synth`` does not tilt its data: every reader levels the
table before a network sees it (``hybgrax.train.grconvnet.load_jacquard``,
``hybgrax.data.patches.extract_patches``), so a ramp would change nothing there but the fit's
noise, while ``hybgrax label``'s metric scale rule, which reads the depth, would take it for
distance.
Object sizes (full-size objects that fill a realistic share of the frame) are chosen by
``hybgrax.data.synth`` (``SynthConfig.look``), and the camera stays the dataset's one camera
(``camera.json``: one intrinsics per folder, which ``hybgrax label``'s metric crop reads), so
the share of the frame an object takes varies by the object's size rather than by the camera's
height.
"""

from __future__ import annotations

import math
import os
import tempfile

import cv2
import numpy as np

__all__ = ["LOOKS", "MAX_TILT_DEG", "sample_look", "sample_tilt", "tilt_ramp", "background",
           "render_look"]

LOOKS = ("plain", "jacquard")
BACKGROUNDS = ("concrete", "solid", "wood", "checker")
_BG_P = (0.5, 0.2, 0.15, 0.15)
MAX_TILT_DEG = 25.0  # the camera tilt's range (module docstring): Jacquard's is about 18°


def _hsv_rgb(h, s, v) -> np.ndarray:
    px = np.uint8([[[int(h * 179) % 180, int(s * 255), int(v * 255)]]])
    return cv2.cvtColor(px, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float64) / 255.0


def sample_look(rng: np.random.Generator) -> dict:
    """One scene's appearance, drawn from ``rng`` (the module docstring's ranges).

    Returns:
      A JSON-able dict: background kind and colours, object rgb, light direction and
      coefficients, shadow and sensor parameters.
    """
    kind = str(rng.choice(BACKGROUNDS, p=_BG_P))
    if kind == "concrete":
        g = rng.uniform(120, 215) / 255
        base = np.clip(g + rng.normal(0, 0.015, 3), 0, 1)
    else:
        base = _hsv_rgb(rng.uniform(), rng.uniform(0.05, 0.8), rng.uniform(0.3, 0.95))
    second = _hsv_rgb(rng.uniform(), rng.uniform(0.0, 0.6), rng.uniform(0.4, 1.0))
    if rng.uniform() < 0.4:
        obj = np.clip(rng.uniform(0.75, 1.0) + rng.normal(0, 0.02, 3), 0, 1)
    else:
        obj = _hsv_rgb(rng.uniform(), rng.uniform(0.2, 0.9), rng.uniform(0.25, 0.95))
    elev = math.radians(rng.uniform(40, 90))
    azim = rng.uniform(-math.pi, math.pi)
    return dict(background=kind, base=base.tolist(), second=second.tolist(),
                square_px=float(rng.uniform(8, 60)), bg_seed=int(rng.integers(2 ** 31)),
                object_rgb=obj.tolist(),
                light=[math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim),
                       math.sin(elev)],
                ambient=float(rng.uniform(0.35, 0.75)), diffuse=float(rng.uniform(0.3, 0.7)),
                specular=float(rng.uniform(0.0, 0.4)),
                shadow=float(rng.uniform(0.10, 0.45)), shadow_sigma=float(rng.uniform(1, 4)),
                brightness=float(rng.uniform(0.85, 1.15)),
                contrast=float(rng.uniform(0.85, 1.15)), noise=float(rng.uniform(0, 3)))


def sample_tilt(rng: np.random.Generator, max_deg: float = MAX_TILT_DEG) -> dict:
    """A camera tilt (module docstring): ``tilt_deg`` uniform in [0, ``max_deg``] and the
    direction the table recedes in, ``azimuth_deg`` uniform (0: image right, 90: image up,
    Jacquard's)."""
    if not 0.0 <= max_deg < 90.0:
        raise ValueError(f"max tilt must be in [0, 90) degrees, got {max_deg}")
    return dict(tilt_deg=float(rng.uniform(0.0, max_deg)),
                azimuth_deg=float(rng.uniform(-180.0, 180.0)))


def tilt_ramp(tilt: dict, size: int, px_per_m: float, centre=None) -> np.ndarray:
    """The depth (m) a tilt adds, (size, size) float32: ``tan(tilt)`` m per metre of table
    along the azimuth, 0 at ``centre`` ((col, row) px; default the image's middle). Image
    rows run down, so azimuth 90° (up) deepens the top rows."""
    c = ((size - 1) / 2, (size - 1) / 2) if centre is None else centre
    rows, cols = np.mgrid[:size, :size].astype(np.float64)
    az = math.radians(tilt["azimuth_deg"])
    along = ((cols - c[0]) * math.cos(az) - (rows - c[1]) * math.sin(az)) / float(px_per_m)
    return (math.tan(math.radians(tilt["tilt_deg"])) * along).astype(np.float32)


def _fractal(shape, rng, sigmas=(1, 3, 8, 24), amps=(0.35, 0.3, 0.25, 0.35)) -> np.ndarray:
    out = np.zeros(shape, np.float32)
    for s, a in zip(sigmas, amps):
        n = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), s)
        out += a * n / (n.std() + 1e-6)
    return out / (np.sqrt(sum(a * a for a in amps)))


def background(look: dict, size: int) -> np.ndarray:
    """The floor texture of ``look`` at ``size``×``size`` pixels: (S, S, 3) float32 in [0, 1]."""
    rng = np.random.default_rng(look["bg_seed"])
    base, second = np.asarray(look["base"], np.float32), np.asarray(look["second"], np.float32)
    kind = look["background"]
    if kind == "concrete":
        f = _fractal((size, size), rng)
        blot = cv2.GaussianBlur((rng.random((size, size)) < 0.002).astype(np.float32),
                                (0, 0), 2.0) * 40.0
        img = base[None, None] * (1 + 0.06 * f[..., None] - 0.15 * np.clip(blot, 0, 1)[..., None])
    elif kind == "solid":
        img = base[None, None] * (1 + 0.03 * _fractal((size, size), rng, (1,), (1,))[..., None])
    elif kind == "wood":
        yy, xx = np.mgrid[:size, :size].astype(np.float32)
        ang = rng.uniform(0, math.pi)
        u = xx * math.cos(ang) + yy * math.sin(ang)
        warp = 6.0 * _fractal((size, size), rng, (12, 30), (1, 1))
        t = 0.5 + 0.5 * np.sin(2 * math.pi * (u + warp) / rng.uniform(6, 18))
        img = base[None, None] * (0.8 + 0.2 * t[..., None])
    else:  # checker
        yy, xx = np.mgrid[:size, :size]
        sq = look["square_px"]
        off = rng.uniform(0, sq, 2)
        on = ((np.floor((xx + off[0]) / sq) + np.floor((yy + off[1]) / sq)) % 2).astype(bool)
        img = np.where(on[..., None], base[None, None], second[None, None])
    return np.clip(img, 0, 1).astype(np.float32)


_WHITE: dict = {}


def _white_texture() -> str:
    path = _WHITE.get("path")
    if path is None or not os.path.isfile(path):
        path = os.path.join(tempfile.mkdtemp(prefix="hybgrax-look-"), "white.png")
        cv2.imwrite(path, np.full((4, 4, 3), 255, np.uint8))
        _WHITE["path"] = path
    return path


def render_look(look: dict, camera, client: int, plane: int, bodies, seg: np.ndarray,
                height: np.ndarray) -> np.ndarray:
    """Render the scene of ``client`` with ``look`` (module docstring); (S, S, 3) uint8 RGB.

    Args:
      look: from ``sample_look``.
      camera: the ``hybgrax.sim.camera.Camera`` whose depth and mask the scene keeps.
      client, plane, bodies: the pybullet client, the table's body id, the object body ids
        (each is tinted ``look["object_rgb"]``).
      seg, height: the 1× render's segmentation (body ids) and heights above the table (m),
        for the floor and the shadow.
    """
    from hybgrax.sim.bullet import p, quiet

    with quiet():
        tex = p.loadTexture(_white_texture(), physicsClientId=client)
    p.changeVisualShape(plane, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1],
                        physicsClientId=client)
    rgba = list(look["object_rgb"]) + [1.0]
    for b in bodies:
        for j in range(-1, p.getNumJoints(b, physicsClientId=client)):
            p.changeVisualShape(b, j, rgbaColor=rgba, physicsClientId=client)
    s = camera.size
    big = camera._replace(size=2 * s, px_per_m=2 * camera.px_per_m)
    light = np.asarray(look["light"], np.float64)
    _, _, img, _, seg2 = p.getCameraImage(
        2 * s, 2 * s, big.view_matrix(), big.projection_matrix(), renderer=p.ER_TINY_RENDERER,
        lightDirection=light.tolist(), shadow=0, lightAmbientCoeff=look["ambient"],
        lightDiffuseCoeff=look["diffuse"], lightSpecularCoeff=look["specular"],
        physicsClientId=client)
    img = np.asarray(img, np.uint8).reshape(2 * s, 2 * s, 4)[..., :3].astype(np.float32) / 255
    floor = np.asarray(seg2, np.int64).reshape(2 * s, 2 * s) == plane
    # the floor's own shading: ambient + diffuse · cos(zenith), as the renderer lights a plane
    cos_z = min(1.0, float(light[2] / np.linalg.norm(light)))
    level = min(1.0, look["ambient"] + look["diffuse"] * cos_z)
    bg = cv2.resize(background(look, s), (2 * s, 2 * s), interpolation=cv2.INTER_LINEAR) * level
    objects = (~floor).astype(np.float32)
    on = seg != plane
    hmean = float(height[on].mean()) if on.any() else 0.0
    shift = hmean * math.tan(math.acos(cos_z)) * big.px_per_m
    dirn = light[:2] / (np.linalg.norm(light[:2]) + 1e-12)
    # away from the light; image rows run along world −y
    sh = objects.copy()  # the footprint swept from 0 to the full shift: a prism's shadow
    for f in np.linspace(0, 1, max(2, int(shift / 2) + 1))[1:]:
        mat = np.float32([[1, 0, -dirn[0] * shift * f], [0, 1, dirn[1] * shift * f]])
        sh = np.maximum(sh, cv2.warpAffine(objects, mat, (2 * s, 2 * s), borderValue=0))
    sh = cv2.GaussianBlur(sh, (0, 0), 2 * look["shadow_sigma"])
    bg = bg * (1 - look["shadow"] * sh[..., None])
    out = np.where(floor[..., None], bg, img)
    out = cv2.resize(out, (s, s), interpolation=cv2.INTER_AREA)
    out = (out - 0.5) * look["contrast"] + 0.5
    out = out * look["brightness"]
    noise = np.random.default_rng(look["bg_seed"] + 1).normal(0, look["noise"] / 255, out.shape)
    return (np.clip(out + noise, 0, 1) * 255 + 0.5).astype(np.uint8)
