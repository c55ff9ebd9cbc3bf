"""Mesh convergence: halving the 'converged' fine mesh changes d and w by less than 5 %."""

import pytest

from pbfwindow.sintering.track import SinteringSettings, simulate_track


@pytest.mark.slow
def test_halving_converged_mesh(peek):
    base = SinteringSettings(mesh="converged", track_length_m=1.8e-3)
    half = SinteringSettings(mesh=tuple(s / 2 for s in base.mesh), track_length_m=1.8e-3)
    a, _ = simulate_track(peek, 20.0, 3000.0, base)
    b, _ = simulate_track(peek, 20.0, 3000.0, half)
    assert b.depth_m == pytest.approx(a.depth_m, rel=0.05)
    assert b.width_m == pytest.approx(a.width_m, rel=0.05)
    assert b.peak_temperature_C - 330 == pytest.approx(a.peak_temperature_C - 330, rel=0.05)


def test_reference_mesh_underestimates_surface_peak(peek):
    """The coarse z spacing of the reference mesh averages the steep Beer-Lambert
    profile over the top element: its peak is lower than the converged one."""
    ref, _ = simulate_track(peek, 25.0, 2000.0, SinteringSettings(mesh="reference", track_length_m=1.8e-3))
    conv, _ = simulate_track(peek, 25.0, 2000.0, SinteringSettings(mesh="converged", track_length_m=1.8e-3))
    assert conv.peak_temperature_C > ref.peak_temperature_C + 5.0
