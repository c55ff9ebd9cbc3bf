"""Arguments shared by several subcommands."""

from __future__ import annotations

import argparse
import re
from contextlib import contextmanager

from ...errors import InputError
from ...io import read_json
from ...limits import bound
from ...materials import load_material
from ...schema import arg_int, arg_layer_thickness_mm, arg_number
from ...sintering.calibration import apply_calibration
from ...sintering.laser import DEFAULT_MACHINE, SPOT_DIAMETER_MM, spot_radius_m
from ...sintering.track import DEFAULT_MESH, SinteringSettings
from ...sintering.window import LaserWindow
from ...spreading.trends import TrendReport, describe_trend
from ...spreading.window import SpreadingWindow, thin_end_note


def workers_arg(text: str) -> int:
    """An argparse `type` for --workers of a LocalCluster: 1 .. the workers bound
    (pbfwindow.limits: $PBFWINDOW_MAX_WORKERS, by default tied to the memory), read when
    the flag is parsed, so that a bad variable never stops --help."""
    try:
        hi = int(bound("workers"))
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return arg_int(ge=1, le=hi)(text)


#: --ranks of a LAMMPS run
RANKS_MAX = 4096
_ADDRESS = re.compile(r"^((tcp|tls|ucx|ws|wss)://)?[A-Za-z0-9_.\-]+:\d{1,5}$"
                      r"|^(tcp|tls|ucx|ws|wss)://\[[0-9A-Fa-f:]+\]:\d{1,5}$")


def scheduler_arg(text: str) -> str:
    """An argparse `type` for --scheduler: 'local', 'none' or a Dask scheduler address host:port."""
    if text in ("local", "none") or _ADDRESS.match(text):
        return text
    raise argparse.ArgumentTypeError(f"{text!r} is invalid: must be 'local', 'none' or a scheduler address "
                                     "such as tcp://host:8786")


@contextmanager
def named_by_flag(field: str, flag: str, value):
    """An error of the API's `field` named after the flag that set it (with the flag's value)."""
    try:
        yield
    except InputError as exc:
        if exc.field == field and value is not None:
            raise InputError(flag, value, f"{exc.allowed} ({field} in SI units)") from None
        raise


def check_workers_flag(args) -> None:
    """--workers sizes a LocalCluster: with another --scheduler it would be ignored, so it is refused."""
    if args.workers is not None and args.scheduler != "local":
        raise InputError("--workers", args.workers, f"sizes a LocalCluster (--scheduler local, the default); "
                                                    f"with --scheduler {args.scheduler} it has no meaning: leave it out")
def add_verbose(p):
    """--verbose: the Dask cluster's own logs (main sets the level before the command runs)."""
    p.add_argument("--verbose", action="store_true",
                   help="show the Dask cluster's own logs (default: off; failed runs are said either way)")


def add_material(p, default="peek"):
    p.add_argument("--material", default=default,
                   help=f"built-in material key or a TOML file (default: {default}; see `pbfwindow materials`)")


def add_sinter_options(p):
    p.add_argument("--layer-thickness-mm", type=arg_layer_thickness_mm(), default=0.13,
                   help="layer thickness t (default 0.13)")
    p.add_argument("--spot-diameter-mm", type=arg_number(gt=0, le=100.0), default=SPOT_DIAMETER_MM,
                   help=f"laser spot diameter (default {SPOT_DIAMETER_MM:g})")
    p.add_argument("--mesh", default=DEFAULT_MESH,
                   help="fine mesh: 'reference' (0.03 x 0.03 x 0.05 mm, METHOD 3.4), 'converged' "
                        f"(0.03 x 0.03 x 0.01 mm) or 'dx,dy,dz' in mm (default {DEFAULT_MESH}, the mesh the "
                        "shipped calibration was fitted on)")
    p.add_argument("--calibration", metavar="calibration.json", help="optics from `pbfwindow calibrate`")
    p.add_argument("--porosity", type=arg_number(), default=None,
                   help="powder porosity (default: from the material's tap density)")
    p.add_argument("--haz-outer-C", type=arg_number(), default=None,
                   help="outer HAZ threshold (default: the melt onset)")
    for flag, key, what in (("--power-max-W", "power_max_W", "laser power limit"),
                            ("--speed-min-mm-s", "speed_min_mm_s", "scan speed minimum"),
                            ("--speed-max-mm-s", "speed_max_mm_s", "scan speed maximum")):
        p.add_argument(flag, type=arg_number(), default=None,
                       help=f"machine {what} (default {getattr(DEFAULT_MACHINE, key):g})")
    p.add_argument("--scheduler", default=None, type=scheduler_arg,
                   help="run the points on Dask: 'local' (a LocalCluster) or a scheduler address")
    add_verbose(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def sinter_inputs(args):
    """(material, settings, machine) from the shared sinter options."""
    mat = load_material(args.material)
    if args.calibration:
        mat = apply_calibration(mat, read_json(args.calibration, "--calibration"))
    s = SinteringSettings(layer_thickness_m=args.layer_thickness_mm * 1e-3, mesh=args.mesh,
                       spot_radius_m=spot_radius_m(args.spot_diameter_mm),
                       porosity=args.porosity, haz_outer_C=args.haz_outer_C)
    machine = {k: v for k, v in (("power_max_W", args.power_max_W), ("speed_min_mm_s", args.speed_min_mm_s),
                                 ("speed_max_mm_s", args.speed_max_mm_s)) if v is not None}
    return mat, s, machine


def print_window(window: LaserWindow, files=None):
    """The laser window, its contour and interior points (and the window by risk) as text."""
    c, i, w = window.contour, window.interior, window.bounds
    print(f"layer thickness {window.layer_thickness_mm:.3f} mm, window "
          f"E_P = {w.energy_density_min_J_mm2:.5f} .. {w.energy_density_max_J_mm2:.5f} J/mm2")
    line = (f"contour : E_P = {c.energy_density_J_mm2:.5f} J/mm2, melt width {c.melt_width_mm:.3f} mm, "
            f"beam offset {c.beam_offset_mm:.3f} mm")
    if c.power_W:
        line += f"  (P = {c.power_W:.1f} W at v = {c.speed_mm_s:.0f} mm/s)"
    print(line)
    if i.feasible:
        line = (f"interior: E_P = {i.energy_density_J_mm2:.5f} J/mm2, melt width {i.melt_width_mm:.3f} mm, "
                f"max hatch {i.max_hatch_mm:.3f} mm")
        if i.power_W:
            line += f"  (P = {i.power_W:.1f} W at v = {i.speed_mm_s:.0f} mm/s)"
    else:
        line = f"interior: none. {i.reason[:1].upper()}{i.reason[1:]}."
    print(line)
    risk = window.risk
    if risk is not None:
        print("by risk (every track <= "
              f"{100 * risk.max_lack_of_fusion_fraction:g} % unfused, <= "
              f"{100 * risk.max_over_sintering_fraction:g} % over-sintered): "
              + ("none" if risk.empty else f"E_P = {risk.energy_density_min_J_mm2:.5f} .. "
                                           f"{risk.energy_density_max_J_mm2:.5f} J/mm2")
              + f"; interior inside: {risk.interior_inside}, contour inside: {risk.contour_inside}")
    print_files(files)


def print_spreading_window(window: SpreadingWindow, label: str | None = None):
    """One line: the optimal thickness with its speed, packing and density, or why there is none."""
    head = f"{label}: " if label else ""
    w = window
    if w.optimal_thickness_mm is not None:
        rel = "" if w.relative_density is None else f" ({w.relative_density:.3f} x rho_bulk,DEM)"
        print(f"{head}optimal thickness {w.optimal_thickness_mm:g} mm at {w.speed_m_s:g} m/s, "
              f"packing fraction {w.packing_fraction:.3f}, density {w.density_mean_g_cm3:.3f} g/cm3{rel}")
        note = thin_end_note(w)
        if note:
            print(f"{head}  {note}")
    else:
        print(f"{head}no acceptable layer: {w.reason}")


def print_failed_runs(failed: list[dict], total: int, what: str = "DEM runs"):
    """The end summary of the runs that failed, each named, said loudly (nothing when none)."""
    if not failed:
        return
    print(f"FAILED: {len(failed)} of {total} {what}; their layers are in no result above "
          "(spreading_failed.csv, the report's failed runs):")
    for f in failed:
        print(f"  {f['run']}: {f['error']}")


def print_files(files):
    for k, v in (files or {}).items():
        print(f"  {k}: {v}")


def print_bulk_density(res):
    """One line: rho_bulk,DEM against the material's measured (tap) density."""
    print(f"{res.material}: poured rho_bulk,DEM = {res.density_g_cm3:.4f} g/cm3 (packing {res.packing_fraction:.3f}, "
          f"{res.spheres} spheres, seed {res.seed}) vs measured tap density {res.tap_density_g_cm3:.4f} g/cm3 "
          f"(ratio {res.ratio_to_tap:.3f})")


def print_tap_density(summary):
    """Each seed's poured and tapped density and Hausner ratio, then the means."""
    for r in summary.runs:
        state = "converged" if r.converged else "NOT converged"
        print(f"{r.material} seed {r.seed}: poured {r.poured_density_kg_m3 / 1000:.4f} g/cm3, tapped "
              f"{r.tapped_density_g_cm3:.4f} g/cm3 after {r.taps} taps ({state}), Hausner ratio {r.hausner_ratio:.3f}, "
              f"{r.wall_s:.0f} s")
    hw = "" if summary.tapped_density_ci95_kg_m3 is None else f" +- {summary.tapped_density_ci95_kg_m3 / 1000:.4f} (95 %)"
    print(f"{summary.material}: tapped DEM density {summary.tapped_density_g_cm3:.4f} g/cm3{hw} over "
          f"{len(summary.runs)} seed(s) vs measured tap density {summary.tap_density_g_cm3:.4f} g/cm3 (ratio "
          f"{summary.ratio_to_tap:.3f}); poured {summary.poured_density_kg_m3 / 1000:.4f} g/cm3, Hausner ratio "
          f"{summary.hausner_ratio:.3f}")


def print_trends(trends: dict | None):
    """The trends with their 95 % intervals and the optimal-thickness bootstrap shares."""
    if not trends:
        return
    rep = TrendReport.model_validate(trends)
    for t in rep.trends:
        print("  " + describe_trend(t))
    for o in rep.optimal:
        shares = ", ".join(f"{k}: {v:.2f}" for k, v in o.shares.items())
        print(f"  {o.material}: optimal thickness over {o.resamples} bootstrap resamples of the seeds: {shares}")
