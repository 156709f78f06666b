"""``hybgrax score``: the heuristic Q of every candidate for a mask image; print the best."""

from __future__ import annotations

import math

from hybgrax.cli import add_q_arguments, json_line, number, q_from_args


MAX_MASK_PX = 256  # Q renders every candidate at the mask's size: 4000 px would need ~100 GB


def closed_reach(spec) -> float:
    """The farthest any finger reaches from the centre when the gripper is closed (px)."""
    r = float(spec.width_min) / 2
    return max(math.hypot(r + f.length, abs(f.offset) + f.thickness / 2) for f in spec.fingers())


def score_mask(mask, spec, grid_name: str = "train", top: int = 10, params=None) -> list[dict]:
    """Best feasible candidates of a mask, best first: [{"theta_deg", "width_px", "q"}, ...].

    Scored with ``params`` (default ``LABEL_Q``, the labels' Q). The mask is at the gripper's pixel
    scale (the patch is 64 px). It must hold the closed
    gripper (a smaller one observes nothing around the fingers, which would then land on
    unseen pixels and count as free) and be at most ``MAX_MASK_PX`` on a side; ValueError
    otherwise."""
    import numpy as np

    from hybgrax.grids import named_grid
    from hybgrax.quality import LABEL_Q, make_candidate_bank, score_bank, weak_labels

    side, need = mask.shape[0], 2 * math.ceil(closed_reach(spec)) + 1
    if side < need:
        raise ValueError(f"mask is {side}×{side} px, smaller than the closed {spec.name} gripper "
                         f"({need} px across at the patch scale)")
    if side > MAX_MASK_PX:
        raise ValueError(f"mask is {side}×{side} px; score takes at most {MAX_MASK_PX} px at the "
                         f"gripper's scale (the patch is 64 px): crop it around the grasp point")

    if float(spec.width_max) >= side:  # fingers wholly outside the mask: free by construction
        import warnings

        warnings.warn(f"mask is {side}×{side} px, narrower than the {spec.name} gripper's widest "
                      f"opening ({float(spec.width_max):g} px): openings from {side} px on put "
                      f"its fingers outside the mask, where nothing is seen and all counts as "
                      f"free", stacklevel=2)
    grid = named_grid(grid_name, spec)
    params = params or LABEL_Q
    bank = make_candidate_bank(spec, grid, mask.shape[0], params.margin)
    terms = score_bank(mask, bank, params)
    a, w = grid.shape
    labels = weak_labels(terms.q, terms.feasible, grid, n=min(top, a * w))
    out = []
    for t, wd, q, ok in zip(*(np.asarray(v) for v in (labels.thetas, labels.widths, labels.q,
                                                      labels.valid))):
        if ok:
            out.append({"theta_deg": round(math.degrees(float(t)), 4),
                        "width_px": round(float(wd), 4), "q": round(float(q), 6)})
    return out


def _score(args) -> int:
    from hybgrax.grippers import resolve_gripper
    from hybgrax.images import check_output, read_mask, sample_mask_path

    spec = resolve_gripper(args.gripper)
    if args.out:
        check_output(args.out)
    path = args.mask or sample_mask_path()
    mask = read_mask(path)
    if not mask.any():
        raise ValueError(f"{path}: the mask has no object pixel (object = non-zero)")
    try:
        cands = score_mask(mask, spec, args.grid, args.top, q_from_args(args))
    except ValueError as e:  # a mask it cannot judge: say which file
        raise ValueError(f"{path}: {e}") from None
    if args.out:
        from hybgrax.images import write_image
        from hybgrax.viz.gripper import draw_candidates

        poses = [(math.radians(c["theta_deg"]), c["width_px"]) for c in cands]
        write_image(args.out, draw_candidates(mask, spec, poses, [c["q"] for c in cands]))
    if args.json:
        print(json_line({"gripper": spec.name, "mask": path, "grid": args.grid,
                         "candidates": cands}))
        return 0
    print(f"{spec.name} on {path} ({mask.shape[0]}x{mask.shape[1]}, {int(mask.sum())} object px),"
          f" grid {args.grid}: {len(cands)} feasible candidate(s) shown")
    if not cands:
        print("no feasible candidate: every pose collides or misses the object")
    for k, c in enumerate(cands, 1):
        print(f"{k:3d}  theta {c['theta_deg']:7.2f} deg  width {c['width_px']:5.1f} px  "
              f"Q {c['q']:9.4f}")
    return 0


def register(sub) -> None:
    """Add ``hybgrax score``."""
    p = sub.add_parser("score", help="score (theta, width) candidates of a gripper on a mask image")
    p.add_argument("--gripper", required=True, help="preset name or FILE.toml")
    p.add_argument("--mask", help="binary mask image, non-zero = object, centre = grasp point "
                                  "(default: the packaged sample mask)")
    p.add_argument("--grid", choices=["train", "coarse", "exhaustive", "authors"], default="train")
    add_q_arguments(p)
    p.add_argument("--top", type=number(1, integer=True), default=10, help="how many candidates to print")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", help="also draw the printed candidates on the mask (PNG)")
    p.set_defaults(func=_score)
