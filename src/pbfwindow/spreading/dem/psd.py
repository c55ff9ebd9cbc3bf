"""Particle size distributions fitted to volume-based D10/D50/D90.

Laser diffraction reports quantiles of the *volume* distribution.  We use a
two-piece log-normal in the volume distribution: ln D is normal with spread
sigma_lo below the median and sigma_hi above it (each half holds half of the
volume), so all three quantiles are matched exactly, where a plain log-normal
(two parameters for three numbers) misses them by a few per cent.  The
distribution is truncated at volume quantiles (q_lo, q_hi), and (mu, sigma_lo,
sigma_hi) are solved so that the *truncated* distribution has the measured
D10/D50/D90.

Volume to number (Hatch-Choate per piece): a volume density
exp(-(x-mu)^2 / 2 s^2) in x = ln D becomes, divided by D^3 = e^{3x}, a normal of
the same s centred at mu - 3 s^2, restricted to the same half-line.  Diameters
are drawn by number from this mixture of two truncated normals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.special import ndtr, ndtri

from ...errors import InputError


class norm:  # noqa: N801
    """The four functions of scipy.stats.norm that the PSD uses, as scipy.stats computes them
    (its _norm_cdf/_sf/_ppf/_isf), without importing scipy.stats (seconds at start-up)."""

    cdf = staticmethod(ndtr)
    ppf = staticmethod(ndtri)

    @staticmethod
    def sf(x):
        return ndtr(-x)

    @staticmethod
    def isf(q):
        return -ndtri(q)


def _mass(a, b, c, s):
    """P(a < X < b) for X ~ N(c, s), accurate in both tails."""
    za, zb = (a - c) / s, (b - c) / s
    if za > 0.0:
        return norm.sf(za) - norm.sf(zb)
    return norm.cdf(zb) - norm.cdf(za)


@dataclass(frozen=True)
class PSD:
    """Two-piece log-normal (by volume) truncated to [d_min_m, d_max_m]."""

    mu: float            # ln of the untruncated volume median (m)
    sigma_lo: float
    sigma_hi: float
    d_min_m: float
    d_max_m: float

    # volume CDF of the untruncated two-piece distribution in x = ln D
    def _vcdf(self, x):
        s = self.sigma_lo if x < self.mu else self.sigma_hi
        return norm.cdf((x - self.mu) / s)

    def _vppf(self, p):
        s = self.sigma_lo if p < 0.5 else self.sigma_hi
        return self.mu + s * norm.ppf(p)

    def volume_quantile(self, q: float) -> float:
        """Diameter below which a fraction q of the truncated *volume* lies."""
        lo = self._vcdf(math.log(self.d_min_m))
        hi = self._vcdf(math.log(self.d_max_m))
        return math.exp(self._vppf(lo + q * (hi - lo)))

    def _pieces(self):
        """(weight, centre, sigma, x_lo, x_hi) of the two number-distribution pieces."""
        out = []
        xmin, xmax = math.log(self.d_min_m), math.log(self.d_max_m)
        for s, a, b in ((self.sigma_lo, xmin, min(self.mu, xmax)),
                        (self.sigma_hi, max(self.mu, xmin), xmax)):
            c = self.mu - 3.0 * s * s
            if b <= a:
                out.append((0.0, c, s, a, b))
                continue
            # volume amplitude 1/s (each half holds half the volume), times e^{-3x}
            w = math.exp(-3.0 * self.mu + 4.5 * s * s) * _mass(a, b, c, s)
            out.append((w, c, s, a, b))
        return out

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n diameters (m) drawn by number."""
        pcs = self._pieces()
        wsum = pcs[0][0] + pcs[1][0]
        u = rng.uniform(size=n)
        v = rng.uniform(size=n)
        out = np.empty(n)
        for k, (w, c, s, a, b) in enumerate(pcs):
            sel = (u < pcs[0][0] / wsum) if k == 0 else (u >= pcs[0][0] / wsum)
            if not sel.any():
                continue
            za, zb = (a - c) / s, (b - c) / s
            if za > 0.0:   # upper tail: survival functions keep the precision
                lo, hi = norm.sf(za), norm.sf(zb)
                out[sel] = np.exp(c + s * norm.isf(lo + v[sel] * (hi - lo)))
            else:
                lo, hi = norm.cdf(za), norm.cdf(zb)
                out[sel] = np.exp(c + s * norm.ppf(lo + v[sel] * (hi - lo)))
        return out

    def mean_volume_m3(self) -> float:
        """Number-mean sphere volume."""
        pcs = self._pieces()
        wsum = pcs[0][0] + pcs[1][0]
        m3 = 0.0
        for w, c, s, a, b in pcs:
            if w <= 0:
                continue
            z = _mass(a, b, c, s)
            e3 = math.exp(3 * c + 4.5 * s * s) * _mass(a - 3 * s * s, b - 3 * s * s, c, s) / z
            m3 += w / wsum * e3
        return math.pi / 6.0 * m3


def fit_psd(d10_m: float, d50_m: float, d90_m: float, truncation=(0.01, 0.99)) -> PSD:
    """Fit the truncated two-piece log-normal to volume-based D10/D50/D90 (metres).

    `truncation` = (q_lo, q_hi): volume quantiles of the untruncated fit where the
    distribution is cut; q_lo sets the smallest sphere and hence the time step.
    """
    for f, v in (("d10", d10_m), ("d50", d50_m), ("d90", d90_m)):
        if not (isinstance(v, (int, float)) and v > 0):
            raise InputError(f"psd {f}", v, "must be > 0")
    if not d10_m < d50_m < d90_m:
        raise InputError("psd", (d10_m, d50_m, d90_m), "needs D10 < D50 < D90")
    qlo, qhi = truncation
    if not (0.0 < qlo < 0.1 and 0.9 < qhi < 1.0):
        raise InputError("psd truncation", truncation, "needs 0 < q_lo < 0.1 and 0.9 < q_hi < 1")
    target = np.log([d10_m, d50_m, d90_m])
    z10 = norm.ppf(0.1)

    def make(p):
        mu, sl, sh = p[0], math.exp(p[1]), math.exp(p[2])
        return PSD(mu, sl, sh, math.exp(mu + sl * norm.ppf(qlo)), math.exp(mu + sh * norm.ppf(qhi)))

    def resid(p):
        d = make(p)
        return np.log([d.volume_quantile(0.1), d.volume_quantile(0.5),
                       d.volume_quantile(0.9)]) - target

    x0 = [target[1], math.log((target[1] - target[0]) / -z10), math.log((target[2] - target[1]) / -z10)]
    sol = least_squares(resid, x0=x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return make(sol.x)


def volume_quantiles(d: np.ndarray, qs=(0.1, 0.5, 0.9)) -> np.ndarray:
    """Volume-weighted quantiles of a set of diameters (what laser diffraction reports)."""
    d = np.sort(np.asarray(d, float))
    v = d**3
    c = np.cumsum(v) / v.sum()
    return np.interp(qs, c, d)
