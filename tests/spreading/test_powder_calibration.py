"""The powder calibration: its root finder on stand-in functions, a tiny real calibration, the
JSON round trip, applying it to a spreading case, and bad input refused before any cup."""

import json
import math

import pytest

import pbfwindow.spreading.powder_calibration as pc
from pbfwindow.errors import InputError
from pbfwindow.spreading.dem import SpreadCase
from pbfwindow.spreading.dem.params import PairScales, load_dem, pair_table, scaled_dem
from pbfwindow.spreading.powder_calibration import (EDEM_LAW, PowderCalibration, apply_powder_calibration,
                                                    calibrate_powder, check_law, monotone_root)


@pytest.mark.parametrize("root", [-3.0, -0.4, 0.0, 0.9, 2.5])
def test_the_root_finder_hits_a_known_root_of_a_falling_function(root):
    """rho(x) = 415.7 + 150 tanh(root - x): strongly curved (secant steps overshoot, the bracket
    must hold), within 0.5 kg/m3 in a few evaluations."""
    f = lambda x: 415.7 + 150.0 * math.tanh(root - x)   # noqa: E731
    pts = monotone_root(f, 415.7, tolerance=0.5, max_evaluations=12, bounds=(math.log(1e-3), math.log(1e3)))
    x, y = pts[-1]
    assert abs(y - 415.7) <= 0.5 and abs(x - root) < 0.01
    assert len(pts) <= 9
    assert pts[0][0] == 0.0                       # starts at the published value


def test_the_root_finder_stops_at_its_budget_and_at_a_bound():
    calls = []
    f = lambda x: calls.append(x) or 700.0 - 10.0 * x      # noqa: E731  root at x = 28.4, beyond the bound
    pts = monotone_root(f, 415.7, tolerance=1.0, max_evaluations=20, bounds=(-2.0, 2.0))
    assert pts[-1][0] == 2.0 and len(pts) < 20 and len(calls) == len(pts)
    pts = monotone_root(lambda x: 700.0 - 10.0 * x, 415.7, tolerance=1.0, max_evaluations=3)
    assert len(pts) == 3


def test_the_root_finder_steps_the_right_way_under_noise():
    """A noisy step (the seeds' scatter) that makes the secant point the wrong way falls back to the
    fixed step towards the target."""
    noise = iter([0.0, +30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    f = lambda x: 600.0 - 60.0 * x + next(noise)   # noqa: E731
    pts = monotone_root(f, 415.7, tolerance=2.0, max_evaluations=10)
    assert pts[1][0] > pts[0][0] and pts[2][0] > pts[1][0]
    assert abs(pts[-1][1] - 415.7) <= 2.0


def test_scaled_pairs_are_the_particle_pairs_only():
    dem = load_dem("peek-cf30")
    sc = scaled_dem(dem, PairScales(surface_energy=3.0, rolling_friction=2.0))
    for key, p in dem.pairs.items():
        q = sc.pairs[key]
        if "wall" in key:
            assert q == p
        else:
            assert q.surface_energy_J_m2 == pytest.approx(3.0 * p.surface_energy_J_m2)
            assert q.rolling_friction == pytest.approx(2.0 * p.rolling_friction) and q.friction == p.friction
    assert scaled_dem(dem, PairScales()) is dem
    w = EDEM_LAW.column("w")
    a, b = pair_table(dem, law=EDEM_LAW), pair_table(sc, law=EDEM_LAW)
    assert b[0, 0, w] == pytest.approx(3.0 * a[0, 0, w]) and b[0, -1, w] == a[0, -1, w]


def _fake_cup(task):
    """A stand-in cup: the tapped density falls with ln(scale) (root at scale e^0.8 = 2.2255),
    the seeds scatter by +-2 kg/m3."""
    s = task["settings"]["pair_scales"]["surface_energy"]
    rho = 415.7 + 60.0 * (0.8 - math.log(s)) + 2.0 * (task["seed"] - 1)
    return {"seed": task["seed"], "tapped_density_kg_m3": rho, "poured_density_kg_m3": rho / 1.2,
            "hausner_ratio": 1.2, "taps": 10, "converged": True}


def test_a_calibration_finds_the_multiplier_and_its_json_round_trips(tmp_path, monkeypatch):
    monkeypatch.setattr(pc, "cup_point", _fake_cup)
    store = tmp_path / "points"
    cal = calibrate_powder("peek", seeds=[0, 1, 2], tolerance=0.005, store_dir=store, repose=False)
    assert cal.converged and cal.parameter == "surface_energy_scale"
    assert abs(cal.tapped_density_kg_m3 - 415.7) <= 0.005 * 415.7
    assert math.log(cal.value) == pytest.approx(0.8, abs=0.005 * 415.7 / 60.0)
    assert cal.law == EDEM_LAW and cal.shear_modulus_Pa == 1e7 and cal.pair_scales.surface_energy == cal.value
    lo, hi = cal.value_ci95                       # t(0.975, 2) * 2 / sqrt(3) kg/m3 over 60 kg/m3 per ln
    assert math.log(hi / cal.value) == pytest.approx(4.302653 * 2.0 / math.sqrt(3) / 60.0, rel=1e-6)
    assert [p.value for p in cal.evaluations][0] == 1.0 and len(cal.evaluations[0].seeds) == 3
    back = PowderCalibration.model_validate(json.loads(cal.model_dump_json()))
    assert back == cal
    # resumed: every cup comes from the store
    monkeypatch.setattr(pc, "cup_point", lambda task: pytest.fail("ran a stored cup again"))
    assert calibrate_powder("peek", seeds=[0, 1, 2], tolerance=0.005, store_dir=store, repose=False) == cal


def test_a_calibration_applied_to_a_case_and_to_its_fields(tmp_path, monkeypatch):
    monkeypatch.setattr(pc, "cup_point", _fake_cup)
    cal = calibrate_powder("peek", seeds=[0, 1], tolerance=0.01, repose=False).model_dump()
    case = apply_powder_calibration(SpreadCase.build(material="peek", rolling_model="epsd"), cal)
    assert case.contact == EDEM_LAW and case.shear_modulus_Pa == 1e7
    assert case.pair_scales.surface_energy == cal["value"]
    assert "pair_scales" not in SpreadCase.build().model_dump()          # the published powder's cases as before
    assert SpreadCase.build(**case.model_dump()) == case
    fields = apply_powder_calibration({"particles": 50}, cal, "peek")
    assert fields["particles"] == 50 and fields["pair_scales"]["surface_energy"] == cal["value"]
    with pytest.raises(InputError, match="material"):
        apply_powder_calibration({}, cal, "peek-cf30")
    with pytest.raises(InputError, match="powder calibration file"):
        apply_powder_calibration({}, {"material": "peek"}, "peek")


@pytest.mark.parametrize("kw, field", [
    ({"target_density_kg_m3": 1400.0}, "target_density_kg_m3"),         # above PEEK's solid 1300
    ({"target_density_kg_m3": -1.0}, "target_density_kg_m3"),
    ({"parameter": "stiffness_scale"}, "parameter"),
    ({"law": {"cohesion": "glue"}}, "law"),
    ({"law": "hertz+jkr+viscoelastic+mindlin+nope"}, "law"),
    ({"taps": {"max_taps": 0}}, "tap max_taps"),
    ({"taps": {"max_taps": -3}}, "tap max_taps"),
    ({"seeds": []}, "seeds"),
    ({"tolerance": 0.0}, "tolerance"),
])
def test_bad_input_is_refused_before_any_cup(kw, field, monkeypatch):
    monkeypatch.setattr(pc, "cup_point", lambda task: pytest.fail("a cup ran"))
    with pytest.raises(InputError) as e:
        calibrate_powder("peek", repose=False, **kw)
    assert e.value.field == field


def test_the_law_is_read_from_names():
    assert check_law("hertz+jkr_edem+viscoelastic+mindlin+edem") == EDEM_LAW
    assert check_law({"cohesion": "jkr"}).rolling == "constant"


@pytest.mark.slow
def test_a_tiny_real_cup_is_calibrated_to_a_known_target(coarse_material, tmp_path):
    """The coarse powder in a small cup packs at ~0.53 with its own surface energy and at ~0.45
    with ten times it (tests/spreading/test_tap_density.py): a target of 600 kg/m3 between them is
    found from the prior 1 by a step of the factor 10 the search is given, then inside the
    bracket, within 3 %."""
    cal = calibrate_powder(coarse_material, law="hertz+jkr+viscoelastic+mindlin+constant", seeds=[0],
                           target_density_kg_m3=600.0, tolerance=0.03, max_evaluations=4, step_factor=10.0,
                           max_step_factor=10.0, store_dir=tmp_path / "points", repose=False,
                           cup={"cup_length_d50": 6.0, "cup_width_d50": 4.0, "fill_height_d50": 6.0},
                           taps={"max_taps": 2, "window_taps": 1, "settle_min_s": 0.3e-3, "settle_max_s": 1.5e-3})
    assert cal.converged and abs(cal.tapped_density_kg_m3 - 600.0) <= 18.0
    first = cal.evaluations[0]
    assert first.value == 1.0 and first.tapped_density_kg_m3 > 600.0 * 1.03
    assert 1.0 < cal.value <= 10.0 and len(cal.evaluations) <= 4         # measured: 1, 10, 6.86
    assert [p.value for p in cal.evaluations][:2] == [1.0, pytest.approx(10.0)]
    assert all(s.taps == 2 and s.tapped_density_kg_m3 >= 0.97 * s.poured_density_kg_m3
               for p in cal.evaluations for s in p.seeds)
    assert len(list((tmp_path / "points").glob("*.json"))) == len(cal.evaluations)
