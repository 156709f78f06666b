"""``hybgrax gripper show|list``: look at a gripper spec."""

from __future__ import annotations

from hybgrax.cli import number
from hybgrax.grippers import PRESETS, get_gripper, resolve_gripper


def _show(args) -> int:
    from hybgrax.images import write_image
    from hybgrax.viz.gripper import draw_gripper_sheet

    spec = resolve_gripper(args.gripper)
    widths = tuple(args.widths) if args.widths else None
    lo, hi = float(spec.width_min), float(spec.width_max)
    outside = [w for w in widths or () if not lo <= w <= hi]
    if outside:
        raise ValueError(f"--widths {' '.join(f'{w:g}' for w in outside)}: outside "
                         f"{spec.name}'s opening range {lo:g}-{hi:g} px")
    write_image(args.out, draw_gripper_sheet(spec, thetas_deg=tuple(args.thetas), widths=widths))
    print(f"wrote {args.out}: {spec.name}, {spec.num_fingers} fingers, "
          f"width {float(spec.width_min):g}-{float(spec.width_max):g} px")
    return 0


def _list(args) -> int:
    for name in PRESETS:
        s = get_gripper(name)
        print(f"{name:14s} {s.num_fingers} fingers  width {float(s.width_min):g}-"
              f"{float(s.width_max):g} px")
    return 0


def register(sub) -> None:
    """Add ``hybgrax gripper show`` and ``hybgrax gripper list``."""
    p = sub.add_parser("gripper", help="inspect gripper specs")
    g = p.add_subparsers(dest="gripper_command", metavar="ACTION")
    g.required = True
    show = g.add_parser("show", help="draw open footprint and closing sweep at a few poses")
    show.add_argument("gripper", help="preset name or FILE.toml")
    show.add_argument("--out", required=True, help="output image, e.g. gripper.png")
    show.add_argument("--thetas", type=number(-3600, 3600), nargs="+", default=[0.0, 30.0, 90.0],
                      help="angles in degrees (default: 0 30 90)")
    show.add_argument("--widths", type=number(1, 1000), nargs="+", help="widths in px (default: min mid max)")
    show.set_defaults(func=_show)
    ls = g.add_parser("list", help="list the presets")
    ls.set_defaults(func=_list)
