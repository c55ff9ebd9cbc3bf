"""`pbfwindow study CASE.toml`: spreading -> optimal layer -> sintering -> window, one report."""

from __future__ import annotations

NAME = "study"
HELP = "run the whole method from a TOML case and write report.html + study.json"
ORDER = 10


def add_arguments(p):
    p.add_argument("case", nargs="?", metavar="CASE.toml", help="study case (default: all defaults, PEEK)")
    p.add_argument("--scheduler", default="local",
                   help="'local' (Dask LocalCluster, default), 'none' or a scheduler address")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", default="study-out", metavar="DIR")
    p.add_argument("--quiet", action="store_true")


def run(args) -> int:
    from ..study import StudyCase, run_study
    case = StudyCase.from_toml(args.case) if args.case else StudyCase()
    study = run_study(case, args.out, scheduler=None if args.scheduler == "none" else args.scheduler,
                      workers=args.workers, progress=not args.quiet)
    print_study(study)
    return 0


def print_study(study):
    from ._common import print_window
    print(f"optimal layer thickness {study['layer_thickness_mm']} mm, packing fraction "
          f"{study['packing_fraction']}")
    for name, s2 in study["sintering"].items():
        print(f"--- sintering with {name} porosity {s2['porosity']:.3f}")
        if "window" in s2:
            print_window(s2["window"])
        else:
            print("  ", s2["error"])
    for n in study["notes"]:
        print("note:", n)
    print(f"report: {study['files']['report_html']}")
