"""The whole method in one command: spreading -> optimal layer -> sintering -> report."""

import json

import pytest

from pbfwindow.cli.main import main
from pbfwindow.errors import InputError
from pbfwindow.sintering.track import SweepPoint
from pbfwindow.study.study import StudyCase, run_study


def _case(coarse_material, tiny_case, criteria, **sinter):
    return StudyCase.build({
        "material": coarse_material,
        "spreading": {"design": "thickness", "seeds": 1, "speeds_m_s": [0.4], "thicknesses_mm": [0.15, 0.2],
                      "case": tiny_case, "criteria": criteria, "bulk_density_kg_m3": 450.0},
        "sintering": {"mesh": "0.05,0.05,0.05", "porosity": "all", **sinter},
    })


def test_study_end_to_end(tmp_path, coarse_material, tiny_case, loose_criteria):
    study = run_study(_case(coarse_material, tiny_case, loose_criteria, reference="tap"), tmp_path, scheduler=None,
                      progress=False)
    assert study["layer_thickness_mm"] == pytest.approx(0.15)
    pf = study["packing_fraction"]
    assert 0 < pf < 1
    assert study["sintering"]["measured"]["porosity"] == pytest.approx(1 - pf)
    assert study["sintering"]["tap"]["porosity"] == pytest.approx(0.68, abs=0.01)
    saved = json.loads((tmp_path / "study.json").read_text())
    assert saved["layer_thickness_mm"] == study["layer_thickness_mm"]
    html = (tmp_path / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 3 and "Every input" in html and "pbfwindow" in html
    # the trends with their intervals, the bootstrap shares and the relative densities are reported
    assert "Trends (METHOD 2.3)" in html and "bootstrap" in html and "density / ρ_bulk,DEM" in html
    assert saved["spreading"]["trends"]["trends"] and saved["spreading"]["rows"][0]["relative_density"] > 0
    # both beds have a window at the optimal thickness; nothing went wrong, and the one note says
    # that 0.15 mm, the thinnest layer tested, leaves the window open below
    assert len(study["notes"]) == 1 and "thinnest tested" in study["notes"][0]
    assert saved["spreading"]["window"]["open_at_thin_end"]
    windows = {}
    for name in ("measured", "tap"):
        s2 = study["sintering"][name]
        assert "error" not in s2 and s2["window"]["layer_thickness_mm"] == pytest.approx(0.15)
        windows[name] = s2["window"]["bounds"]
    # the spread layer is looser than the tapped powder (porosity 0.73 vs 0.68): it conducts
    # less, so its window lies at lower E_P
    assert study["sintering"]["measured"]["porosity"] > study["sintering"]["tap"]["porosity"]
    assert windows["measured"]["energy_density_min_J_mm2"] < windows["tap"]["energy_density_min_J_mm2"]
    assert windows["measured"]["energy_density_max_J_mm2"] < windows["tap"]["energy_density_max_J_mm2"]
    # reference = "tap": the hand-off is on absolute terms, against the measured tap density, the
    # basis of the optics' phi_ref, so the relative porosity is the layer's own 1 - rho_layer / rho_solid
    ho = study["handoff"]
    assert ho["reference_density_kg_m3"] == pytest.approx(415.7) and "tap density" in ho["reference_density_source"]
    assert study["sintering"]["relative"]["porosity"] == pytest.approx(1 - pf, abs=2e-3)


def test_study_hand_off_against_the_dem_cup_is_an_option(tmp_path, coarse_material, tiny_case, loose_criteria):
    """[sintering] reference = "dem_cup": the layer relative to stage 1's rho_bulk,DEM (450 kg/m3 here)."""
    study = run_study(_case(coarse_material, tiny_case, loose_criteria, reference="dem_cup", porosity="relative"),
                      tmp_path, scheduler=None, progress=False)
    ho, pf = study["handoff"], study["packing_fraction"]
    assert ho["reference_density_kg_m3"] == pytest.approx(450.0) and "rho_bulk,DEM" in ho["reference_density_source"]
    assert study["sintering"]["relative"]["porosity"] == pytest.approx(1 - pf * 1300.0 / 450.0 * (1 - 0.68), abs=2e-3)


def test_reference_density_of_the_hand_off(fake_bulk_density):
    """rho_ref: the case's value; else with reference = "tap" the tap density; with "dem_cup" stage
    1's rho_bulk,DEM (simulated or given), else the tap density; "auto" (default) is "tap" for a
    calibrated powder and "dem_cup" for the published one."""
    from pbfwindow.study.study import reference_density
    bulk = fake_bulk_density("peek", 0)
    assert reference_density(StudyCase.build({"sintering": {"reference": "tap"}}), bulk, 1300.0) == (None, None)
    # default on the published powder: its own cup; on a calibrated one: the tap density
    assert reference_density(StudyCase.build({}), bulk, 1300.0)[0] == pytest.approx(bulk.density_kg_m3)
    calibrated = StudyCase.build({"spreading": {"powder_calibration": "powder_calibration.json"}})
    assert reference_density(calibrated, bulk, 1300.0) == (None, None)
    cup = {"sintering": {"reference": "dem_cup"}}
    simulated = StudyCase.build(cup)
    assert reference_density(simulated, bulk, 1300.0)[0] == pytest.approx(bulk.density_kg_m3)
    assert reference_density(simulated, None, 1300.0) == (None, None)          # no cup: the tap density
    given = StudyCase.build({"spreading": {"bulk_density_kg_m3": 701.0}, **cup})
    assert reference_density(given, None, 1300.0)[0] == pytest.approx(701.0)
    own = StudyCase.build({"spreading": {"bulk_density_kg_m3": 701.0},
                           "sintering": {"reference_density_kg_m3": 500.0, "reference_density_source": "mine"}})
    assert reference_density(own, bulk, 1300.0) == (500.0, "mine")


def test_a_blend_layer_as_packed_as_its_cup_is_handed_over_at_phi_ref(fake_bulk_density):
    """A blend's cup weighs its fibres at 1780 kg/m3, its layer goes to stage 2 as packing x
    PEEK's 1300: the two meet on the packing, so a layer at the cup's packing gets phi_ref."""
    from pbfwindow.coupling.handoff import hand_off
    from pbfwindow.materials import load_material
    from pbfwindow.study.study import reference_density
    mat = load_material("peek-cf30")
    packing = 0.54
    cup = fake_bulk_density("peek-cf30", 0).model_copy(update={"packing_fraction": packing,
                                                               "density_kg_m3": packing * 1420.0})
    rho_ref, source = reference_density(StudyCase.build({"sintering": {"reference": "dem_cup"}}), cup,
                                        mat.solid.density_kg_m3)
    assert rho_ref == pytest.approx(packing * 1300.0) and "packing" in source
    ho = hand_off(mat, packing * mat.solid.density_kg_m3, rho_ref, source)
    assert ho.effective_porosity == pytest.approx(ho.reference_porosity, abs=1e-12)
    # against the cup's own mass density that layer would have gone over looser (porosity +0.027)
    assert hand_off(mat, packing * 1300.0, cup.density_kg_m3).effective_porosity > ho.effective_porosity + 0.02


def test_study_cli_bad_case(tmp_path, capsys):
    bad = tmp_path / "case.toml"
    bad.write_text("material = 'peek'\n[spreading]\nseeds = 0\n")
    assert main(["study", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "seeds" in capsys.readouterr().err
    bad.write_text("material = 'peek'\n[sintering]\nporosity = 'guess'\n")
    assert main(["study", str(bad), "--out", str(tmp_path / "o")]) == 2
    with pytest.raises(InputError, match="not valid TOML"):
        bad.write_text("material = ")
        StudyCase.from_toml(bad)


def test_case_points_are_typed_once_and_stay_pairs_in_the_file():
    case = StudyCase.build({"sintering": {"points": [[20, 3000], {"power_W": 12, "speed_mm_s": 2000}]}})
    assert case.sintering.points == [SweepPoint(power_W=20.0, speed_mm_s=3000.0),
                                     SweepPoint(power_W=12.0, speed_mm_s=2000.0)]
    assert case.model_dump()["sintering"]["points"] == [(20.0, 3000.0), (12.0, 2000.0)]   # study.json, case hash
    with pytest.raises(InputError) as exc:
        StudyCase.build({"sintering": {"points": [[20, 3000], [20, 1e6]]}})
    assert str(exc.value) == ("study case sintering.points row 2 speed_mm_s = 1000000.0 is invalid: "
                              "must be a finite number in [1, 100000]")


def test_example_case_is_valid():
    from pathlib import Path
    case = StudyCase.from_toml(Path(__file__).parents[2] / "examples" / "peek_study.toml")
    assert case.material == "peek" and case.spreading.seeds >= 1
    from pbfwindow.spreading.dem import SpreadCase
    SpreadCase.build(**case.spreading.case)   # every spreading field is a real SpreadCase field
    # it says every value is the default but two: keep that true
    from pbfwindow.spreading.study import STUDY_BED, study_cases
    from pbfwindow.spreading.window import make_criteria
    ex, de = case.model_dump(), StudyCase().model_dump()
    assert study_cases("peek", [(0.2, 0.12)], 1, case.spreading.case) == study_cases("peek", [(0.2, 0.12)], 1, None)
    assert make_criteria(case.spreading.criteria) == make_criteria(None) and STUDY_BED["bed_length_m"] == 1.2e-3
    for sec in ("spreading", "sintering", "machine"):
        ex[sec].pop("case", None), ex[sec].pop("criteria", None), de[sec].pop("case", None), de[sec].pop("criteria", None)
    differ = {(sec, k) for sec in ("spreading", "sintering", "machine") for k in ex[sec] if ex[sec][k] != de[sec][k]}
    assert differ == {("sintering", "porosity"), ("sintering", "heterogeneous")}


def test_study_heterogeneous_layers_side_by_side(tmp_path, coarse_material, tiny_case, loose_criteria):
    """--heterogeneous: the optimal and the least dense spread layers are mapped and swept too."""
    case = _case(coarse_material, tiny_case, loose_criteria, heterogeneous=True, porosity="relative", reference="tap")
    study = run_study(case, tmp_path, scheduler=None, progress=False)
    het = study["heterogeneous"]
    assert set(het) <= {"optimal", "poor"} and "optimal" in het
    rows = study["spreading"]["rows"]
    assert het["optimal"]["layer"]["layer_thickness_mm"] == pytest.approx(study["layer_thickness_mm"])
    # the default poor layer is the other point (loose criteria: only if it is less dense), never the optimal
    if "poor" in het:
        assert (het["poor"]["layer"]["speed_m_s"], het["poor"]["layer"]["layer_thickness_mm"]) == (0.4, 0.2)
        assert het["poor"]["layer"]["seed"] == 0 and "least dense" in het["poor"]["layer"]["picked"]
    else:
        assert any("No poor layer" in n for n in study["notes"])
    for h in het.values():
        # handed over as the optimal layer is: on absolute terms, against the tap density
        ho = h["handoff"]
        assert ho["reference_density_kg_m3"] == pytest.approx(415.7)
        assert h["porosity"] == pytest.approx(
            1 - h["layer"]["packing_fraction"] * 1300.0 / 415.7 * (1 - ho["reference_porosity"]))
        assert len(h["rows"]) == 10 and "depth_sd_mm" in h["rows"][0]
        assert 0.0 <= h["along_track_variation"]["mean_lack_of_fusion_fraction"] <= 1.0
        assert "window" in h and "error" not in h          # this tiny case has a window on both layers
        hom = h["homogeneous"]        # the reference: homogeneous bed of the layer's t and porosity
        if h is het["optimal"]:       # one seed: the optimal layer's own bed is stage 2's relative sweep, not redone
            assert hom["same_as"] == "relative" and hom["window"] == study["sintering"]["relative"]["window"]
        assert len(hom["rows"]) == 10 and "window" in hom and "error" not in hom
        assert hom["window"]["layer_thickness_mm"] == pytest.approx(h["layer"]["layer_thickness_mm"])
    html = (tmp_path / "report.html").read_text()
    assert "mapped optimal layer" in html and ("mapped poor layer" in html) == ("poor" in het)
    with pytest.raises(InputError, match="poor_layer"):
        from pbfwindow.study.study import pick_layers
        pick_layers(rows, study["spreading"]["window"], poor=(0.9, 0.15))


def _window_of(points, optimal):
    from pbfwindow.spreading.window import SpreadingWindow
    pts = [{"speed_m_s": u, "layer_thickness_mm": t, "density_mean_g_cm3_mean": rho, "acceptable": ok}
           for u, t, rho, ok in points]
    opt = next(p for p in pts if (p["speed_m_s"], p["layer_thickness_mm"]) == optimal)
    return SpreadingWindow(material="peek", criteria={}, optimal_thickness_mm=optimal[1], speed_m_s=optimal[0],
                           density_mean_g_cm3=opt["density_mean_g_cm3_mean"], points=pts)


def test_the_poor_layer_is_a_poor_layer_or_none():
    """The poor layer: the least dense rejected point, else the least dense point below the optimal
    layer's density; never the optimal layer itself (the demo once sintered the optimal layer twice)."""
    from pbfwindow.study.study import pick_layers
    rows = [{"speed_m_s": 0.2, "layer_thickness_mm": t, "seed": s, "density_mean_g_cm3": rho}
            for t, rho in ((0.10, 0.70), (0.12, 0.72), (0.14, 0.60), (0.15, 0.62)) for s in (1, 0)]
    pts = [(0.2, 0.10, 0.70, True), (0.2, 0.12, 0.72, True), (0.2, 0.14, 0.60, False), (0.2, 0.15, 0.62, False)]
    got = pick_layers(rows, _window_of(pts, (0.2, 0.10)))
    assert got["optimal"]["layer_thickness_mm"] == 0.10 and got["optimal"]["seed"] == 0
    assert got["poor"]["layer_thickness_mm"] == 0.14 and got["poor"]["seed"] == 0
    assert "rejected" in got["poor"]["picked"]
    # nothing rejected: the least dense point that is less dense than the optimal one
    pts = [(0.2, 0.10, 0.70, True), (0.2, 0.12, 0.72, True), (0.2, 0.14, 0.60, True), (0.2, 0.15, 0.62, True)]
    assert pick_layers(rows, _window_of(pts, (0.2, 0.10)))["poor"]["layer_thickness_mm"] == 0.14
    # every other point is denser than the optimal one and accepted: no poor layer
    two = [r for r in rows if r["layer_thickness_mm"] in (0.10, 0.12)]
    got = pick_layers(two, _window_of([(0.2, 0.10, 0.70, True), (0.2, 0.12, 0.72, True)], (0.2, 0.10)))
    assert set(got) == {"optimal"}
    # one point only (the demo when one of its two runs failed): the optimal layer, no poor one
    one = [r for r in rows if r["layer_thickness_mm"] == 0.12]
    assert set(pick_layers(one, _window_of([(0.2, 0.12, 0.72, True)], (0.2, 0.12)))) == {"optimal"}
