"""LAMMPS throughput on the spreading benchmark case (the baseline of bench_dem.py).

~3000 PEEK spheres (simple_bed: a lattice pile, solid fraction ~0.25, 2 mm long, on a fixed base,
compacted for --settle-steps with the roller still), 3 x 0.5 mm periodic
bed, roller 5 mm, gap 0.13 mm, 0.2 m/s, 5 rad/s, dt = 1.8e-8 s, the table's contact
parameters.  For every LAMMPS found (PATH and $PBFWINDOW_LAMMPS_TEST) it runs 1 and 2
ranks; the baseline is the 1-rank run of the same build in the same session.

    python benchmarks/bench_lammps_jkr.py [--steps 2000] [--spheres 3000]
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from pbfwindow.errors import InputError
from pbfwindow.spreading.lammps import find_lammps, run_spreading, simple_bed
from pbfwindow.materials import load_material


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--spheres", type=int, default=3000)
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--out", default=None)
    ap.add_argument("--settle-steps", type=int, default=20000,
                    help="compaction run (roller still, dt 5e-8 s) before timing; 0 = lattice pile")
    a = ap.parse_args(argv)
    infos, seen = [], set()
    for name in [None] + [p for p in os.environ.get("PBFWINDOW_LAMMPS_TEST", "").split(os.pathsep) if p]:
        try:
            i = find_lammps(name)
        except InputError as exc:
            print(f"# skipped {name or 'PATH'}: {exc}")
            continue
        if i.path not in seen:
            seen.add(i.path)
            infos.append(i)
    if not infos:
        raise SystemExit("no LAMMPS found")
    n_base = 34 * 5                       # simple_bed's base for a 3 x 0.5 mm bed
    st, rx = simple_bed(n_pile=a.spheres - n_base, bed_length_m=3e-3, bed_width_m=0.5e-3, pile_length_m=2e-3,
                        seed=0)
    mat = load_material("peek")
    root = Path(a.out or tempfile.mkdtemp(prefix="bench_lammps_"))
    if a.settle_steps:
        s = run_spreading(st, mat, layer_thickness_m=1.3e-4, speed_m_s=0.0, omega_rad_s=0.0,
                          roller_diameter_m=5e-3, roller_x0_m=rx, time_step_s=5e-8, steps=a.settle_steps,
                          ranks=1, out_dir=root / "settle", executable=infos[0])
        st = s.final_state
        print(f"# settled {a.settle_steps} steps at dt 5e-8 s with {infos[0].version}: pile top "
              f"{st.position_m[~st.fixed, 2].max() * 1e3:.3f} mm, lost {s.particles_lost}")
    print(f"# {st.n} spheres ({int(st.fixed.sum())} fixed base), {a.steps} steps, dt 1.8e-8 s, out {root}")
    print(f"{'LAMMPS':<26} {'ranks':>5} {'loop s':>8} {'sphere-steps/s':>15} {'vs 1 rank':>9}")
    for info in infos:
        base = None
        for ranks in a.ranks:
            if ranks > 1 and not info.mpi_enabled:
                continue
            res = run_spreading(st, mat, layer_thickness_m=1.3e-4, speed_m_s=0.2, omega_rad_s=5.0,
                                roller_diameter_m=5e-3, roller_x0_m=rx, time_step_s=1.8e-8, steps=a.steps,
                                ranks=ranks, out_dir=root / f"{info.date}_{ranks}", executable=info)
            base = base or res.sphere_steps_per_s
            print(f"{info.version:<26} {ranks:>5} {res.wall_s:>8.3f} {res.sphere_steps_per_s:>15.3e} "
                  f"{res.sphere_steps_per_s / base:>9.2f}", flush=True)


if __name__ == "__main__":
    main()
