"""Mesh convergence of the peak von Mises stress of a single solidified track (CI-sized)."""

import numpy as np

from pbfwindow.sintering.mechanics import ElasticProperties, solve_history
from pbfwindow.sintering.thermal.mesh import Mesh


def _track_peak(h):
    """A 0.6 x 0.2 x 0.1 mm bead born stress-free at 351 C in soft powder, then a cross-track gradient."""
    props = ElasticProperties(3.6e9, 0.38, 107e6, np.array([213.3, 213.4]), np.array([4.7e-5, 9.4e-5]))
    x = np.arange(0.0, 0.7e-3 + 1e-12, 2 * h)
    y = np.arange(0.0, 0.3e-3 + 1e-12, h)
    z = np.arange(0.0, 0.15e-3 + 1e-12, h)
    m = Mesh(x=x, y=y, z=z, fine_spacing_m=(2 * h, h, h))
    xc = 0.5 * (x[1:] + x[:-1])
    yc = 0.5 * (y[1:] + y[:-1])
    zc = 0.5 * (z[1:] + z[:-1])
    X, Y, Z = np.meshgrid(xc, yc, zc, indexing="ij")
    bead = (np.abs(X - 0.35e-3) < 0.3e-3) & (np.abs(Y - 0.15e-3) < 0.1e-3) & (Z < 0.1e-3)
    P = m.points()
    T = 330.0 + 40.0 * np.exp(-((P[:, 1] - 0.15e-3) ** 2 + P[:, 2] ** 2) / (0.1e-3) ** 2)
    st = solve_history(m, props, [T], [bead.ravel()], 351.0, boundary="bottom")[0]
    return float(st.von_mises_Pa[st.active].max()), st


def test_peak_von_mises_converges_with_the_mesh():
    peaks = [_track_peak(h)[0] for h in (25e-6, 12.5e-6, 6.25e-6)]
    d1, d2 = abs(peaks[1] - peaks[0]), abs(peaks[2] - peaks[1])
    order = np.log2(d1 / d2)                       # observed order of convergence
    assert 0.7 < order < 2.5, peaks                # differences shrink at a steady rate
    richardson_err = d2 / (2.0 ** order - 1.0)     # estimated error of the finest mesh
    assert richardson_err / peaks[2] < 0.15, peaks
    # a stress of the thermal scale E alpha dT (~ 3.6e9 * 9.4e-5 * 21 K ~ 7 MPa), not round-off
    assert 1e6 < peaks[2] < 3.6e9 * 9.4e-5 * 61.0
