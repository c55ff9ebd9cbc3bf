"""Class 5: nonsense is refused (it used to pass with exit 0): finite is part of every numeric
field's range, in the records and on the command line alike."""

import argparse
import importlib

import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.schema import Number, Record, arg_number
from pbfwindow.sweep import PointFailed


def test_one_finite_rule_for_records_and_flags():
    class R(Record):
        x: Number(gt=0)
    parse = arg_number(gt=0)
    for bad in ("inf", "-inf", "nan", "1e999"):
        with pytest.raises(InputError, match="must be a finite number > 0"):
            R(x=bad)
        with pytest.raises(argparse.ArgumentTypeError, match="must be a finite number > 0"):
            parse(bad)
    assert R(x="2.5").x == parse("2.5") == 2.5


@pytest.mark.parametrize("flag", ["--speed-m-s", "--time-step-s", "--fibre-coarse-grain"])
def test_spread_inf_is_not_a_speed(tmp_path, refused, no_dem, flag):
    refused(["spread", flag, "inf", "--out", tmp_path / "o", "--no-progress"], flag, "inf", "finite")
    assert not (tmp_path / "o" / "layer.npz").exists()


def test_periodic_width_below_the_particles(tmp_path, refused, no_dem):
    refused(["spread", "--bed-width-mm", "0.1", "--out", tmp_path / "o", "--no-progress"],
            "bed_width_m", "0.0001", "must exceed", "largest sphere")


def test_reference_peak_temperature_1e308(tmp_path, refused):
    ref = tmp_path / "ref.csv"
    ref.write_text("power_W,speed_mm_s,width_mm,depth_mm,peak_temperature_C\n20,3000,0.5,0.2,1e308\n")
    refused(["calibrate", "--reference", ref, "--out", tmp_path / "o"], "peak_temperature_C", "1e+308", "< 3000")


@pytest.mark.parametrize("over, needles", [
    ({"box_m": np.array([1e-3, 0.0, 0.0, 5e-4])}, ["box_m", "x0 < x1"]),
    ({"box_m": np.array([0.0, np.nan, 0.0, 5e-4])}, ["box_m", "nan", "finite"]),
    ({"species": np.array([0, 7, 0])}, ["species", "7", "species_names ['peek']"]),
    ({"species": np.array([0, -1, 0])}, ["species", "-1"]),
    ({"density_kg_m3": np.array([1300.0, -1.0, np.inf])}, ["density_kg_m3", "> 0"]),
])
def test_layer_file_nonsense(tmp_path, refused, over, needles, layer_file):
    refused(["layer", layer_file(tmp_path / "s.npz", **over), "--out", tmp_path / "o"], *needles)


@pytest.fixture
def every_run_fails(monkeypatch):
    sstudy = importlib.import_module("pbfwindow.spreading.study")

    def fail(task):
        raise PointFailed("the pile blew up")
    monkeypatch.setattr(sstudy, "spread_and_analyze", fail)


def test_spreading_study_every_run_failed(tmp_path, refused, every_run_fails):
    refused(["spreading-study", "--design", "thickness", "--thicknesses-mm", "0.12", "0.13", "--seeds", "1",
             "--scheduler", "none", "--out", tmp_path / "o", "--quiet"],
            "spreading study", "2 of 2 runs", "every run failed", "the pile blew up")


def test_study_every_run_failed(tmp_path, refused, every_run_fails):
    case = tmp_path / "case.toml"
    case.write_text('[spreading]\ndesign = "thickness"\nthicknesses_mm = [0.12]\nseeds = 1\n')
    refused(["study", case, "--scheduler", "none", "--out", tmp_path / "o", "--quiet"],
            "every run failed", "the pile blew up")
    assert not (tmp_path / "o" / "study.json").exists()
