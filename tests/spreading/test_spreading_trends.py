"""Trend statistics and the optimal-thickness bootstrap on synthetic spreading rows whose
slopes are known."""

import numpy as np
import pytest

from pbfwindow.spreading.trends import (bootstrap_optimal_thickness, describe_trend, study_trends,
                                        sweep_rows)

THICK = (0.10, 0.11, 0.12, 0.13, 0.14, 0.15)
SPEEDS = (0.1, 0.2, 0.3, 0.4, 0.5)


def rows_for(mat, rho, sd, noise, seeds, rng):
    """Thickness sweep at 0.2 m/s and speed sweep at 0.12 mm, seed-level rows.

    rng None: the seeds scatter by exactly (-1, 0, +1) x noise around the truth, so the
    least-squares slope is the true one and its interval has a closed form."""
    pts = sorted({(0.2, t) for t in THICK} | {(u, 0.12) for u in SPEEDS})
    out = []
    for u, t in pts:
        for s in range(seeds):
            e = (s - 1) * noise if rng is None else rng.normal(0, noise)
            d = rho(u, t) + e
            out.append(dict(material=mat, speed_m_s=u, layer_thickness_mm=t, seed=s, density_mean_g_cm3=d,
                            density_sd_g_cm3=max(1e-4, sd(u, t) + e / 5),
                            packing_fraction=d / 1.3, surface_sq_um=5.0, bare_fraction=0.0))
    return out


def peek_rho(u, t):
    return 0.40 + 0.8 * (t - 0.10) - 0.05 * (u - 0.2)       # +0.8 g/cm3 per mm, -0.05 per m/s


def test_known_slopes_are_covered_and_resolved_with_the_right_verdict():
    rows = rows_for("peek", peek_rho, lambda u, t: 0.01 + 0.02 * u, 0.005, 3, None)
    rows += rows_for("peek-cf30", lambda u, t: 0.45 + 0.8 * (t - 0.10) - 0.01 * (u - 0.2),
                     lambda u, t: 0.01, 0.005, 3, None)
    tr = {(t.material, t.name): t for t in study_trends(rows)}
    dt = tr[("peek", "density_vs_thickness")]
    assert dt.fixed == {"speed_m_s": 0.2} and dt.fit.n == 6 * 3
    # seeds at -d, 0, +d: slope exact; s^2 = 6 x 2 d^2 / (18 - 2), Sxx = 3 x sum (t - 0.125)^2
    s = np.sqrt(12 * 0.005**2 / 16)
    sxx = 3 * sum((t - 0.125) ** 2 for t in THICK)
    half = 2.119905 * s / np.sqrt(sxx)                       # t_{0.975, 16}
    assert dt.fit.slope == pytest.approx(0.8, rel=1e-9)
    assert dt.fit.ci95_high - dt.fit.slope == pytest.approx(half, rel=1e-5)
    assert dt.fit.resolved and dt.agrees
    du = tr[("peek", "density_vs_speed")]
    assert du.fixed == {"layer_thickness_mm": 0.12} and du.fit.n == 5 * 3
    assert du.fit.ci95_low <= -0.05 <= du.fit.ci95_high and du.fit.resolved and du.agrees
    sd = tr[("peek", "sd_vs_speed")]
    assert sd.fit.ci95_low <= 0.02 <= sd.fit.ci95_high and sd.agrees
    # the blend's flat SD: not resolved (its interval holds 0), so no agreement claimed
    sdb = tr[("peek-cf30", "sd_vs_speed")]
    assert sdb.fit.ci95_low <= 0.0 <= sdb.fit.ci95_high and not sdb.fit.resolved and sdb.agrees is False
    sens = tr[("peek-cf30", "speed_sensitivity_vs_reference")]
    assert sens.fit.ci95_low <= 0.04 <= sens.fit.ci95_high and sens.fit.resolved and sens.agrees
    off = tr[("peek-cf30", "density_offset_vs_reference")]
    assert off.fit.ci95_low <= 0.05 <= off.fit.ci95_high and off.agrees is None
    # the rows' packing is density / 1.3 for both, so the packing offset is the density gap
    # 0.05 + 0.04 (u - 0.2) averaged over the speeds, / 1.3, exactly (the seeds scatter
    # symmetrically), and resolved
    pk = tr[("peek-cf30", "packing_offset_vs_reference")]
    gap = 0.05 + 0.04 * (np.mean(SPEEDS) - 0.2)
    assert pk.y == "packing_fraction" and pk.fit.slope == pytest.approx(gap / 1.3, rel=1e-9)
    assert pk.fit.resolved and pk.agrees is None
    assert "resolved" in describe_trend(dt)


def test_a_trend_opposite_to_the_method_is_flagged():
    rng = np.random.default_rng(1)
    rows = rows_for("peek", lambda u, t: 0.40 - 0.8 * (t - 0.10), lambda u, t: 0.01, 0.003, 3, rng)
    t = next(t for t in study_trends(rows) if t.name == "density_vs_thickness")
    assert t.fit.resolved and t.fit.slope < 0 and t.agrees is False
    assert "OPPOSITE" in describe_trend(t)


def test_sweep_rows_picks_the_longest_sweep():
    rng = np.random.default_rng(2)
    rows = rows_for("peek", peek_rho, lambda u, t: 0.01, 0.0, 1, rng)
    sw, v = sweep_rows(rows, "peek", "layer_thickness_mm")
    assert v == pytest.approx(0.2) and len(sw) == 6
    sw, v = sweep_rows(rows, "peek", "speed_m_s")
    assert v == pytest.approx(0.12) and len(sw) == 5


def plateau_rho(u, t):
    """Plateau 0.45 reached at t = 0.13 (criterion: >= 0.95 x plateau = 0.4275)."""
    return 0.45 - 0.1 * np.exp(-(t - 0.10) / 0.01)


def test_bootstrap_shares_follow_the_seed_scatter():
    rng = np.random.default_rng(3)
    # t = 0.12 has mean 0.4365, 0.009 above the 0.4275 limit: with a tiny scatter every
    # resample picks it; with a scatter comparable to the margin the choice spreads
    crit = {"sd_tolerance_fraction": 10.0, "sq_max_fraction_of_thickness": None,
            "max_bare_patch_fraction": None}
    quiet = rows_for("peek", plateau_rho, lambda u, t: 0.01, 0.0005, 5, rng)
    b = bootstrap_optimal_thickness(quiet, crit, material="peek", resamples=200, speed_m_s=0.2)
    assert b.optimal_thickness_mm == pytest.approx(0.12)
    assert b.shares == {"0.12": 1.0} and b.modal_share == 1.0
    noisy = rows_for("peek", plateau_rho, lambda u, t: 0.01, 0.015, 5, rng)
    b = bootstrap_optimal_thickness(noisy, crit, material="peek", resamples=200, speed_m_s=0.2)
    assert sum(b.shares.values()) == pytest.approx(1.0)
    assert len(b.shares) >= 2 and b.modal_share < 0.95
    assert set(b.shares) <= {"0.1", "0.11", "0.12", "0.13", "0.14", "0.15", "none"}
