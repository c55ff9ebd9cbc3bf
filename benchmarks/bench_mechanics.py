"""Benchmark: one PEEK track's mechanical solve at the reference mesh vs its thermal solve.

Baseline (named, measured in the same run): the thermal solve of the same track
as `pbfwindow sinter` runs it (sinter.simulate_track, reference mesh).  Rows:
* mechanics, one solve on the FULL thermal mesh (total formulation: the track
  born at once at 351 C and cooled to the 330 C bed);
* the same solve on the cropped box (default: stress-bearing box + 2 soft layers);
* the thermal run the stress history needs (through 0.7 s of cooling) and the
  whole history (scan snapshots, 5 cooling steps, cooled bed).
Also prints the issue-6 results for the contour and interior parameters
(E_P = 0.0199 / 0.0181 J/mm^2 at v = 3000 mm/s, P = E_P * 0.6 mm * v).

    python benchmarks/bench_mechanics.py [--quick]   (--quick: contour only)
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from pbfwindow.materials import load_material
from pbfwindow.sintering.mechanics import ElasticProperties, solve_history
from pbfwindow.sintering.mechanics.history import MechanicsSettings, element_mean, mechanics_from_thermal
from pbfwindow.sintering.mechanics.solver import crop_box
from pbfwindow.sintering.track import SinteringSettings, simulate_track, thermal_for_mechanics

CASES = {"contour": 0.0199, "interior": 0.0181}
SPEED = 3000.0


def one_solve(res, props, crop):
    mesh = res.mesh
    act = element_mean(mesh, res.consolidation) >= 1.0 - 1e-12
    T = np.full(mesh.shape, res.preheat_C)
    if crop:
        sl, mesh = crop_box(mesh, act, MechanicsSettings().crop_margin_elements)
        T = T[sl]
        act = element_mean(mesh, res.consolidation[sl]) >= 1.0 - 1e-12
    t0 = time.perf_counter()
    st = solve_history(mesh, props, [T], [act], res.props.melt_onset_C, boundary="bottom")[0]
    return time.perf_counter() - t0, st, mesh


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    peek = load_material("peek")
    props = ElasticProperties.from_material(peek)
    s = SinteringSettings()
    # warm up the numba caches so no row pays compilation
    _, small = simulate_track(peek, 30.0, 3000.0, SinteringSettings(track_length_m=2.0e-3, mesh=(75e-6, 75e-6, 75e-6)))
    one_solve(small, props, True)
    rows, results = [], {}
    for name, EP in CASES.items():
        P = EP * 0.6 * SPEED
        t0 = time.perf_counter()
        _, res_melt = simulate_track(peek, P, SPEED, s)
        t_th = time.perf_counter() - t0
        t_full, st_full, m_full = one_solve(res_melt, props, False)
        t_crop, st_crop, m_crop = one_solve(res_melt, props, True)
        t0 = time.perf_counter()
        res = thermal_for_mechanics(peek, P, SPEED, s, MechanicsSettings())
        t_th_cool = time.perf_counter() - t0
        tm = mechanics_from_thermal(res, peek, MechanicsSettings(), props=props)
        its = sum(x["cg_iterations"] for x in tm.summaries)
        rows += [
            (name, "thermal solve (baseline: sinter.simulate_track)", res_melt.mesh.n_nodes, res_melt.steps, t_th, 1.0),
            (name, "mechanics, one solve, full mesh", m_full.n_nodes, st_full.solve.iterations, t_full, t_full / t_th),
            (name, "mechanics, one solve, cropped box", m_crop.n_nodes, st_crop.solve.iterations, t_crop, t_crop / t_th),
            (name, "thermal run through 0.7 s cooling", res.mesh.n_nodes, res.steps, t_th_cool, t_th_cool / t_th),
            (name, f"mechanics, history ({len(tm.states)} steps)", tm.mesh.n_nodes, its, tm.wall_s, tm.wall_s / t_th)]
        results[name] = {"power_W": P, "speed_mm_s": SPEED, "energy_density_J_mm2": EP,
                         "after_cooling": tm.summaries[-1],
                         "one_solve_full_mesh_max_von_mises_MPa": float(st_full.von_mises_Pa[st_full.active].max()) * 1e-6,
                         "steps": [{k: x[k] for k in ("label", "stress_bearing_elements", "max_von_mises_MPa",
                                                      "max_distortion_um", "cg_iterations")} for x in tm.summaries]}
        if args.quick:
            break
    print(f"{'case':9s} {'run':50s} {'nodes':>7s} {'it/steps':>8s} {'wall s':>8s} {'ratio':>6s}")
    for r in rows:
        print(f"{r[0]:9s} {r[1]:50s} {r[2]:7d} {r[3]:8d} {r[4]:8.2f} {r[5]:6.2f}")
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
