"""Small, exact statistics the studies need: Student-t intervals, least-squares slopes with
their 95 % interval, and seeds added until a mean is known precisely enough.

Pure functions of numbers; the spreading study applies them to its rows
(pbfwindow.spreading.trends) and its runner (pbfwindow.spreading.study).
"""

from __future__ import annotations

import math
from typing import Callable, Optional, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict
from scipy.special import stdtrit

from .errors import InputError


def student_t_975(dof: int) -> float:
    """Two-sided 95 % Student t quantile t_{0.975, dof} (scipy.stats.t.ppf's own function)."""
    if dof < 1:
        raise InputError("degrees of freedom", dof, "must be >= 1")
    return float(stdtrit(dof, 0.975))


def mean_halfwidth95(values: Sequence[float]) -> float:
    """Half-width t_{0.975, n-1} s / sqrt(n) of the 95 % interval of the mean (inf for n < 2)."""
    v = np.asarray(values, float)
    if len(v) < 2:
        return math.inf
    return student_t_975(len(v) - 1) * float(v.std(ddof=1)) / math.sqrt(len(v))


# ----------------------------------------------------------------------------- seeds by precision
def seeds_to_add(values: Sequence[float], target_halfwidth: float, *, min_seeds: int = 3,
                 max_seeds: int = 12) -> int:
    """How many more seeds a point needs so that its mean's 95 % half-width reaches the target.

    0 when the half-width is already <= target or the cap is reached.  Below min_seeds:
    up to min_seeds.  Otherwise the smallest n with t_{0.975, n-1} s / sqrt(n) <= target
    for the current sample SD s (at least one more seed, never past max_seeds), so a
    runner can add the seeds in one batch and check again.
    """
    if not target_halfwidth > 0:
        raise InputError("target_halfwidth", target_halfwidth, "must be > 0")
    if not 2 <= min_seeds <= max_seeds:
        raise InputError("min_seeds, max_seeds", (min_seeds, max_seeds), "need 2 <= min_seeds <= max_seeds")
    n = len(values)
    if n >= max_seeds:
        return 0
    if n < min_seeds:
        return min_seeds - n
    if mean_halfwidth95(values) <= target_halfwidth:
        return 0
    s = float(np.std(np.asarray(values, float), ddof=1))
    need = n + 1
    while need < max_seeds and student_t_975(need - 1) * s / math.sqrt(need) > target_halfwidth:
        need += 1
    return min(need, max_seeds) - n


class PrecisionRun(BaseModel):
    """The values drawn for one point until its mean was precise enough (or the cap)."""

    model_config = ConfigDict(extra="forbid")
    values: list[float]
    n: int
    mean: float
    halfwidth95: float
    target_halfwidth: float
    reached: bool          # half-width <= target (False: stopped by the cap)


def sample_until_precise(draw: Callable[[int], float], target_halfwidth: float, *, min_seeds: int = 3,
                         max_seeds: int = 12) -> PrecisionRun:
    """Call draw(seed) for seeds 0, 1, ... in batches given by seeds_to_add until it says 0."""
    vals: list[float] = []
    while True:
        k = seeds_to_add(vals, target_halfwidth, min_seeds=min_seeds, max_seeds=max_seeds)
        if k == 0:
            break
        vals += [float(draw(len(vals) + i)) for i in range(k)]
    hw = mean_halfwidth95(vals)
    return PrecisionRun(values=vals, n=len(vals), mean=float(np.mean(vals)), halfwidth95=hw,
                        target_halfwidth=target_halfwidth, reached=bool(hw <= target_halfwidth))


# ----------------------------------------------------------------------------- least squares
class LinearFit(BaseModel):
    """Ordinary least squares y = X b: coefficients, their standard errors and dof."""

    model_config = ConfigDict(extra="forbid")
    coef: list[float]
    se: list[float]
    dof: int
    residual_sd: float


def ols(X, y) -> LinearFit:
    """Least squares with the classical (homoscedastic) standard errors s^2 (X'X)^-1."""
    X = np.asarray(X, float)
    y = np.asarray(y, float)
    n, p = X.shape
    if n <= p:
        raise InputError("least squares", f"{n} rows", f"needs more rows than the {p} coefficients")
    if np.linalg.matrix_rank(X) < p:
        raise InputError("least squares", f"{n} rows", "the design is singular (too few distinct x values)")
    b, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ b
    dof = n - p
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.inv(X.T @ X)
    return LinearFit(coef=[float(v) for v in b], se=[float(math.sqrt(max(v, 0.0))) for v in np.diag(cov)],
                     dof=dof, residual_sd=math.sqrt(s2))


class Slope(BaseModel):
    """A slope with its 95 % interval (Student t, n - p degrees of freedom)."""

    model_config = ConfigDict(extra="forbid")
    slope: float
    ci95_low: float
    ci95_high: float
    se: float
    dof: int
    n: int
    resolved: bool                 # the interval excludes 0
    intercept: Optional[float] = None


def slope_with_interval(coef: float, se: float, dof: int, n: int, intercept: float | None = None) -> Slope:
    h = student_t_975(dof) * se
    return Slope(slope=coef, ci95_low=coef - h, ci95_high=coef + h, se=se, dof=dof, n=n,
                 resolved=bool(coef - h > 0 or coef + h < 0), intercept=intercept)


def fit_slope(x: Sequence[float], y: Sequence[float]) -> Slope:
    """Slope of y against x by least squares with its 95 % t interval (n - 2 dof)."""
    x = np.asarray(x, float)
    X = np.column_stack([np.ones_like(x), x])
    f = ols(X, y)
    return slope_with_interval(f.coef[1], f.se[1], f.dof, len(x), intercept=f.coef[0])


def fit_slope_difference(x_a, y_a, x_b, y_b) -> Slope:
    """Slope of group b minus slope of group a, from one least-squares fit with an interaction
    (y = c0 + c1 x + c2 I_b + c3 x I_b; common residual variance; n - 4 dof)."""
    x = np.r_[np.asarray(x_a, float), np.asarray(x_b, float)]
    y = np.r_[np.asarray(y_a, float), np.asarray(y_b, float)]
    ib = np.r_[np.zeros(len(x_a)), np.ones(len(x_b))]
    f = ols(np.column_stack([np.ones_like(x), x, ib, x * ib]), y)
    return slope_with_interval(f.coef[3], f.se[3], f.dof, len(x))


def fit_offset(y_a, y_b) -> Slope:
    """Mean of group b minus mean of group a with its 95 % interval (pooled variance, n - 2 dof),
    written as the 'slope' of y on the group indicator."""
    y = np.r_[np.asarray(y_a, float), np.asarray(y_b, float)]
    ib = np.r_[np.zeros(len(y_a)), np.ones(len(y_b))]
    f = ols(np.column_stack([np.ones_like(y), ib]), y)
    return slope_with_interval(f.coef[1], f.se[1], f.dof, len(y), intercept=f.coef[0])
