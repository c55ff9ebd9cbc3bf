"""`pbfwindow calibrate-powder`: the wiring, its JSON, the --powder-calibration flags, and bad input
refused with one line and exit code 2 before any cup (the cups themselves: tests/spreading)."""

import json
import math
from importlib import resources

import pytest

import pbfwindow.spreading.powder_calibration as pc
from pbfwindow.cli.main import main


def _fake_cup(task):
    s = task["settings"]["pair_scales"]["rolling_friction"]
    rho = 415.7 + 50.0 * (0.5 - math.log(s)) + task["seed"]
    return {"seed": task["seed"], "tapped_density_kg_m3": rho, "poured_density_kg_m3": rho / 1.25,
            "hausner_ratio": 1.25, "taps": 12, "converged": True}


def test_calibrate_powder_writes_its_json_and_spread_reads_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(pc, "cup_point", _fake_cup)
    out = tmp_path / "cal"
    assert main(["calibrate-powder", "--parameter", "rolling_friction_scale", "--law", "cohesion=jkr",
                 "--seeds", "3", "--no-repose", "--scheduler", "none", "--out", str(out), "--quiet"]) == 0
    cal = json.loads((out / "powder_calibration.json").read_text())
    assert cal["parameter"] == "rolling_friction_scale" and cal["law"]["cohesion"] == "jkr"
    assert cal["law"]["rolling"] == "edem" and cal["converged"]
    assert cal["pair_scales"]["rolling_friction"] == cal["value"] and cal["pair_scales"]["surface_energy"] == 1.0
    assert len(list((out / "points").glob("*.json"))) == 3 * len(cal["evaluations"])
    text = capsys.readouterr().out
    assert "rolling_friction_scale = " in text and "within 1 % of the target 0.4157 g/cm3" in text
    # spread refuses nothing and takes the calibrated powder (checked up to its cost estimate)
    from pbfwindow.cli.commands import spread
    from pbfwindow.cli.main import build_parser
    args = build_parser().parse_args(["spread", "--powder-calibration", str(out / "powder_calibration.json")])
    case = spread.case_from_args(args)
    assert case.pair_scales.rolling_friction == cal["value"] and case.contact.cohesion == "jkr"
    assert case.shear_modulus_Pa == 1e7


@pytest.fixture(scope="module")
def no_tap_density(tmp_path_factory):
    text = (resources.files("pbfwindow.materials") / "data" / "peek.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("tap_density_kg_m3")]
    path = tmp_path_factory.mktemp("mat") / "no-tap.toml"
    path.write_text("\n".join(lines).replace('key = "peek"', 'key = "no-tap"'))
    return str(path)


@pytest.mark.parametrize("argv, word", [
    (["--taps", "0"], "--taps"),
    (["--taps", "-5"], "--taps"),
    (["--target-density-kg-m3", "1500"], "target_density_kg_m3"),      # above PEEK's 1300 solid
    (["--parameter", "young_scale"], "parameter"),
    (["--law", "cohesion=glue"], "law"),
    (["--law", "sticky"], "--law"),
    (["--seeds", "0"], "--seeds"),
    (["--material", "NO_TAP"], "tap_density_kg_m3"),
])
def test_bad_input_is_one_line_and_exit_2_before_any_cup(tmp_path, monkeypatch, capsys, argv, word, no_tap_density):
    monkeypatch.setattr(pc, "cup_point", lambda task: pytest.fail("a cup ran"))
    argv = [no_tap_density if a == "NO_TAP" else a for a in argv]
    assert main(["calibrate-powder", *argv, "--scheduler", "none", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0], err
    assert not (tmp_path / "o").exists()


def test_a_wrong_calibration_file_is_refused_by_the_runs(tmp_path, capsys):
    f = tmp_path / "cal.json"
    f.write_text(json.dumps({"material": "peek", "value": 2.0}))
    assert main(["spreading-study", "--powder-calibration", str(f), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--powder-calibration" in err[0]
