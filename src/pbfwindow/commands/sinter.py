"""`pbfwindow sinter`: the (P, v) sweep, melt pools and the laser window."""

from __future__ import annotations

from ._common import add_material, add_sinter_options, print_window, sinter_inputs

NAME = "sinter"
HELP = "sweep laser power x scan speed, measure melt pools, derive the laser window"
ORDER = 20


def add_arguments(p):
    add_material(p)
    add_sinter_options(p)
    p.add_argument("--points", metavar="FILE.csv", help="points to run (columns power_W, speed_mm_s); "
                   "default: the 10 points of the reference study")
    p.add_argument("--vtu", action="store_true", help="also write each track's fields as VTU for ParaView")
    p.add_argument("--out", default="sinter-out", metavar="DIR", help="output folder (default sinter-out)")


def run(args) -> int:
    from ..sinter import read_points, run_sinter
    mat, s, machine = sinter_inputs(args)
    points = read_points(args.points) if args.points else None
    res = run_sinter(mat, points=points, settings=s, out_dir=args.out, machine=machine,
                     scheduler=args.scheduler, vtu=args.vtu, progress=not args.quiet)
    print(f"{len(res['rows'])} tracks in {res['wall_s']:.1f} s")
    print_window(res["window"], res["files"])
    return 0
