"""Seeds by precision inside the spreading study runner (tiny coarse runs: the orchestration)."""

import pytest

from pbfwindow.spreading.study import run_spreading_study


def test_seeds_are_added_until_the_target_or_the_cap(tmp_path, coarse_material, tiny_case, loose_criteria):
    kw = dict(design="thickness", seeds=2, speeds_m_s=[0.4], thicknesses_mm=[0.15], case=tiny_case,
              criteria=loose_criteria, scheduler=None, progress=False, bulk_density_kg_m3=None,
              bootstrap_resamples=20)
    # an unreachable target: the point runs up to the cap, the added seeds are real runs
    capped = run_spreading_study(coarse_material, out_dir=tmp_path / "a", target_halfwidth_g_cm3=1e-9,
                                 max_seeds=4, **kw)
    assert capped.seeds_per_point == {"u0.4_t0.15": 4}
    assert sorted(r["seed"] for r in capped.rows) == [0, 1, 2, 3]
    assert len({r["density_mean_g_cm3"] for r in capped.rows}) == 4
    # a loose target is met by the first seeds: nothing is added (another case in the same
    # folder: --overwrite; the point store stays, so the first two seeds are reused)
    loose = run_spreading_study(coarse_material, out_dir=tmp_path / "a", target_halfwidth_g_cm3=10.0,
                                max_seeds=4, overwrite=True, **kw)
    assert loose.seeds_per_point == {"u0.4_t0.15": 2} and len(loose.rows) == 2
    assert loose.reused == 2


def test_bulk_density_is_simulated_once_per_material_and_cached(tmp_path, monkeypatch, fake_bulk_density):
    import pbfwindow.spreading.study as study
    calls = []

    def counting(material, seed, settings=None, progress=False):
        calls.append(settings)
        return fake_bulk_density(material, seed, settings)

    monkeypatch.setattr(study, "simulated_bulk_density", counting)
    case = {"shear_modulus_Pa": 5e7, "particles": 10}
    a = study.study_bulk_density("peek", tmp_path, "simulate", case, None, False)
    b = study.study_bulk_density("peek", tmp_path, "simulate", case, None, False)
    assert len(calls) == 1 and a == b and (tmp_path / "bulk_density_peek.json").is_file()
    assert calls[0].shear_modulus_Pa == 5e7          # the study's particle model
    study.study_bulk_density("peek", tmp_path, "simulate", case, {"drop_height_m": 0.01}, False)
    assert len(calls) == 2                           # other settings: measured again
    # blends get the study's fibre coarse-graining
    study.study_bulk_density("peek-cf30", tmp_path, "simulate", {}, None, False)
    assert calls[-1].fibre_coarse_grain == study.STUDY_FIBRE_COARSE_GRAIN
    # and, without a modulus in the case, the cup's particles are as soft as the runs' (PEEK's
    # [dem] 1e8 Pa is above the study's ceiling)
    runs_g = study.study_cases("peek-cf30", [(0.2, 0.12)], 1, {})[0]["shear_modulus_Pa"]
    assert calls[-1].shear_modulus_Pa == runs_g == study.STUDY_SHEAR_MODULUS_PA
    # a user's coarse-graining reaches the runs and the cup alike; spheres get none
    study.study_bulk_density("peek-cf30", tmp_path, "simulate", {"fibre_coarse_grain": 2.0}, None, False)
    runs_cg = study.study_cases("peek-cf30", [(0.2, 0.12)], 1, {"fibre_coarse_grain": 2.0})[0]["fibre_coarse_grain"]
    assert calls[-1].fibre_coarse_grain == runs_cg == 2.0
    assert "fibre_coarse_grain" not in study.study_cases("peek", [(0.2, 0.12)], 1, {})[0]
    assert study.study_bulk_density("peek", tmp_path, 700.0, case, None, False) is None
    assert study.with_relative_density([{"density_mean_g_cm3": 0.35}], 700.0)[0]["relative_density"] == 0.5
