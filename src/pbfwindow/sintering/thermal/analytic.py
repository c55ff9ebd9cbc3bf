"""Closed-form reference: the moving Gaussian + Beer-Lambert source in a
semi-infinite body with constant properties and an adiabatic surface.

Used to verify the FEM solver (tests/sintering/thermal/test_thermal_analytic.py) and as a cheap
sanity estimate beside the full model.  Superposition of instantaneous
deposits: the Gaussian spot (variance r^2/4 per axis) widens to variance
r^2/4 + 2 alpha s after a time s; the exponential in depth diffuses with its
image about the surface (adiabatic), which has the closed form

    int_0^inf beta e^(-beta z') [g(z - z') + g(z + z')] dz'
      = beta/2 e^(beta^2 alpha s) [e^(-beta z) erfc((2 beta alpha s - z) / (2 sqrt(alpha s)))
                                  + e^(beta z) erfc((2 beta alpha s + z) / (2 sqrt(alpha s)))],

evaluated with erfcx so that it stays finite.  The remaining time integral is
done by adaptive quadrature.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import quad
from scipy.special import erfc, erfcx


def _depth_factor(z, s, alpha, beta):
    if s <= 0.0:
        return beta * np.exp(-beta * z)
    q = np.sqrt(alpha * s)
    a1 = beta * q - z / (2 * q)
    a2 = beta * q + z / (2 * q)
    g = np.exp(-z * z / (4 * alpha * s))
    t1 = erfcx(a1) * g if a1 > 0 else np.exp(beta * beta * alpha * s - beta * z) * erfc(a1)
    t2 = erfcx(a2) * g
    return 0.5 * beta * (t1 + t2)


def temperature_rise(x, y, z, t, *, power_W, speed_m_s, spot_radius_m, attenuation_per_m,
                     absorptivity, conductivity_W_mK, volumetric_heat_J_m3K,
                     x_start_m=0.0, y_track_m=0.0, t_off_s=np.inf):
    """Temperature rise (K) at (x, y, depth z) and time t for a pass along +x starting at t = 0."""
    alpha = conductivity_W_mK / volumetric_heat_J_m3K
    r, beta = spot_radius_m, attenuation_per_m
    sig2 = r * r / 4.0
    c0 = absorptivity * 2.0 * power_W / (np.pi * r * r) / volumetric_heat_J_m3K

    def integrand(tau):
        s = t - tau
        var = sig2 + 2 * alpha * s
        xs = x_start_m + speed_m_s * tau
        lat = sig2 / var * np.exp(-((x - xs) ** 2 + (y - y_track_m) ** 2) / (2 * var))
        return lat * _depth_factor(z, s, alpha, beta)

    t1 = min(t, t_off_s)
    # the integrand peaks when the spot passes x: split there for the quadrature
    tp = (x - x_start_m) / speed_m_s
    pts = [p for p in (tp,) if 0 < p < t1]
    val, _ = quad(integrand, 0.0, t1, points=pts or None, limit=400, epsabs=0, epsrel=1e-9)
    return c0 * val
