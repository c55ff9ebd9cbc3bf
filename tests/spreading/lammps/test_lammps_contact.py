"""The built-in -> LAMMPS contact mapping, checked against closed forms (no LAMMPS needed)."""

from __future__ import annotations

import datetime as dt
import math

import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.spreading.lammps import contact as C
from pbfwindow.spreading.lammps.detect import LammpsRules

R2021 = LammpsRules.for_date(dt.date(2021, 9, 29))
R2025 = LammpsRules.for_date(dt.date(2025, 7, 22))
E_P = 2 * 1e8 * 1.38          # PEEK DEM modulus from G = 1e8, nu = 0.38
R, M = 23.35e-6 / 2, 0.5 * 4 / 3 * math.pi * 23.35e-6**3 * 1300


def test_effective_moduli():
    assert C.effective_modulus(E_P, 0.38) == pytest.approx(E_P / (2 * (1 - 0.38**2)), rel=1e-14)
    assert C.effective_shear_modulus(1e8, 0.38) == pytest.approx(1e8 / (2 * (2 - 0.38)), rel=1e-14)
    # glass-like wall partner: harmonic combination
    assert C.effective_modulus(E_P, 0.38, 2.5e8, 0.25) == pytest.approx(
        1 / ((1 - 0.38**2) / E_P + (1 - 0.25**2) / 2.5e8), rel=1e-14)


@pytest.mark.parametrize("e", [0.0841, 0.2695, 0.2746, 0.5, 0.9])
def test_edem_damping_restitution_is_exact_for_hertz(e):
    """Independent check of the reference integrator: the EDEM law's head-on restitution
    equals e, and Tsuji's published fit alpha(e)*sqrt(2) gives e within its fit error."""
    got = C.headon_restitution(R=R, m=M, E=1.6e8, v=0.2, damping="edem", coeff=e)
    assert got == pytest.approx(e, rel=1e-6)
    ts = C.headon_restitution(R=R, m=M, E=1.6e8, v=0.2, damping="tsuji", coeff=math.sqrt(2) * C.tsuji_alpha(e))
    assert ts == pytest.approx(e, rel=6e-3)
    # velocity independent (the damping scales with sqrt(a))
    assert C.headon_restitution(R=R, m=M, E=1.6e8, v=1.5, damping="edem", coeff=e) == pytest.approx(got, rel=1e-6)


def test_tsuji_input_reproduces_edem_prefactor():
    for e in (0.2746, 0.2695, 0.2730):
        target = math.sqrt(5) * abs(C.beta_edem(e))
        e21 = C.tsuji_input_for_edem(e, has_sqrt2=False)
        e25 = C.tsuji_input_for_edem(e, has_sqrt2=True)
        assert C.tsuji_alpha(e21) == pytest.approx(target, rel=1e-10)
        assert math.sqrt(2) * C.tsuji_alpha(e25) == pytest.approx(target, rel=1e-10)
        assert e21 < e25 < e + 0.01          # 2021 needs a much smaller input e (no sqrt 2)
    assert C.tsuji_input_for_edem(0.0841, has_sqrt2=False) is None     # alpha would exceed alpha(0)


def test_jkr_closed_forms():
    w, E = 0.005, 1.6e8
    a = np.linspace(1e-8, 3e-6, 200001)
    F = C.jkr_force(a, R, E, w)
    assert -F.min() == pytest.approx(C.jkr_pulloff_force(R, w), rel=1e-6)
    assert -F.min() == pytest.approx(1.5 * math.pi * w * R, rel=1e-6)
    d = C.jkr_overlap(a, R, E, w)
    assert d.min() == pytest.approx(C.jkr_pulloff_overlap(R, E, w), rel=1e-6)
    # force-controlled pull-off point lies between touch and the separation point
    assert C.jkr_pulloff_overlap(R, E, w) < C.jkr_forcecontrol_overlap(R, E, w) < 0
    assert C.jkr_overlap(C.jkr_contact_radius(2e-8, R, E, w), R, E, w) == pytest.approx(2e-8, rel=1e-9)


def test_calibrated_viscoelastic_matches_target_restitution():
    e_t = 0.2563
    eta = C.viscoelastic_eta_for(e_t, R=R, m=M, E=1.613e8, v=0.2, w=0.005)
    got = C.headon_restitution(R=R, m=M, E=1.613e8, v=0.2, damping="viscoelastic", coeff=eta, w=0.005,
                               break_at="pulloff")
    assert got == pytest.approx(e_t, rel=1e-6)
    # adhesion dissipates: the JKR collision with the same damping is less elastic than without
    no_adh = C.headon_restitution(R=R, m=M, E=1.613e8, v=0.2, damping="viscoelastic", coeff=eta)
    assert no_adh > got


def _law(w=0.005, e=0.2746):
    return C.PairLaw(E_eff=C.effective_modulus(E_P, 0.38), G_eff=C.effective_shear_modulus(1e8, 0.38),
                     friction=0.4689, restitution=e, rolling_friction=0.1305, work_of_adhesion=w)


def test_lammps_coeffs_numbers():
    law = _law()
    for rules, damping in ((R2021, "tsuji"), (R2025, "viscoelastic")):
        c = C.lammps_coeffs(law, rules, R_i=2 * R, R_j=2 * R, m_i=2 * M, m_j=2 * M, v_ref=0.2)
        assert c.normal == "jkr" and c.damping == damping
        assert c.E_input == pytest.approx(2 * law.E_eff)          # LAMMPS: E/(2(1-0^2)) = E*
        assert c.cohesion == pytest.approx(0.0025)                 # gamma = w / 2
        assert c.kt == pytest.approx(8 * law.G_eff)
        assert c.xt == pytest.approx(2 * math.sqrt(law.G_eff / law.E_eff))
        assert c.mu == 0.4689 and c.mu_roll == pytest.approx(2 * 0.1305)   # R_eff = R/2 lever
        kw = c.keywords().split()
        assert kw[0] == "jkr" and float(kw[1]) == pytest.approx(2 * law.E_eff, rel=1e-9) and kw[3] == "0.0"
    # JKR damping calibrated: the LAMMPS law's head-on restitution at v_ref is the built-in one
    e_b = C.headon_restitution(R=R, m=M, E=law.E_eff, v=0.2, damping="edem", coeff=0.2746, w=0.005)
    c = C.lammps_coeffs(law, R2021, R_i=2 * R, R_j=2 * R, m_i=2 * M, m_j=2 * M, v_ref=0.2)
    e_l = C.headon_restitution(R=R, m=M, E=law.E_eff, v=0.2, damping="tsuji", coeff=C.tsuji_alpha(c.damp_input),
                               w=0.005, break_at="pulloff")
    assert e_l == pytest.approx(e_b, rel=1e-5) and 0.15 < e_b < 0.2
    assert c.calibration == {"v_ref_m_s": 0.2, "e_target": pytest.approx(e_b), "with_adhesion": True}
    # non-cohesive: exact EDEM damping, 2025 coeff_restitution with e itself
    c = C.lammps_coeffs(_law(w=0.0), R2025, R_i=R, R_j=None, m_i=M, m_j=None, v_ref=0.2, wall=True)
    assert (c.normal, c.damping, c.damp_input, c.mu_roll) == ("hertz/material", "coeff_restitution", 0.2746, 0.1305)
    c = C.lammps_coeffs(_law(w=0.0), R2021, R_i=R, R_j=None, m_i=M, m_j=None, v_ref=0.2, wall=True)
    assert c.damping == "tsuji" and c.damp_input == pytest.approx(C.tsuji_input_for_edem(0.2746, False))
    # unequal spheres: the mean of the two built-in lever arms
    c = C.lammps_coeffs(law, R2021, R_i=R, R_j=3 * R, m_i=M, m_j=27 * M, v_ref=0.2)
    assert c.mu_roll == pytest.approx(0.1305 * (4 * R) ** 2 / (2 * 3 * R * R))


def test_refusals():
    with pytest.raises(InputError, match="jkr on a granular wall"):
        C.lammps_coeffs(_law(), R2021, R_i=R, R_j=None, m_i=M, m_j=None, v_ref=0.2, wall=True)
    with pytest.raises(InputError, match="restitution"):
        C.lammps_coeffs(_law(e=1.0), R2025, R_i=R, R_j=R, m_i=M, m_j=M, v_ref=0.2)
    # small e on 2021 without adhesion: tsuji cannot reach it, calibrated viscoelastic is used
    c = C.lammps_coeffs(_law(w=0.0, e=0.0847), R2021, R_i=R, R_j=None, m_i=M, m_j=None, v_ref=0.2, wall=True)
    assert c.damping == "viscoelastic" and c.calibration["e_target"] == pytest.approx(0.0847, rel=1e-5)
