"""The far faces do not matter: a domain twice as large gives the same melt pool."""

import pytest

from pbfwindow.sintering.melt_pool import melt_pool_metrics
from pbfwindow.sintering.track import SinteringSettings, beam_of
from pbfwindow.sintering.thermal import BedProperties, build_mesh, simulate, single_track


@pytest.mark.parametrize("P,v", [(25.0, 2.0), (16.0, 1.0)])
def test_margin_doubled(peek, P, v):
    s = SinteringSettings(mesh="reference")   # the margin does not depend on the fine mesh
    beam = beam_of(peek, s)
    props = BedProperties.from_material(peek)
    path = single_track(P, v, 2.4e-3)
    out = []
    for margin in (0.6e-3, 1.2e-3):
        mesh = build_mesh(path.bbox, s.mesh, beam.spot_radius_m, s.layer_thickness_m,
                          beam.attenuation_per_m, margin_m=margin)
        out.append(melt_pool_metrics(simulate(props, path, beam, mesh, preheat_C=330.0)))
    a, b = out
    assert b.depth_m == pytest.approx(a.depth_m, rel=0.005)
    assert b.width_m == pytest.approx(a.width_m, rel=0.005)
    assert b.peak_temperature_C == pytest.approx(a.peak_temperature_C, abs=0.5)
    assert b.haz_m == pytest.approx(a.haz_m, rel=0.01)
