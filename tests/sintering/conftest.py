"""Fixtures shared by the sintering tests."""

import numpy as np
import pytest

from pbfwindow.sintering.thermal import Beam, BedProperties, single_track
from pbfwindow.sintering.thermal.mesh import Mesh
from pbfwindow.sintering.thermal.solver import ThermalResult


@pytest.fixture(scope="session")
def synthetic_thermal():
    """A factory of a small synthetic ThermalResult (the stress history's input)."""
    def synthetic_result(peek, shape_error=False):
        """A consolidated bead whose left half solidified before the end of the run."""
        x = np.arange(0.0, 0.9e-3 + 1e-12, 30e-6)
        y = np.arange(0.0, 0.45e-3 + 1e-12, 30e-6)
        z = np.arange(0.0, 0.2e-3 + 1e-12, 25e-6)
        mesh = Mesh(x=x, y=y, z=z, fine_spacing_m=(30e-6, 30e-6, 25e-6))
        X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
        bead = (X > 0.15e-3) & (X < 0.75e-3) & (np.abs(Y - 0.225e-3) < 0.1e-3) & (Z < 0.08e-3)
        phi = bead.astype(float)
        hot = 330.0 + 70.0 * np.exp(-((Y - 0.225e-3) ** 2 + Z ** 2) / (0.12e-3) ** 2)
        end = np.where(X < 0.45e-3, 330.0 + 0.25 * (hot - 330.0), hot - 10.0)   # left half below 351 C
        snaps = {1e-4: np.where(bead, 420.0, hot)}
        if shape_error:
            snaps = {1e-4: np.zeros((3, 3, 3))}
        props = BedProperties.from_material(peek)
        return ThermalResult(mesh=mesh, path=single_track(20.0, 3.0, 0.6e-3), beam=Beam(0.3e-3, 8608.0, 1.0),
                             props=props, preheat_C=330.0, T_C=end, T_peak_C=np.maximum(end, 420.0 * bead),
                             consolidation=phi, steps=1, rejected_steps=0, end_time_s=2e-4, wall_s=0.0,
                             energy={}, snapshots=snaps)

    return synthetic_result
