"""HybGrasp as one system: localize (GR-ConvNet) → adapt (GAdaNext) → refine (DRLR) → choose.

``HybGrasp`` is a frozen pytree holding everything the three stages need: the gripper, the
GR-ConvNet, GAdaNext and DRLR parameters, GAdaNext's coarse candidates (rendered once), the
clearance and the scale rules. ``HybGrasp.shipped(gripper)`` builds it from the packaged
checkpoints; ``model(rgb, depth)`` returns the ``k`` candidate grasps ranked best first
(``RankedGrasps``, image pixels of the input); ``model.timed(rgb, depth)`` also returns the
milliseconds of each stage. Layout: ``system`` (``HybGrasp`` and its stages),
``hybgrax.points`` (where to grasp), ``cascade`` (each variant's pose at a point, the loop
over points), ``grasps`` (``RankedGrasps``, input checks), ``checks`` (the fields' ranges),
``rules`` (the input scale and the collision margin), ``timing``. A batch of images
(``rgb (B, H, W, 3)``) runs through the single-image function compiled once: its
straight-line front (prepare, GR-ConvNet, points, patches) under ``jax.vmap``, its cascade
under ``jax.lax.map``, where a ``while_loop`` and ``cond`` keep their early stop
(``system._run_batch``: 0.63× the time per image of vmapping it all). So
``model(batch)[i] == model(batch[i])``.

Stages, for one image (all inside one ``jax.jit``):

1. **Scale.** GR-ConvNet runs at the scale it was trained at, whatever the input's resolution:
   our synthetic data's 2 mm per table pixel (``TRAIN_PX_PER_M`` = 500), which is also the
   scale of Jacquard's 1024 px images resized to 224 px. With ``input_px_per_m`` (image pixels
   per metre on the table, known for a calibrated camera such as the simulator's) the image is
   resized by ``TRAIN_PX_PER_M / input_px_per_m``; without it, by ``TRAIN_SIDE / min(H, W)``
   (Jacquard's rule: the shorter side becomes 224 px). Depth holes (NaN, ±inf, ≤ 0: Jacquard's
   stereo depth marks them −1) and readings implausibly far above or below the table plane
   are filled by neighbour averaging (``fill_depth_holes``) and what remains by the farthest
   valid depth (the table), and isolated spikes are clamped to their neighbours
   (``SPECKLE_M``), before anything sees them (``hybgrax.observe``).
2. **Localize.** The points to try (``hybgrax.points``, where each choice is measured): the
   centroid of the object under GR-ConvNet's first peak, GR-ConvNet's ``k`` best peaks (none
   at the border, those near the middle of their object first), then ``extra_points``
   fallback points on the object, tried only when no peak gives a feasible pose, and last
   the off-object points moved onto the object (``snap_points``: a bowl's rim). The centroid
   point and the peaks are skipped where the camera sees bare table (``skip_bare``: a
   ladder's centroid between its rungs); their snapped copies are not.
3. **Crop.** A ``S × S`` RGB-D patch at each point, from the depth with the table's plane
   levelled out as GR-ConvNet's is (``network_depth``: a tilted camera's table would ramp
   4 cm across a patch; GAdaNext learnt on level tables), at the scale the weak labels were
   made at:
   one patch pixel is ``1 / spec.px_per_m`` metres, i.e. ``TRAIN_PX_PER_M / spec.px_per_m``
   training-scale pixels (1 for the paper's grippers). ``crop_patch_jax`` follows the label
   cropper's index rule (``hybgrax.data.patches.box_indices``), so it returns the same pixels.
   The observed mask, made only where the cascade evaluates a point, is what the fingers
   would hit (``obstacles="reach"``, ``depth.reach_mask``): the open fingers are lowered ``grasp_depth`` (3 cm) below the
   surface at the point, never closer than ``tip_clearance`` (3 mm) to the table (the
   simulator's protocol), and everything above that height is an obstacle; dilated by
   ``margin_px`` (below). The labeller's object mask (1 cm above the table,
   ``obstacles="object"``) misses a cup's 5 mm floor, under a grasp centred over it. The
   table under a patch is measured on a window two patches wide around it (``table="local"``,
   ``HybGrasp.crop``): a bowl that fills its patch leaves the patch's own plane on its floor.
   Measured on the dev objects (``python experiments/tune_pipeline_dev.py --trials 60 --set
   obj:obstacles=object,extra_points=0 --set noextra:extra_points=0``; five grippers, mean
   SR): household-dev 75.0 % (object mask, no extra points) → 78.7 % (reach) → 83.0 %
   (reach + extra points); random-val 91.5 → 91.5 → 91.9 %.
4. **Adapt.** GAdaNext coarse-to-fine with the clearance rule (``hybgrax.models.inference``).
5. **Refine.** The gripper's DRLR policy, greedy, from GAdaNext's pose, on the observed mask
   (``hybgrax.rl.refine``: the best pose visited by Q on that mask). When that pose is still
   infeasible on the mask, DRLR runs once more from the uniform start the ``drlr`` variant
   uses at that point (``restart=True``, ours) and its pose is taken if feasible, so HybGrasp
   is never infeasible on the mask where only DRLR is feasible; it costs a second refinement
   (≈ 5 ms) only then. (Table I's 4f-v1 gap, HybGrasp 94.3 vs only DRLR 97.9 %, was poses
   feasible on the observed mask that failed on the true one, started from GAdaNext poses at
   the object's edge; with the GAdaNext trained on margin labels HybGrasp reaches 100 %.)
   Last, the feasible pose is closed to the narrowest opening that stays feasible on the
   mask, plus ``tighten_slack`` (2) px (``tighten=True``, ours; ``cascade.tighten``): the
   paper's principle 4, which GAdaNext's clearance and DRLR's 2 px width steps leave undone
   (on a ladder's rung GAdaNext opens 21 px where 9 px fit, and DRLR keeps it). The opening
   is then the object's extent plus the margin, which is what a Jacquard rectangle's
   opening means. Physics ties (fifteenth session, dev objects, 100 trials per cell, mean SR
   over the five grippers; ``python experiments/tune_pipeline_dev.py --trials 100 --set
   off:tighten=false --set s0:tighten_slack=0 --set s4:tighten_slack=4``, measured before
   the default changed): random-val 97.0 (off) / 95.6 (slack 0, 3 collisions) / 96.8
   (slack 2) / 96.6 % (slack 4), household-dev 90.6 / 91.4 / 91.0 / 91.0 %; slack 0 collides
   on small objects, so 2. The frame family (200 trials per cell, ``--objects
   household-dev:frame --set off:tighten=false``): 75.2 % off (2 collisions), 75.5 % at
   slack 0, 76.3 % at slack 2 (none). Under the synthetic stereo sensor (``--sensor stereo
   --set off:tighten=false``; off / slack 2): random-val 95.4 / 95.2 %, household-dev 86.8 /
   86.2 %, no collisions either way. ``drlr`` is tightened too; its score stays the refined
   pose's Q, before the tightening.
6. **Choose.** Candidates are ranked by (a) a valid point: a GR-ConvNet peak above the
   threshold whose patch holds object pixels (``hybgrax.points.patch_has_object``, on the image's object
   mask; GR-ConvNet also fires on an empty table;
   with no valid point the answer is "no grasp found"), (b) the final pose being
   *feasible on the observed mask* (no footprint collision, a non-empty sweep: the paper's own
   success check, on what the camera sees), (c) the point lying within ``centre_tolerance``
   (12) training-scale pixels (2.4 cm) of the centroid of the object pixels around it
   (``hybgrax.points.centre_distance``, a ``centre_window`` = 96 px square), then (d) GR-ConvNet's quality,
   i.e. the paper's "best suitable location" among those where the adapted gripper fits.
   (c) is ours (``point_order="centre"``; ``"quality"`` drops it): GR-ConvNet, trained on
   small objects, puts its best peaks at the ends of long tools, where a lift far from the
   centre of mass swings the tool out of the fingers; on the household *dev* objects (60
   trials per gripper, ``python experiments/tune_pipeline_dev.py --set
   c12:point_order=centre,centre_tolerance=12 --set c24:…``) the mean SR over the five
   grippers went from 64.0 % (quality order) to 75.0 % with 12 px (66.7 % with 24 px; 70.7 %
   ordering by distance alone, which also cost random-val 3 points); on random-val it stayed
   91.5 % (small objects: every peak is within 12 px of the centre). Why not GAdaNext's
   score first: it judges a pose *given* the point, is uncalibrated across points, and refers
   to the pose before refinement; why not Q: Q's terms (overlap area, centroid distance) are
   relative to each patch, not comparable across points.
   Since that ranking puts the first valid, feasible point in the (c, d) order on top, the
   pipeline by default evaluates the points one at a time in that order and stops there
   (``cascade=True``): the same best grasp as evaluating all k, at the cost of one point when
   the best-quality point works (``cascade=False`` evaluates all k in one batch, for a full
   ranking).

**Margin**: DRLR maximises Q on the observed mask, and Q prefers the narrowest feasible
opening, so with the paper's Q the refined fingers sit on the mask's edge and a pixel of depth
noise collides (a quick check of GAdaNext → DRLR at the centroid, random-test, 100 trials: 70 %
/ 90 % SR for 4f-v1 / 3f-v2, 87 % / 96 % with the observed mask dilated 2 px). Every pose
therefore gets 2 px of clearance, from the policy's Q where it carries a margin
(``QParams.margin``: the shipped policies' since 2026-12-15, trained on the labels' Q) and else
from dilating the observed mask by ``margin_px`` (``default_margin_px`` picks it when a model
is loaded; the physics baseline of ``hybgrax.eval.methods`` dilates its mask 2 px too).

**Height**: the answer says how deep each grasp goes (``RankedGrasps.height`` above the table,
``tip_depth`` from the camera; ``hybgrax.pipeline.rules.grasp_heights``), since a robot must
lower the open fingers somewhere and the observed masks assume where. The fingers go 3 cm
(``grasp_depth``) below the surface at the point, as the masks assume; an enclosing grasp,
every open finger over bare table, goes lower, to the table or at most 4 cm
(``max_grasp_depth``) below the top (``descend="enclose"``): a small object is gripped at its
base, not on the sloped sides near its top. The physics benchmark executes this height
(``hybgrax.eval.rgbd``), so every variant, PM included, goes as deep by the same rule.

Variants behind the same interface (paper Table I, and the PM baseline of Table III), each at
the same GR-ConvNet points so that they differ only in (θ, w):

* ``hybgrasp`` — GAdaNext + DRLR (the paper's system);
* ``gadanext`` — only GAdaNext;
* ``drlr`` — only DRLR, from a uniform random start (seeded by ``seed``);
* ``rule`` — the rule-based search: exhaustive (1°, 20 px) Q on the observed mask, the best
  feasible candidate (the best by Q when none is);
* ``pm`` — the parallel model: GR-ConvNet's own angle and opening applied to the gripper as-is
  (width converted to the gripper's pixels and clipped to its range), at the first valid point
  in ``localize``'s order: PM has no feasibility check, so none chooses its point (the
  ``feasible`` flag is still reported).
"""

from hybgrax.observe import TRAIN_PX_PER_M, TRAIN_SIDE, crop_patch_jax, prepare_image
from hybgrax.pipeline.grasps import RankedGrasps
from hybgrax.pipeline.rules import default_margin_px
from hybgrax.pipeline.system import VARIANTS, HybGrasp

__all__ = ["HybGrasp", "RankedGrasps", "VARIANTS", "TRAIN_PX_PER_M", "TRAIN_SIDE",
           "crop_patch_jax", "prepare_image", "default_margin_px"]
