"""Benchmark of the sintering stage: sweep and window wall time, mesh convergence, against scikit-fem.

    python benchmarks/bench_sinter.py [--quick] [--out FILE.json]

Times, in one run on one machine:
1. the 10-point (P, v) sweep + window at the reference mesh (goal <= 10 s wall)
   and at the 'converged' mesh (goal <= 60 s), with nodes, time steps and
   seconds per track; the numba JIT cache is warmed by a small run first;
2. the mesh convergence of w, d, T_max and HAZ for one or two tracks
   (reference, 'converged' and finer meshes: the z spacing matters most);
3. one track solved by a straightforward scikit-fem implementation
   (benchmarks/skfem_baseline.py: assembled matrices, implicit Euler, CG) and by
   pbfwindow under the SAME constant properties and boundary condition on the
   SAME nodes: wall times, the speed ratio (goal >= 10x) and the accuracy of both
   against the closed-form moving-source solution (the referee), so that the
   comparison is at equal accuracy.

Prints markdown tables and writes the figures to benchmarks/results/sinter.json
(sinter_quick.json with --quick) atomically.  No timed assertions: the numbers
are for the README; the lead reruns them on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

# One BLAS thread: the baseline's CG works on vectors of ~1e5 entries, where
# OpenBLAS threads only add spin-wait latency (3-10x slower dots on a loaded
# 2-core machine).  This favours the baseline; numba's threads are unaffected.
for _v in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
# numba's OpenMP layer spin-waits between parallel regions by default; when other
# processes share the 2 cores a spinning thread steals the core its partner needs
# (measured here: 4-6 s instead of ~1 s per reference track at load ~6).  Passive
# waiting costs microseconds per region on a quiet machine.  Override by setting it.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numba
import skfem_baseline
from scipy.optimize import minimize_scalar

from pbfwindow.errors import InputError
from pbfwindow.io import write_json
from pbfwindow.materials import load_material
from pbfwindow.sintering.track import (
    DEFAULT_POINTS,
    SinteringSettings,
    beam_of,
    run_sinter,
    simulate_track,
)
from pbfwindow.sintering.thermal import BedProperties, build_mesh, simulate, single_track
from pbfwindow.sintering.thermal.analytic import temperature_rise
from pbfwindow.sintering.thermal.kernels import KELVIN, SIGMA_SB

MATERIAL = "peek"
REF = "reference"
CONV = "converged"


def mm(v):
    return 1e3 * v


def table(header, rows):
    """A markdown table (floats to 4 significant digits)."""
    def f(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(f(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- 1. sweep

def warm_jit():
    """Load/compile every numba kernel once (a short track on a coarse-ish mesh)."""
    t0 = time.perf_counter()
    simulate_track(MATERIAL, 20.0, 3000.0, SinteringSettings(track_length_m=1.6e-3, mesh=(60e-6, 60e-6, 60e-6)))
    return time.perf_counter() - t0


def time_sweep(mesh, points):
    """Wall time of run_sinter (sweep + window + CSV/JSON, no plots) in a fresh folder (no resume)."""
    s = SinteringSettings(mesh=mesh)
    with tempfile.TemporaryDirectory(prefix="bench_sinter_") as tmp:
        t0 = time.perf_counter()
        err = None
        try:
            out = run_sinter(MATERIAL, points=points, settings=s, out_dir=tmp, progress=False, plots=False)
            rows, window = [r.model_dump() for r in out.rows], out.window.model_dump()
        except InputError as exc:   # the window can fail on an odd sweep; the timing still counts
            err, rows, window = str(exc), [], None
        wall = time.perf_counter() - t0
    per_track = [r["wall_s"] for r in rows]
    res = {"mesh": mesh, "spacing_m": list(s.mesh), "points": len(points), "wall_s": wall,
           "nodes_min": min((r["nodes"] for r in rows), default=0),
           "nodes_max": max((r["nodes"] for r in rows), default=0),
           "time_steps_total": int(sum(r["time_steps"] for r in rows)),
           "time_steps_min": min((r["time_steps"] for r in rows), default=0),
           "time_steps_max": max((r["time_steps"] for r in rows), default=0),
           "s_per_track_mean": float(np.mean(per_track)) if per_track else float("nan"),
           "s_per_track_max": max(per_track, default=float("nan")),
           "max_energy_imbalance": max((abs(r["energy_imbalance"]) for r in rows), default=float("nan")),
           "rows": rows, "error": err}
    if window is not None:
        res["window"] = {k: window.get(k) for k in ("bounds", "contour", "interior")}
    return res


# ----------------------------------------------------------------------------- 2. convergence

def convergence(tracks, meshes):
    """w, d, T_max, HAZ of each track on each mesh, and the change against the finest z mesh."""
    out = []
    Tb = load_material(MATERIAL).powder.preheat_C
    for P, v in tracks:
        runs = []
        for name, spacing in meshes:
            t0 = time.perf_counter()
            mp, res = simulate_track(MATERIAL, P, v, SinteringSettings(mesh=spacing))
            runs.append({"power_W": P, "speed_mm_s": v, "mesh": name, "spacing_mm": [mm(h) for h in res.mesh.fine_spacing_m],
                         "nodes": res.mesh.n_nodes, "time_steps": res.steps, "wall_s": time.perf_counter() - t0,
                         "width_mm": mm(mp.width_m), "depth_mm": mm(mp.depth_m),
                         "peak_temperature_C": mp.peak_temperature_C, "haz_mm": mm(mp.haz_m)})
        # referee: the finest z spacing at the reference x-y spacing
        ref = min((r for r in runs if r["spacing_mm"][:2] == runs[0]["spacing_mm"][:2]),
                  key=lambda r: r["spacing_mm"][2])
        for r in runs:
            for q in ("width_mm", "depth_mm", "haz_mm"):
                r[f"{q}_change"] = r[q] / ref[q] - 1.0 if ref[q] else float("nan")
            rise, rise_ref = r["peak_temperature_C"] - Tb, ref["peak_temperature_C"] - Tb
            r["peak_rise_change"] = rise / rise_ref - 1.0
            r["versus"] = ref["mesh"]
        out += runs
    return out


# ----------------------------------------------------------------------------- 3. scikit-fem

def constant_bed(material, surface_coeff):
    """BedProperties of a copy of the material that never consolidates (melt range far
    above any temperature reached), constant k and c_p, and the radiation folded into
    a constant surface coefficient, so that pbfwindow solves the baseline's linear model."""
    th = material.thermal.model_copy(update={"melt_onset_C": 2800.0, "melt_end_C": 2900.0,
                                             "decomposition_C": 2950.0, "emissivity": 0.0,
                                             "convection_W_m2K": surface_coeff})
    mat = material.model_copy(update={"thermal": th})
    return BedProperties.from_material(mat)


def analytic_peak(x, y, z, t_end, kw):
    """Peak over t in (0, t_end] of the closed-form rise at one point (bounded search)."""
    v, r = kw["speed_m_s"], kw["spot_radius_m"]
    tp = x / v
    lo, hi = max(1e-9, tp - 0.5 * r / v), min(t_end, tp + 6.0 * r / v)
    f = lambda t: -temperature_rise(x, y, z, t, **kw)
    best = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4 * r / v})
    return max(-best.fun, -f(hi))


#: pbfwindow variants solved beside the baseline: (label, mesh, dT_tol_K, repeats)
PBF_VARIANTS = [("pbfwindow, reference mesh, dT_tol 10 K (default)", REF, 10.0, 3),
                ("pbfwindow, reference mesh, dT_tol 2 K", REF, 2.0, 1),
                ("pbfwindow, 'converged' mesh, dT_tol 10 K", CONV, 10.0, 3)]


def skfem_comparison(P, v_mm_s, track_length_m, quick=False):
    """One track under constant properties: the scikit-fem baseline on the reference mesh,
    pbfwindow on the same mesh (and on the 'converged' one), all against the analytic peak."""
    material = load_material(MATERIAL)
    s = SinteringSettings(track_length_m=track_length_m)
    beam = beam_of(material, s)
    Tb = material.powder.preheat_C
    th = material.thermal
    h_lin = th.convection_W_m2K + 4.0 * th.emissivity * SIGMA_SB * (Tb + KELVIN) ** 3
    props = constant_bed(material, h_lin)
    k = float(props.ksolid_grid_W_mK[0]) * (1.0 - props.porosity)
    cv = props.rho_powder_kg_m3 * props.cp_min_J_kgK
    v = v_mm_s * 1e-3
    path = single_track(P, v, track_length_m)
    kw = {"power_W": P, "speed_m_s": v, "spot_radius_m": beam.spot_radius_m,
          "attenuation_per_m": beam.attenuation_per_m, "absorptivity": beam.absorptivity,
          "conductivity_W_mK": k, "volumetric_heat_J_m3K": cv}
    targets = [(0.5 * track_length_m, yy, zz) for yy in (0.0, 0.5 * beam.spot_radius_m)
               for zz in (0.0, 0.05e-3, 0.10e-3)]
    exact_cache = {}

    def probe(mesh, field_rise):
        """Peak rise at the nodes nearest the targets, and the analytic peak at those nodes."""
        out = []
        for tx, ty, tz in targets:
            i, j, kk = (int(np.argmin(np.abs(c - t))) for c, t in ((mesh.x, tx), (mesh.y, ty), (mesh.z, tz)))
            key = (mesh.x[i], mesh.y[j], mesh.z[kk])
            if key not in exact_cache:
                exact_cache[key] = analytic_peak(*key, path.end_time_s, kw)
            out.append({"x_mm": mm(key[0]), "y_mm": mm(key[1]), "depth_mm": mm(key[2]),
                        "analytic_K": exact_cache[key], "fem_K": float(field_rise[i, j, kk])})
        return out

    def errors(pr):
        e = np.array([p["fem_K"] / p["analytic_K"] - 1.0 for p in pr])
        return float(np.abs(e).max()), float(np.sqrt(np.mean(e * e)))

    solvers = []
    ref_mesh = None
    for label, mesh_name, tol, repeats in PBF_VARIANTS:
        if quick:                      # smoke run: one repeat, no tight-tolerance variant
            if tol != 10.0:
                continue
            repeats = 1
        spacing = SinteringSettings(mesh=mesh_name).mesh
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            mesh = build_mesh(path.bbox, spacing, beam.spot_radius_m, s.layer_thickness_m, beam.attenuation_per_m)
            res = simulate(props, path, beam, mesh, preheat_C=Tb, dwell_max_s=0.0, dT_tol_K=tol)
            walls.append(time.perf_counter() - t0)
        if mesh_name == REF and ref_mesh is None:
            ref_mesh = mesh
        pr = probe(mesh, res.T_peak_C - Tb)
        mx, rms = errors(pr)
        solvers.append({"solver": label, "mesh": mesh_name, "nodes": mesh.n_nodes, "time_steps": res.steps,
                        "dT_tol_K": tol, "wall_s": float(np.median(walls)), "repeats": repeats,
                        "delivered_J": res.energy["delivered_J"],
                        "energy_imbalance": res.energy["relative_imbalance"],
                        "max_err_vs_analytic": mx, "rms_err_vs_analytic": rms, "probes": pr})

    base = skfem_baseline.solve_track(ref_mesh.x, ref_mesh.y, ref_mesh.z, power_W=P, speed_m_s=v,
                                      track_length_m=track_length_m, spot_radius_m=beam.spot_radius_m,
                                      attenuation_per_m=beam.attenuation_per_m,
                                      absorptivity=beam.absorptivity, conductivity_W_mK=k,
                                      volumetric_heat_J_m3K=cv, surface_coeff_W_m2K=h_lin,
                                      end_time_s=path.end_time_s)
    pr = probe(ref_mesh, base.peak_rise_K)
    mx, rms = errors(pr)
    sk = {"solver": "scikit-fem: implicit Euler, consistent mass, CG + Jacobi", "mesh": REF,
          "nodes": ref_mesh.n_nodes, "time_steps": base.steps, "dt_s": base.dt_s, "wall_s": base.wall_s,
          "setup_s": base.setup_s, "stepping_s": base.stepping_s, "cg_iterations": base.cg_iterations,
          "delivered_J": base.delivered_J, "repeats": 1,
          "max_err_vs_analytic": mx, "rms_err_vs_analytic": rms, "probes": pr}
    for sv in solvers:
        sv["speed_ratio"] = base.wall_s / sv["wall_s"]
        if sv["mesh"] == REF:   # same nodes: node-by-node agreement with the baseline
            sv["max_diff_vs_skfem"] = float(max(abs(a["fem_K"] / b["fem_K"] - 1.0) for a, b in zip(sv["probes"], pr)))
    return {"power_W": P, "speed_mm_s": v_mm_s, "track_length_mm": mm(track_length_m),
            "constants": {"conductivity_W_mK": k, "volumetric_heat_J_m3K": cv, "surface_coeff_W_m2K": h_lin,
                          "preheat_C": Tb, "attenuation_per_m": beam.attenuation_per_m,
                          "absorptivity": beam.absorptivity, "spot_radius_m": beam.spot_radius_m},
            "skfem": sk, "pbfwindow": solvers}


# ----------------------------------------------------------------------------- main

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shrink everything for a smoke run (< 1 min)")
    ap.add_argument("--out", default=None, help="result JSON (default benchmarks/results/sinter[_quick].json)")
    a = ap.parse_args(argv)
    out_file = Path(a.out) if a.out else HERE / "results" / ("sinter_quick.json" if a.quick else "sinter.json")
    t_all = time.perf_counter()
    info = {"date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "python": platform.python_version(), "machine": platform.machine(), "cpu_count": os.cpu_count(),
            "numba_threads": numba.get_num_threads(), "numba": numba.__version__,
            "numba_threading_layer": None, "quick": a.quick,
            "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
            "load_average_start": os.getloadavg() if hasattr(os, "getloadavg") else None}
    import skfem
    info["scikit_fem"] = skfem.__version__
    print(f"# Sintering benchmark ({'quick' if a.quick else 'full'}): numba threads = {info['numba_threads']}, "
          f"BLAS threads = {info['blas_threads']}, OMP_WAIT_POLICY = {info['omp_wait_policy']}, "
          f"{info['cpu_count']} CPUs, "
          f"load average {tuple(round(x, 2) for x in info['load_average_start'])}")

    info["jit_warmup_s"] = warm_jit()
    try:
        info["numba_threading_layer"] = numba.threading_layer()
    except ValueError:
        pass
    print(f"JIT warm-up (one short track): {info['jit_warmup_s']:.2f} s\n")

    # 1. sweeps
    sweeps = [time_sweep(REF, DEFAULT_POINTS)]
    if not a.quick:
        sweeps.append(time_sweep(CONV, DEFAULT_POINTS))
    goals = {REF: 10.0, CONV: 60.0}
    print("## 10-point sweep + window (run_sinter, no plots)\n")
    print(table(["mesh", "fine dx x dy x dz (mm)", "nodes", "time steps / track", "s / track (mean, max)",
                 "sweep + window wall (s)", "goal (s)", "max energy imbalance"],
                [[s["mesh"], " x ".join(f"{mm(h):g}" for h in s["spacing_m"]),
                  f"{s['nodes_min']}-{s['nodes_max']}", f"{s['time_steps_min']}-{s['time_steps_max']}",
                  f"{s['s_per_track_mean']:.3f}, {s['s_per_track_max']:.3f}", s["wall_s"], goals[s["mesh"]],
                  f"{s['max_energy_imbalance']:.1e}"] for s in sweeps]))
    for s in sweeps:
        if s["error"]:
            print(f"\nwindow on the {s['mesh']} mesh failed: {s['error']}")
        elif "window" in s:
            w, c, i = s["window"]["bounds"], s["window"]["contour"], s["window"]["interior"]
            if not (w and c and i):
                print(f"\n{s['mesh']} mesh: window {s['window']}")
                continue
            print(f"\n{s['mesh']} mesh: window E_P {w['energy_density_min_J_mm2']:.4g}-"
                  f"{w['energy_density_max_J_mm2']:.4g} J/mm2; contour E_P {c['energy_density_J_mm2']:.4g} J/mm2, "
                  f"beam offset {c['beam_offset_mm']:.4g} mm; interior E_P {i['energy_density_J_mm2']:.4g} J/mm2, "
                  f"max hatch {i['max_hatch_mm']:.4g} mm")
    print()

    # 2. mesh convergence
    if a.quick:
        tracks = [(20.0, 3000.0)]
        meshes = [(REF, REF), (CONV, CONV)]
    else:
        tracks = [(20.0, 3000.0), (16.0, 1000.0)]
        meshes = [(REF, REF), ("dz 0.025", (30e-6, 30e-6, 25e-6)), (CONV, CONV),
                  ("dz 0.005", (30e-6, 30e-6, 5e-6)), ("dx,dy 0.015, dz 0.01", (15e-6, 15e-6, 10e-6))]
    conv = convergence(tracks, meshes)
    print("## Mesh convergence (relative change against the finest z spacing at dx = dy = 0.03 mm)\n")
    print(table(["P (W)", "v (mm/s)", "mesh", "dx x dy x dz (mm)", "nodes", "steps", "wall (s)",
                 "w (mm)", "d (mm)", "T_max (C)", "HAZ (mm)", "dw", "dd", "d(T_max - T_b)", "dHAZ"],
                [[r["power_W"], r["speed_mm_s"], r["mesh"], " x ".join(f"{h:g}" for h in r["spacing_mm"]),
                  r["nodes"], r["time_steps"], r["wall_s"], r["width_mm"], r["depth_mm"],
                  r["peak_temperature_C"], r["haz_mm"], f"{100 * r['width_mm_change']:+.2f} %",
                  f"{100 * r['depth_mm_change']:+.2f} %", f"{100 * r['peak_rise_change']:+.2f} %",
                  f"{100 * r['haz_mm_change']:+.2f} %"] for r in conv]))
    print()

    # 3. scikit-fem baseline
    track_len = 0.6e-3 if a.quick else 2.4e-3
    cmp_ = skfem_comparison(20.0, 3000.0, track_len, quick=a.quick)
    sk = cmp_["skfem"]
    print(f"## One track, constant properties: scikit-fem baseline vs pbfwindow "
          f"(P = {cmp_['power_W']:g} W, v = {cmp_['speed_mm_s']:g} mm/s, track {cmp_['track_length_mm']:g} mm, "
          f"no consolidation)\n")
    print("Error: peak temperature rise at 6 probe nodes mid-track (depth 0, 0.05, 0.1 mm; y = 0 and r/2) "
          "against the closed-form moving-source solution.\n")
    rows = [[sk["solver"], sk["mesh"], sk["nodes"], sk["time_steps"],
             f"{sk['wall_s']:.2f} (setup {sk['setup_s']:.2f})", "1 (baseline)",
             f"{100 * sk['max_err_vs_analytic']:.2f} %", f"{100 * sk['rms_err_vs_analytic']:.2f} %", "-"]]
    for sv in cmp_["pbfwindow"]:
        rows.append([sv["solver"], sv["mesh"], sv["nodes"], sv["time_steps"], f"{sv['wall_s']:.3f}",
                     f"{sv['speed_ratio']:.1f}x", f"{100 * sv['max_err_vs_analytic']:.2f} %",
                     f"{100 * sv['rms_err_vs_analytic']:.2f} %",
                     f"{100 * sv['max_diff_vs_skfem']:.2f} %" if "max_diff_vs_skfem" in sv else "-"])
    print(table(["solver", "mesh", "nodes", "time steps", "wall (s)", "speed ratio (skfem / this)",
                 "max err vs analytic", "rms err vs analytic", "max diff vs skfem (same nodes)"], rows))
    print("\nPeak temperature rise at the probe nodes: analytic (K) at the reference-mesh nodes, and each "
          "solver's relative error against the analytic value at its own node:\n")
    allp = [("scikit-fem", sk["probes"])] + [(sv["solver"].replace("pbfwindow, ", ""), sv["probes"])
                                             for sv in cmp_["pbfwindow"]]
    prow = [[bp["y_mm"], bp["depth_mm"], bp["analytic_K"], bp["fem_K"]]
            + [f"{100 * (p[n]['fem_K'] / p[n]['analytic_K'] - 1):+.2f} %" for _, p in allp]
            for n, bp in enumerate(sk["probes"])]
    print(table(["y (mm)", "depth (mm)", "analytic (K)", "scikit-fem (K)"] + [n for n, _ in allp], prow))
    best_equal = [sv for sv in cmp_["pbfwindow"] if sv["max_err_vs_analytic"] <= sk["max_err_vs_analytic"]]
    if best_equal:
        b = min(best_equal, key=lambda sv: sv["wall_s"])
        cmp_["speed_ratio_equal_accuracy"] = b["speed_ratio"]
        cmp_["equal_accuracy_solver"] = b["solver"]
        print(f"\nAt equal or better accuracy than the baseline: {b['solver']}, "
              f"{b['speed_ratio']:.1f}x faster (goal >= 10x).")
    else:
        cmp_["speed_ratio_equal_accuracy"] = None
        print("\nNo pbfwindow variant reached the baseline's accuracy.")
    pb0 = cmp_["pbfwindow"][0]
    print(f"Delivered energy: scikit-fem {sk['delivered_J']:.5g} J, pbfwindow {pb0['delivered_J']:.5g} J "
          f"(pbfwindow energy imbalance {pb0['energy_imbalance']:.1e}).  scikit-fem stepping alone "
          f"{sk['stepping_s']:.2f} s, {sk['cg_iterations']} CG iterations in {sk['time_steps']} steps "
          f"(scipy sparse runs on one thread; numba on {info['numba_threads']}).  Probe nodes of the finer mesh "
          f"sit at slightly different depths: the analytic value there is their referee.")

    info["total_wall_s"] = time.perf_counter() - t_all
    info["load_average_end"] = os.getloadavg() if hasattr(os, "getloadavg") else None
    write_json(out_file, {"info": info, "sweeps": sweeps, "convergence": conv, "skfem_comparison": cmp_})
    print(f"\nTotal {info['total_wall_s']:.1f} s; results in {out_file}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
