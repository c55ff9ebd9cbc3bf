"""Study-level spreading throughput: bed area x roller travel per core-second, against a baseline engine.

One study point (PEEK, study bed, t = 0.12 mm, u = 0.2 m/s, dose 1.5, seed 0, one
numba thread) is spread from factory to final settle by
  * the baseline: another checkout of pbfwindow (default: commit 0253912, the engine
    before freezing), run in a subprocess with its own `src` on PYTHONPATH;
  * this checkout with freezing off (`freeze_lag_m = None`: the same work as before,
    the kernel's speed alone);
  * this checkout with its defaults (freezing on), and with any `--shear-modulus-pa`.
Each prints its wall time and the layer's metrics; the table gives the throughput
mm^2 x mm / core-s and the ratio to the baseline, in the same run.

    git worktree add /tmp/pbf_base 0253912
    python benchmarks/bench_spread_throughput.py --baseline-src /tmp/pbf_base/src [--bed 1.2,0.3]

Writes benchmarks/results/spread_throughput.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, sys, time
try:
    from pbfwindow.spreading.dem import SpreadCase, spread
    from pbfwindow.spreading.study import layer_metrics
except ImportError:                           # the layout before the stage packages
    from pbfwindow.dem import SpreadCase, spread
    from pbfwindow.spreading_study import layer_metrics
case = SpreadCase.build(**json.loads(sys.argv[1]))
t0 = time.perf_counter()
res = spread(case, sys.argv[2], progress=False)
wall = time.perf_counter() - t0
print(json.dumps(dict(wall_s=wall, steps=res.summary["steps"], **layer_metrics(res.layer, case.material))))
"""


def _run(src: str, case: dict, out: str) -> dict:
    env = dict(os.environ, PYTHONPATH=src, NUMBA_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", CHILD, json.dumps(case), out], env=env,
                       capture_output=True, text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-src", required=True, help="src folder of the baseline checkout")
    ap.add_argument("--bed", default="1.2,0.3", help="bed length,width in mm")
    ap.add_argument("--shear-modulus-pa", type=float, default=None)
    a = ap.parse_args(argv)
    L, W = (float(x) * 1e-3 for x in a.bed.split(","))
    case = dict(material="peek", bed_length_m=L, bed_width_m=W, layer_thickness_m=0.12e-3,
                speed_m_s=0.2, dose_factor=1.5, seed=0, settle_time_s=0.5e-3,
                final_settle_time_s=0.1e-3, snapshots=0)
    here = str(Path(__file__).resolve().parents[1] / "src")
    runs = [("baseline", a.baseline_src, case), ("no freezing", here, dict(case, freeze_lag_m=None)),
            ("defaults", here, case)]
    if a.shear_modulus_pa:
        runs.append((f"G = {a.shear_modulus_pa:.0e} Pa", here, dict(case, shear_modulus_Pa=a.shear_modulus_pa)))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (name, src, c) in enumerate(runs):
            r = _run(src, c, str(Path(tmp) / f"r{k}"))
            r["throughput_mm3_per_core_s"] = (L * W * L) * 1e9 / r["wall_s"]
            rows.append(dict(name=name, **r))
            print(f"{name}: {r['wall_s']:.0f} s", flush=True)
    base = rows[0]["throughput_mm3_per_core_s"]
    print(f"\nbed {a.bed} mm, travel {L * 1e3:g} mm, 1 thread each\n")
    print("| run | wall (s) | mm^2 x mm / core-s | ratio | density (g/cm3) | SD of 9 | Sq (um) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['name']} | {r['wall_s']:.0f} | {r['throughput_mm3_per_core_s']:.2e} | "
              f"{r['throughput_mm3_per_core_s'] / base:.2f} | {r['density_mean_g_cm3']:.3f} | "
              f"{r['density_sd_g_cm3']:.3f} | {r['surface_sq_um']:.1f} |")
    out = Path(__file__).parent / "results" / "spread_throughput.json"
    out.write_text(json.dumps({"bed_mm": a.bed, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
