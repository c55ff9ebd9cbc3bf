"""Hatched tracks and contour passes: geometry, energy, and overlap of neighbouring tracks."""

import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.sintering.thermal import Beam, BedProperties, build_mesh, contour_pass, hatched_tracks, simulate


def test_hatched_tracks_layout():
    p = hatched_tracks(20.0, 3.0, 0.2e-3, n_tracks=3, length_m=1.0e-3)
    ys = [s.y0 for s in p.segments]
    assert ys == pytest.approx([-0.2e-3, 0.0, 0.2e-3])
    assert [s.x0 for s in p.segments] == [0.0, 1.0e-3, 0.0]  # serpentine
    assert p.end_time_s == pytest.approx(3 * 1.0e-3 / 3.0)


def test_contour_offset():
    p = contour_pass(20.0, 3.0, (0.0, 2e-3), (0.0, 1e-3), beam_offset_m=0.25e-3)
    assert p.bbox == pytest.approx((0.25e-3, 1.75e-3, 0.25e-3, 0.75e-3))
    assert len(p.segments) == 4
    with pytest.raises(InputError, match="beam offset"):
        contour_pass(20.0, 3.0, (0.0, 2e-3), (0.0, 1e-3), beam_offset_m=0.6e-3)


def test_hatching_fuses_tracks_when_h_below_w(peek):
    """Two tracks at h < w leave no unmelted strip between them; at h >> w they do."""
    props = BedProperties.from_material(peek)
    beam = Beam(0.3e-3, peek.optics.attenuation_per_m, peek.optics.absorptivity)
    out = {}
    for h in (0.3e-3, 0.9e-3):
        path = hatched_tracks(25.0, 2.0, h, n_tracks=2, length_m=1.2e-3)
        mesh = build_mesh(path.bbox, (40e-6, 40e-6, 50e-6), 0.3e-3, 0.13e-3, beam.attenuation_per_m)
        res = simulate(props, path, beam, mesh, preheat_C=330.0)
        assert abs(res.energy["relative_imbalance"]) < 1e-9
        i = np.argmin(abs(mesh.x - 0.6e-3))
        j = np.argmin(abs(mesh.y))  # midway between the tracks
        out[h] = res.T_peak_C[i, j, 0]
    assert out[0.3e-3] > peek.thermal.melt_end_C
    assert out[0.9e-3] < peek.thermal.melt_end_C


def test_contour_pass_runs_along_y(peek):
    props = BedProperties.from_material(peek)
    beam = Beam(0.3e-3, peek.optics.attenuation_per_m, 1.0)
    path = contour_pass(20.0, 3.0, (0.0, 1.6e-3), (0.0, 1.6e-3), 0.25e-3)
    mesh = build_mesh(path.bbox, (30e-6, 30e-6, 50e-6), 0.3e-3, 0.13e-3, beam.attenuation_per_m)
    res = simulate(props, path, beam, mesh, preheat_C=330.0)
    assert abs(res.energy["relative_imbalance"]) < 1e-9
    # the four sides are melted alike: mid-points of the x and y passes
    i0, i1 = np.argmin(abs(mesh.x - 0.8e-3)), np.argmin(abs(mesh.x - 0.25e-3))
    j0, j1 = np.argmin(abs(mesh.y - 0.25e-3)), np.argmin(abs(mesh.y - 0.8e-3))
    assert res.T_peak_C[i0, j0, 0] == pytest.approx(res.T_peak_C[i1, j1, 0], abs=3.0)
