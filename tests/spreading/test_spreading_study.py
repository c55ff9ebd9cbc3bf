"""The spreading study: design points, seeds, resume after a kill, Dask workers."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.spreading.study import design_points, run_spreading_study

def test_design_points_follow_method():
    assert design_points("speed") == [(u, 0.12) for u in (0.1, 0.2, 0.3, 0.4, 0.5)]
    assert design_points("thickness") == [(0.2, t) for t in (0.10, 0.11, 0.12, 0.13, 0.14, 0.15)]
    assert len(design_points("grid")) == 30
    assert len(design_points("both")) == 10   # (0.2, 0.12) is shared
    with pytest.raises(InputError, match="speed_m_s"):
        design_points("speed", speeds_m_s=[-0.1])
    with pytest.raises(InputError, match="--design"):
        design_points("diagonal")


def test_study_rows_window_and_resume(tmp_path, coarse_material, tiny_case, loose_criteria):
    kw = dict(design="thickness", seeds=2, speeds_m_s=[0.4], thicknesses_mm=[0.15, 0.2], case=tiny_case,
              criteria=loose_criteria, out_dir=tmp_path, scheduler=None, progress=False,
              bulk_density_kg_m3=450.0)
    res = run_spreading_study(coarse_material, **kw)
    assert len(res.rows) == 4 and not res.failed
    rows = list(csv.DictReader(open(tmp_path / "spreading.csv")))
    assert list(rows[0]) == ["material", "speed_m_s", "layer_thickness_mm", "seed", "density_mean_g_cm3",
                             "density_sd_g_cm3", "packing_fraction", "surface_sq_um", "bare_fraction",
                             "bare_patch_fraction", "particles", "wall_s", "time_step_s", "relative_density"]
    # every layer row: its density relative to rho_bulk,DEM (given here: 0.45 g/cm3)
    for r in rows:
        assert float(r["relative_density"]) == pytest.approx(float(r["density_mean_g_cm3"]) / 0.45, rel=1e-4)
    assert res.window.criteria.bulk_density_g_cm3 == pytest.approx(0.45)
    # the trends and the bootstrap of the optimal thickness come with the study
    names = {t["name"] for t in res.trends["trends"]}
    assert {"density_vs_thickness", "density_vs_speed", "sd_vs_speed"} <= names
    assert sum(res.trends["optimal"][0]["shares"].values()) == pytest.approx(1.0)
    assert (tmp_path / "spreading_trends.png").is_file() and (tmp_path / "trends.json").is_file()
    assert {r["seed"] for r in rows} == {"0", "1"}
    # different seeds give different layers, the same seed the same one
    by = {(r["layer_thickness_mm"], r["seed"]): float(r["density_mean_g_cm3"]) for r in rows}
    assert by[("0.15", "0")] != by[("0.15", "1")]
    w = json.loads((tmp_path / "spreading_window.json").read_text())
    assert w["optimal_thickness_mm"] == pytest.approx(0.15) and w["speed_m_s"] == pytest.approx(0.4)
    assert w["criteria"]["max_bare_fraction"] == 1.0
    assert (tmp_path / "spreading_density_vs_thickness.png").is_file()
    from pbfwindow.spreading.study import current_row
    stale = dict(res.rows[0], analysis_version=1, density_mean_g_cm3=0.0)
    stale.pop("time_step_s")
    fresh = current_row(stale)      # an older analysis is redone from layer.npz, DEM is not
    assert fresh["density_mean_g_cm3"] == res.rows[0]["density_mean_g_cm3"]
    assert fresh["time_step_s"] == res.rows[0]["time_step_s"]
    again = run_spreading_study(coarse_material, **kw)
    assert again.reused == 4
    assert [r["density_mean_g_cm3"] for r in again.rows] == [r["density_mean_g_cm3"] for r in res.rows]
    # the packing along x of every run, 10 slices each, to see the run-in
    prof = list(csv.DictReader(open(tmp_path / "spreading_profile_x.csv")))
    assert len(prof) == 4 * 10 and (tmp_path / "spreading_profile_x.png").is_file()
    # another region re-measures the stored layers: no DEM rerun, and each row is the
    # analysis of its layer on that region
    from pbfwindow.particles import ParticleState
    from pbfwindow.spreading.layer import analyze_layer
    region = {"run_in_m": 0.5e-3, "margin_fraction": 0.1}
    moved = run_spreading_study(coarse_material, **dict(kw, layer_region=region, overwrite=True))
    assert moved.reused == 4
    for r in moved.rows:
        q = analyze_layer(ParticleState.load(os.path.join(r["run_dir"], "layer.npz")), coarse_material,
                          margin_fraction=0.1, run_in_m=0.5e-3)
        assert r["density_mean_g_cm3"] == pytest.approx(q.density_mean_kg_m3 / 1000, rel=1e-12)
        assert r["region_run_in_m"] == 0.5e-3 and q.region_x_m[0] >= 0.5e-3
    # the packing in depth over the measured region: 10 slices per run from the base to the
    # roller gap, averaging to the row's packing (the slices tile the measured slab)
    depth = list(csv.DictReader(open(tmp_path / "spreading_profile_z.csv")))
    assert len(depth) == 4 * 10 and (tmp_path / "spreading_profile_z.png").is_file()
    for r in moved.rows:
        mine = [d for d in depth if float(d["seed"]) == r["seed"] and float(d["speed_m_s"]) == r["speed_m_s"]
                and float(d["layer_thickness_mm"]) == r["layer_thickness_mm"]]
        assert float(mine[0]["z_min_um"]) == 0.0
        assert float(mine[-1]["z_max_um"]) == pytest.approx(r["layer_thickness_mm"] * 1e3, rel=1e-9)
        assert np.mean([float(d["packing_fraction"]) for d in mine]) == pytest.approx(r["packing_fraction"],
                                                                                      rel=1e-5)   # CSV: 6 digits
    with pytest.raises(InputError, match="run_in_m"):
        run_spreading_study(coarse_material, **dict(kw, layer_region={"run_in_m": -1.0}, overwrite=True))


def test_no_acceptable_point_is_reported(tmp_path, coarse_material, tiny_case):
    res = run_spreading_study(coarse_material, design="thickness", seeds=1, speeds_m_s=[0.4],
                              thicknesses_mm=[0.15], case=tiny_case, out_dir=tmp_path, scheduler=None,
                              criteria={"max_bare_fraction": 0.0, "sq_max_fraction_of_d50": 0.01},
                              progress=False, bulk_density_kg_m3=None)
    assert res.window.optimal_thickness_mm is None
    assert "fails" in res.window.reason


def test_killed_study_resumes(tmp_path, coarse_material, tiny_case):
    """SIGKILL the CLI once the first point is stored; the rerun redoes only the rest."""
    case = tmp_path / "case.toml"
    case.write_text("".join(f"{k} = {v}\n" for k, v in tiny_case.items()))
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "pbfwindow.cli", "spreading-study", "--material", coarse_material,
            "--design", "thickness", "--speeds-m-s", "0.4", "--thicknesses-mm", "0.15", "0.2", "0.25", "--seeds", "1",
            "--case", str(case), "--scheduler", "none", "--out", str(out), "--quiet", "--bulk-density", "off"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if (out / "points").exists() and list((out / "points").glob("*.json")):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the study ended before it could be killed: nothing to resume"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    stored = {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.json")}
    # killed with points still to run (else this would not test resume)
    assert 1 <= len(stored) < 3, stored
    assert not (out / "spreading_window.json").exists()
    rerun = subprocess.run(argv, check=True, timeout=600, capture_output=True, text=True)
    # the rerun takes the stored points as they are and runs only the rest
    assert f"({len(stored)} reused, 0 failed)" in rerun.stdout, rerun.stdout
    after = {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.json")}
    assert len(after) == 3 and all(after[name] == mtime for name, mtime in stored.items())
    assert len(list(csv.DictReader(open(out / "spreading.csv")))) == 3


@pytest.mark.slow
def test_two_dask_workers(tmp_path, coarse_material, tiny_case, loose_criteria):
    res = run_spreading_study(coarse_material, design="thickness", seeds=1, speeds_m_s=[0.4],
                              thicknesses_mm=[0.15, 0.2], case=tiny_case, criteria=loose_criteria, out_dir=tmp_path,
                              scheduler="local", workers=2, progress=False, bulk_density_kg_m3=None)
    assert len(res.rows) == 2 and not res.failed
    local = run_spreading_study(coarse_material, design="thickness", seeds=1, speeds_m_s=[0.4],
                                thicknesses_mm=[0.15, 0.2], case=tiny_case, criteria=loose_criteria,
                                out_dir=tmp_path / "inproc", scheduler=None, progress=False, bulk_density_kg_m3=None)
    # the same inputs give the same layers whether run on Dask workers or in process
    assert [r["density_mean_g_cm3"] for r in res.rows] == pytest.approx(
        [r["density_mean_g_cm3"] for r in local.rows], rel=1e-9)


def test_blow_up_is_retried_at_half_the_step_then_reported(tmp_path, monkeypatch, coarse_material, tiny_case):
    from pbfwindow.spreading import dem as dem_pkg
    from pbfwindow.spreading.dem.engine import BlowUpError
    from pbfwindow.spreading.study import spread_and_analyze
    from pbfwindow.sweep import PointFailed
    real = dem_pkg.spread
    safeties = []

    def flaky(case, run_dir, **kw):
        safeties.append(case.time_step_safety)
        kw["progress"](3, 10)                     # the engine reports its steps to the study's file
        assert (tmp_path / "run.progress.json").is_file()
        if len(safeties) == 1:
            raise BlowUpError("time_step_s", 1.6e-8, "overlap 0.5 R")
        return real(case, run_dir, **kw)

    monkeypatch.setattr(dem_pkg, "spread", flaky)
    case = dict(tiny_case, material=coarse_material, speed_m_s=0.4, layer_thickness_m=0.2e-3, seed=0)
    row = spread_and_analyze({"case": case, "run_dir": str(tmp_path / "run"), "threads": 1})
    assert safeties == [0.3, 0.15]
    assert row["retries"] == 1 and row["run_dir"].endswith("run_dt2")
    assert not (tmp_path / "run.progress.json").exists()       # the run has ended: no bar for it
    assert row["density_mean_g_cm3"] > 0

    def always(case, run_dir, **kw):
        raise BlowUpError("time_step_s", 1.6e-8, "speed 1e3 m/s")

    monkeypatch.setattr(dem_pkg, "spread", always)
    with pytest.raises(PointFailed) as err:
        spread_and_analyze({"case": case, "run_dir": str(tmp_path / "run2"), "threads": 1})
    # what happened at each step tried, in words
    assert str(err.value) == ("blew up at every time step tried: at 0.3 x the Rayleigh step, speed 1e3 m/s; "
                              "at 0.15 x the Rayleigh step, speed 1e3 m/s; at 0.075 x the Rayleigh step, speed 1e3 m/s")


class _TrippingEngine:
    """A spreading engine whose runs blow up with the roller at the given axis positions, one per
    attempt (m), and record the time step safety of each."""

    def __init__(self, roller_x_m):
        self.roller_x_m, self.safeties = list(roller_x_m), []

    def run(self, case, out_dir, **kw):
        from pbfwindow.spreading.dem.engine import BlowUpError
        self.safeties.append(case.time_step_safety)
        x = self.roller_x_m[len(self.safeties) - 1]
        raise BlowUpError("time_step_s", 1e-8, f"overlap 0.50 at x = {x}", roller_x_m=x, time_s=2e-3,
                          diameter_m=143e-6)


@pytest.mark.parametrize("second_x_m, attempts", [(0.5878e-3 + 100e-6, 2), (0.5878e-3 + 200e-6, 3)])
def test_a_blow_up_repeated_at_the_same_roller_position_is_a_jam(tmp_path, second_x_m, attempts):
    """Half the step tripping within a sphere diameter (143 um) of where the full step tripped:
    a jam, which a finer step repeats, so the ladder stops and says so; farther away it goes on."""
    from pbfwindow.spreading.study import spread_retrying
    from pbfwindow.sweep import PointFailed
    eng = _TrippingEngine([0.5878e-3, second_x_m, 0.5878e-3])
    case = dict(material="peek", speed_m_s=0.4, layer_thickness_m=0.1e-3, seed=0)
    with pytest.raises(PointFailed) as ei:
        spread_retrying(case, tmp_path / "run", eng)
    assert eng.safeties == [0.2, 0.1, 0.05][:attempts]
    assert ("jammed" in str(ei.value)) == (attempts == 2)
    assert "x = 0.6878 mm" in str(ei.value) if attempts == 2 else "at 0.05 x the Rayleigh step" in str(ei.value)


def test_blow_up_says_where_it_happened_across_processes():
    import pickle
    from pbfwindow.spreading.dem.engine import BlowUpError
    e = pickle.loads(pickle.dumps(BlowUpError("time_step_s", 1e-8, "overlap", roller_x_m=1e-3, time_s=2e-3,
                                              diameter_m=1e-4)))
    assert isinstance(e, BlowUpError) and (e.roller_x_m, e.time_s, e.diameter_m) == (1e-3, 2e-3, 1e-4)
    assert str(e).startswith("time_step_s = 1e-08 is invalid: overlap")


def test_study_tasks_fill_in_the_study_bed_dose_and_blend_coarse_graining(tmp_path):
    from pbfwindow.spreading.study import (DEFAULT_DOSE_FACTOR, STUDY_BED, STUDY_FIBRE_COARSE_GRAIN,
                                           STUDY_SHEAR_MODULUS_PA, study_tasks)
    peek = study_tasks("peek", [(0.2, 0.12)], 2, None, tmp_path)
    assert len(peek) == 2 and [t["case"]["seed"] for t in peek] == [0, 1]
    c = peek[0]["case"]
    assert c["dose_factor"] == DEFAULT_DOSE_FACTOR and "fibre_coarse_grain" not in c
    assert c["shear_modulus_Pa"] == STUDY_SHEAR_MODULUS_PA < 1e8     # PEEK's [dem] has 1e8
    soft = study_tasks("peek", [(0.2, 0.12)], 1, {"shear_modulus_Pa": 1e7}, tmp_path)[0]["case"]
    assert soft["shear_modulus_Pa"] == 1e7                           # the user's modulus wins
    assert all(c[k] == v for k, v in STUDY_BED.items())
    # the steady pile is built-in only: on LAMMPS the study spreads one heap, unless told
    lmp = study_tasks("peek", [(0.2, 0.12)], 1, None, tmp_path, engine="lammps")[0]["case"]
    assert "steady_pile_m" not in lmp and lmp["bed_length_m"] == STUDY_BED["bed_length_m"]
    cf = study_tasks("peek-cf30", [(0.2, 0.12)], 1, {"bed_width_m": 0.4e-3, "particles": 500}, tmp_path)[0]["case"]
    assert cf["fibre_coarse_grain"] == STUDY_FIBRE_COARSE_GRAIN and cf["bed_width_m"] == 0.4e-3
    assert "dose_factor" not in cf and cf["particles"] == 500      # the user's pile wins
    with pytest.raises(InputError, match="layer_thickness"):
        study_tasks("peek", [(0.2, 3.0)], 1, None, tmp_path)       # validated before any run


def test_a_failed_run_is_said_when_it_fails_and_at_the_end(tmp_path, monkeypatch, capsys, coarse_material,
                                                            tiny_case):
    """A run that blows up at every step is named on the console when it fails, in the end
    summary and in spreading_failed.csv, and its point is undecided, not rejected."""
    from pbfwindow.cli.main import main
    from pbfwindow.spreading import dem as dem_pkg
    from pbfwindow.spreading.dem.engine import BlowUpError
    real = dem_pkg.spread

    def jam_at_thin(case, run_dir, **kw):
        if case.layer_thickness_m < 0.16e-3:
            raise BlowUpError("time_step_s", 1e-8, "the run became unstable at t = 0.002 s: overlap 0.50")
        return real(case, run_dir, **kw)

    monkeypatch.setattr(dem_pkg, "spread", jam_at_thin)
    case = tmp_path / "case.toml"
    case.write_text("".join(f"{k} = {v!r}\n" for k, v in tiny_case.items()))
    out = tmp_path / "sp"
    assert main(["spreading-study", "--material", coarse_material, "--design", "thickness", "--seeds", "1",
                 "--speeds-m-s", "0.4", "--thicknesses-mm", "0.15", "0.2", "--case", str(case),
                 "--scheduler", "none", "--bulk-density", "off", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    said = ("FAILED u 0.4 m/s, t 0.15 mm, seed 0: blew up at every time step tried: at 0.3 x the Rayleigh step, "
            "the run became unstable at t = 0.002 s: overlap 0.50")
    assert said in cap.err                                   # when it happened, among the progress bars
    assert "FAILED: 1 of 2 DEM runs" in cap.out and "u 0.4 m/s, t 0.15 mm, seed 0: blew up" in cap.out
    # --quiet: no bars and no live line, the end summary names it all the same (from the store: no DEM)
    assert main(["spreading-study", "--material", coarse_material, "--design", "thickness", "--seeds", "1",
                 "--speeds-m-s", "0.4", "--thicknesses-mm", "0.15", "0.2", "--case", str(case),
                 "--scheduler", "none", "--bulk-density", "off", "--out", str(out), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "FAILED u 0.4" not in cap.err and "FAILED: 1 of 2 DEM runs" in cap.out
    failed = list(csv.DictReader(open(out / "spreading_failed.csv")))
    assert [(r["layer_thickness_mm"], r["seed"]) for r in failed] == [("0.15", "0")]
    w = json.loads((out / "spreading_window.json").read_text())
    assert w["unrun_points"] == [[0.4, 0.15]] and w["failed_runs"] == 1
    assert "thinnest tested" not in cap.out
    # the window redone from the table alone knows them too (spreading_failed.csv beside it)
    assert main(["spreading-window", str(out / "spreading.csv"), "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "spreading_window.json").read_text())
    assert again["unrun_points"] == [[0.4, 0.15]] and "1 run(s) of these studies failed" in capsys.readouterr().out


@pytest.mark.parametrize("material", ["peek", "peek-cf30"])
def test_the_plan_counts_the_spheres_a_pile_is_made_of(material, tmp_path):
    """The plan's cost of a run rests on its pile's sphere count: the estimate from the dose
    matches the spheres make_powder draws (PEEK spheres; the blend's fibre chains too)."""
    import numpy as np

    from pbfwindow.spreading.dem import SpreadCase
    from pbfwindow.spreading.dem.params import load_dem
    from pbfwindow.spreading.dem.cost import pile_spheres      # the one pile count (spread's estimate too)
    from pbfwindow.spreading.dem.powder import make_powder, species_psds
    from pbfwindow.spreading.study import study_tasks
    task = study_tasks(material, [(0.4, 0.12)], 1, None, tmp_path)[0]
    c = SpreadCase.build(**task["case"])
    d = load_dem(c.material, c.shear_modulus_Pa)
    drawn = sum(len(r) for _, r, _, _ in make_powder(c, d, np.random.default_rng(0)))
    assert pile_spheres(c, d, species_psds(c, d))[0] == pytest.approx(drawn, rel=0.1)


def test_the_plan_says_the_runs_the_store_holds_and_the_time(tmp_path):
    from pbfwindow.spreading.study import run_cost_s, study_plan, study_tasks
    from pbfwindow.sweep import point_key
    tasks = study_tasks("peek", [(0.4, 0.10), (0.4, 0.12)], 2, None, tmp_path)
    (tmp_path / "points").mkdir()
    (tmp_path / "points" / f"{point_key(tasks[0], str(tmp_path.resolve()))}.json").write_text("{}")
    text = study_plan(tasks, tmp_path, scheduler="local", workers=2)
    assert text.startswith("plan: 4 DEM runs (2 points x 2 seeds), 1 already in the store: about ")
    costs = sorted(run_cost_s(t["case"]) for t in tasks[1:])
    assert costs[0] < costs[-1]                                    # the thicker layer holds more powder
    # three runs on two workers, the longest first: the wall time is the two smaller on one worker
    minutes = float(text.split("~")[1].split(" min")[0])
    assert minutes == pytest.approx(max(costs[-1], costs[0] + costs[1]) / 60, abs=0.06)


def test_running_runs_show_their_progress(tmp_path, capsys):
    """Each running DEM run writes its steps to a file; the console shows one bar per file and
    drops the bar when the run ends (the file goes)."""
    from pbfwindow.spreading.study import ProgressFile, RunProgress
    ProgressFile(tmp_path / "a.progress.json", "u 0.4 m/s, t 0.10 mm, seed 0", 0)(500, 1000)
    ProgressFile(tmp_path / "b.progress.json", "u 0.4 m/s, t 0.12 mm, seed 0", 1)(10, 2000)
    watch = RunProgress(tmp_path, enabled=False)      # no thread: update() by hand
    watch.update()
    bars = {b.desc: (b.n, b.total) for b in watch.bars.values()}
    assert bars == {"u 0.4 m/s, t 0.10 mm, seed 0": (500, 1000),
                    "u 0.4 m/s, t 0.12 mm, seed 0, retry 1 at 1/2 step": (10, 2000)}
    (tmp_path / "a.progress.json").unlink()
    watch.update()
    assert [b.desc for b in watch.bars.values()] == ["u 0.4 m/s, t 0.12 mm, seed 0, retry 1 at 1/2 step"]
    watch.__exit__(None, None, None)
    assert not watch.bars or all(b.disable for b in watch.bars.values())
