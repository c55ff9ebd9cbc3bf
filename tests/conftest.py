"""A coarse, soft test powder: the same physics with big particles and a low modulus,
so that a whole spreading study runs in seconds (orchestration tests, not physics)."""

from importlib import resources

import pytest


@pytest.fixture(scope="session")
def coarse_material(tmp_path_factory):
    text = (resources.files("pbfwindow.materials") / "data" / "peek.toml").read_text()
    for old, new in [('key = "peek"', 'key = "coarse-peek"'),
                     ("d10_um = 23.884", "d10_um = 110.0"), ("d50_um = 46.702", "d50_um = 140.0"),
                     ("d90_um = 84.546", "d90_um = 180.0"),
                     ("shear_modulus_Pa = 1.0e8\npoisson_ratio = 0.38", "shear_modulus_Pa = 1.0e7\npoisson_ratio = 0.38")]:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("mat") / "coarse-peek.toml"
    path.write_text(text)
    return str(path)


@pytest.fixture(scope="session")
def tiny_case():
    return {"particles": 40, "bed_length_m": 1.6e-3, "bed_width_m": 0.6e-3, "base_thickness_m": 0.2e-3,
            "settle_time_s": 0.6e-3, "final_settle_time_s": 0.1e-3, "snapshots": 0, "time_step_safety": 0.3}


@pytest.fixture(scope="session")
def loose_criteria():
    """Criteria every tiny test layer passes (the orchestration, not the physics, is tested)."""
    return {"density_tolerance_fraction": 0.99, "sd_tolerance_fraction": 100.0,
            "sq_max_fraction_of_d50": 10.0, "sq_max_fraction_of_thickness": 100.0, "max_bare_fraction": 1.0,
            "max_bare_patch_fraction": 1.0}


@pytest.fixture(scope="session")
def fake_bulk_density():
    """A stand-in for spreading.bulk_density.simulated_bulk_density: a known result, no pour
    (rho = 700 + 10 seed kg/m3)."""
    import pbfwindow.spreading.bulk_density as bd

    def fake_result(material, seed, settings=None, progress=False):
        st = settings if isinstance(settings, bd.BulkDensitySettings) else bd.BulkDensitySettings(**(settings or {}))
        rho = 700.0 + 10.0 * seed
        return bd.BulkDensityResult(
            material="peek", seed=seed, density_kg_m3=rho, density_g_cm3=rho / 1000, packing_fraction=rho / 1300,
            tap_density_g_cm3=0.4157, ratio_to_tap=rho / 415.7, spheres=2000, bodies=2000, wall_spheres=500,
            mass_in_box_kg=1e-9, box_m=(0, 1, 0, 1, 0, 1), surface_p5_m=1.0, overburden_Pa=1.0, iso60_overburden_Pa=100.0,
            profile_z_m=[0.1, 0.2], profile_packing=[0.5, 0.54], impact_speed_m_s=0.7, time_step_s=1e-8, steps=10,
            simulated_time_s=1e-7, kinetic_energy_per_body_J=0.0, median_speed_m_s=0.0, settled=True,
            particles_lost=0, wall_s=0.1, settings=st)

    return fake_result
