"""PSD sampling reproduces the volume-based D10/D50/D90."""

import numpy as np
import pytest

from pbfwindow.spreading.dem.psd import fit_psd, volume_quantiles
from pbfwindow.errors import InputError


@pytest.mark.parametrize("d, n, tol90", [((23.884, 46.702, 84.546), 300_000, 0.02),
                                         ((6.39, 13.433, 77.043), 6_000_000, 0.10)])
def test_sampled_set_reproduces_volume_quantiles(d, n, tol90):
    """PEEK and CF.  The CF volume D90 rests on a few very rare long fibres by number
    (sigma_hi ~ 1.4), so even 6e6 samples only pin it to ~10 %; D10/D50 to 2 %."""
    psd = fit_psd(*(x * 1e-6 for x in d))
    assert np.allclose([psd.volume_quantile(q) * 1e6 for q in (0.1, 0.5, 0.9)], d, rtol=1e-6)
    sample = psd.sample(n, np.random.default_rng(0))
    got = volume_quantiles(sample) * 1e6
    assert np.allclose(got[:2], d[:2], rtol=0.02), got
    assert abs(got[2] - d[2]) / d[2] < tol90, got
    # number-based median is far below the volume median (many fines by number)
    assert np.median(sample) * 1e6 < 0.75 * d[1]
    # mean volume formula agrees with the sample
    assert abs(psd.mean_volume_m3() - np.mean(np.pi / 6 * sample**3)) / psd.mean_volume_m3() < 0.03


def test_truncation_bounds_the_sample():
    psd = fit_psd(23.884e-6, 46.702e-6, 84.546e-6, truncation=(0.05, 0.98))
    s = psd.sample(10000, np.random.default_rng(1))
    assert s.min() >= psd.d_min_m and s.max() <= psd.d_max_m


def test_bad_psd_is_refused():
    with pytest.raises(InputError):
        fit_psd(50e-6, 40e-6, 90e-6)
    with pytest.raises(InputError):
        fit_psd(20e-6, 40e-6, 90e-6, truncation=(0.2, 0.99))
