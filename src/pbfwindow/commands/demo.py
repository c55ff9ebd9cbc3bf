"""`pbfwindow demo`: the built-in PEEK case on the defaults, one command."""

from __future__ import annotations

NAME = "demo"
HELP = "run the PEEK sintering study on the defaults and print the laser parameters"
ORDER = 1


def add_arguments(p):
    p.add_argument("--out", default="pbfwindow-demo", metavar="DIR", help="output folder (default pbfwindow-demo)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    from ._common import print_window
    from ..sinter import run_sinter
    print("PEEK, layer 0.13 mm, preheat 330 C, 10 (P, v) tracks on the reference mesh")
    res = run_sinter("peek", out_dir=args.out, progress=not args.quiet)
    print(f"{len(res['rows'])} tracks in {res['wall_s']:.1f} s")
    print_window(res["window"], res["files"])
    return 0
