"""Student-t intervals, least-squares slopes and seeds-by-precision on synthetic data with
known answers (each check can fail: wrong quantile, wrong dof, wrong stopping rule)."""

import math

import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.stats import (fit_offset, fit_slope, fit_slope_difference, mean_halfwidth95,
                             sample_until_precise, seeds_to_add, student_t_975)


def test_student_t_quantiles_match_tables():
    assert student_t_975(1) == pytest.approx(12.7062, rel=1e-5)
    assert student_t_975(2) == pytest.approx(4.302653, rel=1e-6)
    assert student_t_975(10) == pytest.approx(2.228139, rel=1e-6)
    assert mean_halfwidth95([1.0, 3.0]) == pytest.approx(12.7062 * math.sqrt(2) / math.sqrt(2), rel=1e-5)
    assert mean_halfwidth95([1.0]) == math.inf


def _expected_n(sigma, target):
    """The smallest n with t_{0.975, n-1} sigma / sqrt(n) <= target (the true SD known)."""
    n = 2
    while student_t_975(n - 1) * sigma / math.sqrt(n) > target:
        n += 1
    return n


def test_seeds_by_precision_stops_near_the_n_the_true_variance_needs():
    sigma, target = 0.02, 0.01
    n_true = _expected_n(sigma, target)            # 18
    assert n_true == 18
    rng = np.random.default_rng(1)
    runs = [sample_until_precise(lambda s: rng.normal(0.4, sigma), target, min_seeds=3, max_seeds=60)
            for _ in range(300)]
    ns = np.array([r.n for r in runs])
    assert all(r.reached and r.halfwidth95 <= target for r in runs)
    # sampling tolerance: the sample SD of 3..18 values scatters; the median stop is near 18
    assert abs(np.median(ns) - n_true) <= 3
    assert 0.7 * n_true <= ns.mean() <= 1.3 * n_true
    # the means are as precise as promised: ~95 % of the intervals cover the true mean
    cover = np.mean([abs(r.mean - 0.4) <= r.halfwidth95 for r in runs])
    assert cover >= 0.88


def test_seeds_by_precision_respects_the_cap_and_the_minimum():
    rng = np.random.default_rng(2)
    r = sample_until_precise(lambda s: rng.normal(0.4, 0.05), 0.01, min_seeds=3, max_seeds=5)
    assert r.n == 5 and not r.reached and r.halfwidth95 > 0.01
    # a metric without scatter: the minimum is enough
    r = sample_until_precise(lambda s: 0.4 + 1e-6 * (s % 2), 0.01, min_seeds=3, max_seeds=20)
    assert r.n == 3 and r.reached
    assert seeds_to_add([], 0.01, min_seeds=3, max_seeds=10) == 3
    assert seeds_to_add([0.4] * 10, 0.01, min_seeds=3, max_seeds=10) == 0
    # one batch: from 3 values with s = 0.02 the rule asks for 18 - 3 more
    vals = [0.38, 0.40, 0.42]
    assert seeds_to_add(vals, 0.01, min_seeds=3, max_seeds=40) == _expected_n(0.02, 0.01) - 3
    with pytest.raises(InputError):
        seeds_to_add(vals, 0.0)


def test_slope_interval_covers_the_true_slope_at_the_nominal_rate():
    rng = np.random.default_rng(3)
    x = np.repeat([0.10, 0.11, 0.12, 0.13, 0.14, 0.15], 3)
    true = 0.8
    hits, resolved = 0, 0
    for _ in range(400):
        y = 0.3 + true * x + rng.normal(0, 0.01, len(x))
        f = fit_slope(x, y)
        hits += f.ci95_low <= true <= f.ci95_high
        resolved += f.resolved
        assert f.dof == len(x) - 2
    assert 0.92 <= hits / 400 <= 0.98          # binomial(400, 0.95): +-2.2 % at 2 sigma
    assert resolved == 400                     # 0.8 g/cm3/mm over 0.05 mm is 4 noise SD: always seen
    # exact algebra on noise-free data
    f = fit_slope([0, 1, 2, 3], [1.0, 3.0, 5.0, 7.0])
    assert f.slope == pytest.approx(2.0) and f.intercept == pytest.approx(1.0)
    assert f.ci95_high - f.ci95_low == pytest.approx(0.0, abs=1e-9)


def test_a_flat_trend_is_not_resolved_at_about_the_false_positive_rate():
    rng = np.random.default_rng(4)
    x = np.repeat([0.1, 0.2, 0.3, 0.4, 0.5], 3)
    false_pos = sum(fit_slope(x, 0.5 + rng.normal(0, 0.02, len(x))).resolved for _ in range(400))
    assert false_pos / 400 <= 0.09             # nominal 5 %


def test_slope_difference_and_offset_of_two_groups():
    rng = np.random.default_rng(5)
    x = np.repeat([0.1, 0.2, 0.3, 0.4, 0.5], 4)
    ya = 0.55 - 0.10 * x + rng.normal(0, 0.003, len(x))      # reference: falls with speed
    yb = 0.60 - 0.02 * x + rng.normal(0, 0.003, len(x))      # blend: less sensitive
    d = fit_slope_difference(x, ya, x, yb)
    assert d.ci95_low <= 0.08 <= d.ci95_high and d.resolved and d.slope > 0
    assert d.dof == 2 * len(x) - 4
    o = fit_offset(ya, yb)
    true_off = (0.60 - 0.02 * x.mean()) - (0.55 - 0.10 * x.mean())
    assert o.ci95_low <= true_off <= o.ci95_high and o.resolved
    same = fit_slope_difference(x, ya, x, 0.55 - 0.10 * x + rng.normal(0, 0.003, len(x)))
    assert same.ci95_low <= 0.0 <= same.ci95_high or abs(same.slope) < 0.01
    with pytest.raises(InputError):
        fit_slope([0.1, 0.1, 0.1], [1.0, 2.0, 3.0])      # one x value: no slope
