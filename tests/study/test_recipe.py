"""Always a recipe: the search over stage 1's acceptable layers and the what-to-print table (no DEM run)."""

import pytest

from pbfwindow.materials import load_material
from pbfwindow.spreading.window import SpreadingWindow, WindowCriteria
from pbfwindow.study.recipe import candidate_layers, plain_reason, printable
from pbfwindow.study.report import write_report
from pbfwindow.study.study import StudyCase, sintering_stage


def _point(u, t, pf, ok=True):
    return {"speed_m_s": u, "layer_thickness_mm": t, "packing_fraction_mean": pf,
            "density_mean_g_cm3_mean": 1.3 * pf, "density_min_g_cm3": 1.3 * pf / 1.04,
            "density_sd_g_cm3_mean": 0.01, "density_sd_max_g_cm3": 0.02,
            "surface_sq_um_mean": 10.0, "surface_sq_max_um": 1e3 * t / 4, "acceptable": ok}


def _window(optimal, acceptable, pf=0.42):
    pts = [_point(u, t, pf) for u, t in acceptable]
    return SpreadingWindow(material="peek", criteria=WindowCriteria(), acceptable=[list(a) for a in acceptable],
                           optimal_thickness_mm=optimal[1], speed_m_s=optimal[0], packing_fraction=pf,
                           density_mean_g_cm3=1.3 * pf, points=pts)


def test_candidates_thinner_first_then_thicker():
    w = _window((0.2, 0.14), [(0.2, 0.14), (0.2, 0.16), (0.1, 0.12), (0.1, 0.10), (0.3, 0.14), (0.1, 0.14)])
    got = [(c.speed_m_s, c.layer_thickness_mm) for c in candidate_layers(w, 0.13)]
    assert got == [(0.2, 0.14), (0.1, 0.12), (0.1, 0.10), (0.3, 0.14), (0.1, 0.14), (0.2, 0.16)]
    first = candidate_layers(w, 0.13)[0]
    assert "smallest acceptable" in first.source and first.packing_fraction == pytest.approx(0.42)
    assert "by 4 %" in first.margin          # density 4 % above its minimum: the tightest criterion
    # a layer rejected by 2.5 % on roughness comes last, flagged; one rejected by 30 % not at all
    near = _point(0.2, 0.13, 0.41, ok=False) | {"surface_sq_um_mean": 33.3, "surface_sq_max_um": 32.5}
    far = _point(0.2, 0.12, 0.41, ok=False) | {"surface_sq_um_mean": 40.0, "surface_sq_max_um": 30.0}
    w2 = w.model_copy(update={"points": w.points + [near, far]})
    last = candidate_layers(w2, 0.13)[-1]
    assert (last.speed_m_s, last.layer_thickness_mm) == (0.2, 0.13) and "last resort" in last.source
    assert "2.5 % beyond" in last.margin and len(candidate_layers(w2, 0.13)) == 7
    none = SpreadingWindow(material="peek", criteria=WindowCriteria(), reason="too rough")
    (fb,) = candidate_layers(none, 0.13)
    assert fb.layer_thickness_mm == 0.13 and "too rough" in fb.source


def test_plain_reasons():
    s2 = {"window": {"contour": {"power_W": 20.0}, "ssr_C": [383.5, 588.07],
                     "interior": {"feasible": False, "energy_density_J_mm2": 0.0268, "peak_temperature_C": 640.0}}}
    assert not printable(s2)
    text = plain_reason(s2, 0.14)
    assert "0.210 mm deep" in text and "640 °C" in text and "above the decomposition onset" in text
    assert "is invalid" not in plain_reason({"error": "sintering window = empty is invalid: the depth band"}, 0.2)


@pytest.mark.slow
def test_search_finds_a_thinner_layer(tmp_path):
    """A 0.25 mm layer has no window (melting it through already needs T_max above the
    decomposition onset); the thinner acceptable 0.10 mm layer has one with both points: it becomes
    the recipe, with the reason."""
    case = StudyCase.build({"sintering": {"mesh": "0.06,0.06,0.04", "porosity": "both"}})
    win = _window((0.2, 0.25), [(0.2, 0.25), (0.2, 0.30), (0.1, 0.10)])
    notes = []
    out = sintering_stage(case, load_material("peek"), win, [], tmp_path, False, notes)
    assert out["handoff"]["effective_porosity"] == pytest.approx(1 - 0.42)
    assert out["sintering"]["measured"]["same_as"] == "relative"   # rho_ref = tap density
    rec = out["recipe"]
    assert rec["found"], rec["reason"]
    assert rec["layer"]["layer_thickness_mm"] == pytest.approx(0.10)
    assert "no sintering window at t = 0.25 mm" in rec["reason"] and "swept range" not in rec["reason"]
    assert [t["layer_thickness_mm"] for t in rec["tried"]] == [0.25, 0.10]
    items = [line["item"] for line in rec["lines"]]
    assert items[:2] == ["layer thickness t", "roller speed"] and "interior hatch h" in items
    for line in rec["lines"]:
        assert "e-" not in line["value"] and len(line["value"]) <= 8      # meaningful digits, no raw floats
    sp = out["speed_dependence"]          # the recipe's window at the machine's extreme speeds
    assert {r["edge"] for r in sp["rows"]} == {"lower edge", "upper edge", "interior"}
    assert sp["rows"][0]["speed_slow_mm_s"] == pytest.approx(500.0)
    if sp["exceeds_fit_residual"]:     # the recipe then also gives the (v, P) points from the tracks
        assert any("(tracks)" in line["item"] for line in rec["lines"])
    study = {"software": "pbfwindow test", "wall_s": 1.0, "material": "peek", "case": case.model_dump(),
             "notes": notes, "spreading": {"window": win.model_dump(), "rows": [], "files": {}}, **out}
    html = (tmp_path / "r.html").write_text("") or write_report(study, tmp_path / "r.html").read_text()
    assert html.index("What to print") < html.index("Stage 1: spreading")
    assert "is invalid" not in html and "P and v apart at equal E_P" in html
