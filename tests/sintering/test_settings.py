"""The sintering and mechanics settings are checked records: every number finite and in range."""

import pytest

from pbfwindow.errors import InputError
from pbfwindow.sintering.mechanics.history import MechanicsSettings
from pbfwindow.sintering.track import SinteringSettings


@pytest.mark.parametrize("kw, field", [({"porosity": float("nan")}, "porosity"),
                                       ({"dT_tol_K": float("inf")}, "dT_tol_K"),
                                       ({"track_length_m": "long"}, "track length"),
                                       ({"dwell_s": -1.0}, "dwell"),
                                       ({"no_such_setting": 1.0}, "no_such_setting")])
def test_bad_sintering_settings_name_their_field(kw, field):
    with pytest.raises(InputError, match=field):
        SinteringSettings(**kw)


def test_settings_round_trip_through_model_dump():
    s = SinteringSettings(mesh="converged", porosity=0.6, spot_radius_m=0.25e-3)
    assert SinteringSettings(**s.model_dump()) == s
    assert s.spot_diameter_mm == pytest.approx(0.5, rel=1e-15)
    m = MechanicsSettings(cooling_ms=(300.0, 200.0, 200.0), snapshot_fractions=(1.0, 0.5))
    assert m.cooling_ms == (200.0, 300.0) and m.snapshot_fractions == (0.5, 1.0)
    assert MechanicsSettings(**m.model_dump()) == m


@pytest.mark.parametrize("kw, field", [({"crop_margin_elements": 2.5}, "crop_margin_elements"),
                                       ({"crop_margin_elements": 0}, "crop_margin_elements"),
                                       ({"rtol": float("nan")}, "rtol"),
                                       ({"cooled_C": -300.0}, "cooled_C"),
                                       ({"snapshot_fractions": (0.5, 1.5)}, "snapshot_fractions")])
def test_bad_mechanics_settings_name_their_field(kw, field):
    with pytest.raises(InputError, match=field):
        MechanicsSettings(**kw)
