"""The report's spreading statistics: rho_bulk,DEM against the measured density, the trends
with their intervals, the bootstrap shares (from plain study.json data)."""

from pbfwindow.stats import fit_slope
from pbfwindow.study.report import _spreading_statistics_section


def test_statistics_section_shows_bulk_density_trends_and_shares(fake_bulk_density):
    bd = fake_bulk_density("peek", 0).model_dump()
    fit = fit_slope([0.10, 0.12, 0.14, 0.10, 0.12, 0.14], [0.50, 0.52, 0.55, 0.51, 0.53, 0.54]).model_dump()
    trends = {"trends": [{"name": "density_vs_thickness", "material": "peek", "x": "layer_thickness_mm",
                          "y": "density_mean_g_cm3", "fixed": {"speed_m_s": 0.2}, "expected_sign": 1, "fit": fit,
                          "agrees": True, "reference": None, "reason": None},
                         {"name": "density_vs_speed", "material": "peek", "x": "speed_m_s", "y": "density_mean_g_cm3",
                          "fixed": {}, "expected_sign": -1, "fit": None, "agrees": None, "reference": None,
                          "reason": "needs >= 2 values"}],
              "optimal": [{"material": "peek", "speed_m_s": 0.2, "optimal_thickness_mm": 0.12, "resamples": 400,
                           "shares": {"0.12": 0.7, "0.14": 0.3}, "modal_share": 0.7}]}
    html = _spreading_statistics_section({"bulk_density": bd, "trends": trends, "files": {},
                                          "seeds_per_point": {"u0.2_t0.1": 3, "u0.2_t0.12": 5}})
    assert "rho_bulk,DEM (g/cm³)" in html and "0.7000" in html and "0.4157" in html
    assert "density_vs_thickness" in html and f"{fit['ci95_low']:.4g}" in html
    assert "needs &gt;= 2 values" in html or "needs >= 2 values" in html
    assert "0.12: 0.70, 0.14: 0.30" in html and "Seeds per point" in html
