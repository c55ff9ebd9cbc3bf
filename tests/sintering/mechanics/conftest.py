import numpy as np
import pytest

from pbfwindow.sintering.mechanics import ElasticProperties
from pbfwindow.sintering.thermal.mesh import Mesh

#: the analytic cases' material: PEEK's E and nu, a constant alpha (tests repeat these numbers)
E, NU, ALPHA = 3.6e9, 0.38, 5.0e-5


@pytest.fixture(scope="session")
def const_props():
    """PEEK's E and nu with a constant alpha: the analytic cases."""
    return ElasticProperties(E, NU, 107e6, np.array([0.0]), np.array([ALPHA]))


def _box_mesh(lx, ly, lz, nx, ny, nz, graded=False):
    x, y, z = np.linspace(0, lx, nx + 1), np.linspace(0, ly, ny + 1), np.linspace(0, lz, nz + 1)
    if graded:  # non-uniform spacings exercise the element-size bookkeeping
        x = lx * (np.linspace(0, 1, nx + 1) ** 1.3)
        z = lz * np.sqrt(np.linspace(0, 1, nz + 1))
    return Mesh(x=x, y=y, z=z, fine_spacing_m=(lx / nx, ly / ny, lz / nz))


@pytest.fixture(scope="session")
def box_mesh():
    """Builder of a box mesh (lx, ly, lz, nx, ny, nz, graded=False)."""
    return _box_mesh
