"""Wall time of the spreading study and its speed-up from 1 to 2 Dask workers.

Default: the same four PEEK spreading points (thickness study at 0.2 m/s, t = 0.10,
0.12, 0.14, 0.15 mm, one seed, the study's dosed pile on a reduced 0.5 x 0.2 mm
bed) run by `run_spreading_study` on a Dask LocalCluster of 1 worker and then of 2
workers (one numba thread each), each in a fresh folder so nothing is resumed.
The baseline is the 1-worker run; the layers must be identical (same seeds).

--full instead times the whole default study (`pbfwindow study`: the METHOD
design, 10 points x 3 seeds on the 1.2 x 0.3 mm bed, then the sintering stage)
on 2 workers: about 40 min on a quiet 2-core machine.

    python benchmarks/bench_study.py [--full]

Writes benchmarks/results/study_workers.json (or study_full.json).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    from pbfwindow.io import write_json
    if a.full:
        from pbfwindow.study.study import StudyCase, run_study
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            study = run_study(StudyCase(), tmp, workers=2, progress=True)
            wall = time.perf_counter() - t
        res = {"wall_s": wall, "spreading_wall_s": study["spreading"]["wall_s"],
               "runs": len(study["spreading"]["rows"]), "failed": len(study["spreading"]["failed"]),
               "optimal_thickness_mm": study["layer_thickness_mm"], "loadavg_at_end": os.getloadavg()}
        print(f"full study: {wall:.0f} s wall ({res['spreading_wall_s']:.0f} s spreading, {res['runs']} runs, "
              f"{res['failed']} failed), optimal thickness {res['optimal_thickness_mm']} mm")
        write_json(a.out or "benchmarks/results/study_full.json", res)
        return 0

    from pbfwindow.spreading.study import run_spreading_study
    case = {"bed_length_m": 0.5e-3, "bed_width_m": 0.2e-3}
    kw = dict(design="thickness", seeds=1, thicknesses_mm=[0.10, 0.12, 0.14, 0.15], case=case, progress=False)
    out = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            r = run_spreading_study("peek", out_dir=tmp, scheduler="local", workers=workers, **kw)
            out[workers] = {"wall_s": time.perf_counter() - t, "rows": r.rows}
        each = ", ".join(format(x["wall_s"], ".0f") for x in r.rows)
        print(f"{workers} worker(s): {out[workers]['wall_s']:.1f} s for {len(r['rows'])} runs ({each} s each)")
    same = [x["density_mean_g_cm3"] for x in out[1]["rows"]] == [x["density_mean_g_cm3"] for x in out[2]["rows"]]
    up = out[1]["wall_s"] / out[2]["wall_s"]
    print()
    print("| workers | wall (s) | speed-up |")
    print("|---|---|---|")
    print(f"| 1 (baseline) | {out[1]['wall_s']:.1f} | 1.00 |")
    print(f"| 2 | {out[2]['wall_s']:.1f} | {up:.2f} |")
    print(f"identical layers on 1 and 2 workers: {same}")
    Path("benchmarks/results").mkdir(parents=True, exist_ok=True)
    write_json(a.out or "benchmarks/results/study_workers.json",
               {"wall_s": {str(k): v["wall_s"] for k, v in out.items()}, "speed_up": up,
                "identical_layers": same, "loadavg_at_end": os.getloadavg()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
