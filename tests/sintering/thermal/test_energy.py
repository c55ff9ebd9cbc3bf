"""Energy balance: delivered laser energy = stored heat + top losses."""

import numpy as np
import pytest

from pbfwindow.materials import Table
from pbfwindow.sintering.track import SinteringSettings, simulate_track
from pbfwindow.sintering.thermal import BedProperties, Beam, build_mesh, simulate, single_track
from pbfwindow.sintering.thermal.source import depth_profile, step_loads


def test_balance_full_model(peek):
    """Consolidation, T-dependent k, radiation + convection: balance to 1e-9 and source to 1 %."""
    P, v = 25.0, 2000.0
    mp, res = simulate_track(peek, P, v, SinteringSettings(dwell_s=1e-3, mesh="reference"))
    e = res.energy
    assert abs(e["imbalance_J"]) < 1e-9 * e["delivered_J"]
    assert e["top_loss_J"] > 0
    nominal = peek.optics.absorptivity * P * 2.4e-3 / (v * 1e-3)
    assert e["delivered_J"] == pytest.approx(nominal, rel=0.01)
    assert e["stored_J"] + e["top_loss_J"] == pytest.approx(nominal, rel=0.01)


def test_balance_with_cp_table(peek):
    th = peek.thermal.model_copy(update={"specific_heat_J_kgK": Table(
        temperature_C=[20.0, 330.0, 383.5, 600.0], value=[1100.0, 2000.0, 2600.0, 2800.0])})
    props = BedProperties.from_material(peek.model_copy(update={"thermal": th}))
    beam = Beam(0.3e-3, 8600.0, 1.0)
    path = single_track(20.0, 3.0, 1.8e-3)
    mesh = build_mesh(path.bbox, (30e-6, 30e-6, 50e-6), 0.3e-3, 0.13e-3, 8600.0)
    res = simulate(props, path, beam, mesh, preheat_C=330.0)
    assert abs(res.energy["relative_imbalance"]) < 1e-9
    # the stored heat recomputed from the temperature field through the c_p table agrees
    from pbfwindow.sintering.thermal.solver import _nodal_sizes
    vol = np.einsum("i,j,k->ijk", *(_nodal_sizes(c) for c in (mesh.x, mesh.y, mesh.z)))
    stored = float(np.sum((props.enthalpy(res.T_C) - props.enthalpy(330.0)) * vol))
    assert stored == pytest.approx(res.energy["stored_J"], rel=1e-4)


def test_source_energy_independent_of_step():
    """Exact time integration: the energy of [0, T] is the same in 1 or 37 steps."""
    beam = Beam(0.3e-3, 8600.0, 0.9)
    path = single_track(20.0, 3.0, 2.4e-3)
    mesh = build_mesh(path.bbox, (30e-6, 30e-6, 50e-6), 0.3e-3, 0.13e-3, 8600.0)
    Ez = depth_profile(mesh.z, beam)

    def energy(n):
        ts = np.linspace(0, path.end_time_s, n + 1)
        field = np.zeros((len(mesh.x), len(mesh.y)))
        for a, b in zip(ts[:-1], ts[1:]):
            loads, _ = step_loads(path, beam, mesh.x, mesh.y, a, b)
            for ex, ey in loads:
                field += np.outer(ex, ey)
        return field * Ez.sum()

    one, many = energy(1), energy(37)
    np.testing.assert_allclose(many, one, rtol=1e-9, atol=1e-12 * one.max())
    nominal = 0.9 * 20.0 * path.end_time_s
    assert one.sum() == pytest.approx(nominal, rel=2e-3)
