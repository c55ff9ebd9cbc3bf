"""The layer-index study: passes spread onto each other, measured per layer index over seeds."""

import csv
import json
import math

import numpy as np
import pytest

from pbfwindow.cli.main import main
from pbfwindow.errors import InputError
from pbfwindow.particles import ParticleState
from pbfwindow.spreading.layer import analyze_layer
from pbfwindow.spreading.layer_index import COLUMNS, layer_levels, packing_drift, run_layer_index_study
from pbfwindow.spreading.study import STUDY_LAYER_REGION


def _rows(packing):
    """Synthetic rows: packing[seed][k - 1] at layer index k, other metrics constant."""
    base = {m: 0.0 for m in ("density_mean_g_cm3", "density_sd_g_cm3", "surface_sq_um", "bare_fraction",
                             "bare_patch_fraction")}
    return [dict(base, seed=s, layer_index=k + 1, packing_fraction=v)
            for s, vals in enumerate(packing) for k, v in enumerate(vals)]


def test_packing_drift_recovers_a_known_slope_and_a_flat_index():
    # 0.40 + 0.01 k with a seed offset of +-0.002: slope 0.01 exactly, resolved
    rows = _rows([[0.40 + 0.01 * k + d for k in range(1, 6)] for d in (-0.002, 0.0, 0.002)])
    drift, offset = packing_drift(rows)
    assert drift.slope == pytest.approx(0.01, rel=1e-9) and drift.resolved
    assert drift.ci95_low < 0.01 < drift.ci95_high
    assert offset.slope == pytest.approx(0.04, rel=1e-9) and offset.resolved
    # no trend, noise of either sign at every index: not resolved
    flat = _rows([[0.41, 0.39, 0.41, 0.39], [0.39, 0.41, 0.39, 0.41]])
    d2, o2 = packing_drift(flat)
    assert d2.slope == pytest.approx(0.0, abs=1e-12) and not d2.resolved and not o2.resolved
    lv = layer_levels(flat)
    assert [x.layer_index for x in lv] == [1, 2, 3, 4] and lv[0].mean["packing_fraction"] == pytest.approx(0.40)
    # two seeds 0.41, 0.39: s = 0.01414, t_{0.975, 1} = 12.706
    assert lv[0].ci95["packing_fraction"] == pytest.approx(12.7062 * 0.02 / math.sqrt(2) / math.sqrt(2), rel=1e-4)


def test_layer_index_study_measures_every_pass_and_resumes(tmp_path, coarse_material, tiny_case, capsys):
    case = dict(tiny_case, steady_pile_m=0.4e-3)           # the steady pile, pass after pass
    out = tmp_path / "li"
    argv = ["layer-index", "--material", coarse_material, "--speed-m-s", "0.4", "--thickness-mm", "0.2",
            "--layers", "2", "--seeds", "2", "--scheduler", "none", "--out", str(out), "--quiet"]
    case_toml = tmp_path / "case.toml"
    case_toml.write_text("".join(f"{k} = {v!r}\n" for k, v in case.items()))
    assert main(argv + ["--case", str(case_toml)]) == 0
    printed = capsys.readouterr().out
    assert "the layer index is" in printed and "layer_index.png" in printed
    rows = list(csv.DictReader(open(out / "layer_index.csv")))
    assert list(rows[0]) == COLUMNS and len(rows) == 4
    assert sorted((int(r["seed"]), int(r["layer_index"])) for r in rows) == [(0, 1), (0, 2), (1, 1), (1, 2)]
    # every row is the analysis of its pass's own top layer on the study's region
    for r in rows:
        run = next(p for p in (out / "runs").iterdir() if p.name.endswith(f"_s{r['seed']}"))
        st = ParticleState.load(run / f"layers/layer_{int(r['layer_index']):02d}/layer.npz")
        q = analyze_layer(st, coarse_material, margin_fraction=STUDY_LAYER_REGION.margin_fraction,
                          run_in_m=STUDY_LAYER_REGION.run_in_m)
        assert float(r["packing_fraction"]) == pytest.approx(q.packing_fraction, rel=1e-5)
        assert int(st.meta["layer_index"]) == int(r["layer_index"])      # meta is stored as text
        assert float(r["moving_sphere_steps"]) > 0
    study = json.loads((out / "layer_index.json").read_text())
    pk = [[float(r["packing_fraction"]) for r in rows if int(r["layer_index"]) == k] for k in (1, 2)]
    assert study["levels"][1]["mean"]["packing_fraction"] == pytest.approx(np.mean(pk[1]), rel=1e-5)
    assert study["packing_last_minus_first"]["slope"] == pytest.approx(np.mean(pk[1]) - np.mean(pk[0]), rel=1e-4)
    assert (out / "layer_index.png").read_bytes()[:4] == b"\x89PNG"
    # the same study again: every run is taken from the store, no pass is spread again
    stamp = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/layers/*/layer.npz")}
    again = run_layer_index_study(coarse_material, speed_m_s=0.4, layer_thickness_mm=0.2, layers=2, seeds=2,
                                  case=case, out_dir=out, scheduler=None, progress=False)
    assert again.levels == [type(again.levels[0]).model_validate(x) for x in study["levels"]]
    assert {p: p.stat().st_mtime_ns for p in out.glob("runs/*/layers/*/layer.npz")} == stamp


@pytest.mark.parametrize("field, kw", [("layers", {"layers": 1}), ("layers", {"layers": True}),
                                       ("seeds", {"seeds": 1}), ("speed_m_s", {"speed_m_s": -1.0})])
def test_layer_index_study_refuses_bad_input_before_any_run(tmp_path, field, kw):
    with pytest.raises(InputError, match=field):
        run_layer_index_study("peek", out_dir=tmp_path / "x", scheduler=None, progress=False, **kw)
    assert not (tmp_path / "x").exists()


def test_layer_index_command_says_what_is_wrong(tmp_path, capsys):
    assert main(["layer-index", "--layers", "1", "--out", str(tmp_path / "y")]) == 2
    assert "--layers" in capsys.readouterr().err
