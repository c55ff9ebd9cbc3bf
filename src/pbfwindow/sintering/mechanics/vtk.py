"""VTU output of a mechanical state for ParaView (z up: the depth axis is flipped).

Flipping z (z_up = -depth) is a reflection: u_z, and the xz and yz shear
components of the tensors, change sign.  Tensors are written as 9-component
(row-major 3x3) cell arrays, which ParaView shows as tensors.
"""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from ...io import atomic_path
from ..thermal.mesh import Mesh
from .elastic import ElasticProperties
from .solver import MechanicalState


def _tensor9(v: np.ndarray) -> np.ndarray:
    """Voigt (n, 6) xx yy zz xy yz xz in depth axes -> (n, 9) in z-up axes."""
    xx, yy, zz, xy, yz, xz = (v[:, i] for i in range(6))
    yz, xz = -yz, -xz
    return np.column_stack([xx, xy, xz, xy, yy, yz, xz, yz, zz])


def write_vtu(mesh: Mesh, state: MechanicalState, path, props: ElasticProperties | None = None) -> Path:
    pts = mesh.points().copy()
    pts[:, 2] *= -1.0
    u = state.displacement_m.copy()
    u[:, 2] *= -1.0
    dist = state.distortion_m.copy()
    dist[:, 2] *= -1.0
    point_data = {"displacement_m": u, "distortion_m": dist, "temperature_C": state.temperature_C}
    cell = {"stress_Pa": _tensor9(state.stress_Pa), "strain": _tensor9(state.strain),
            "thermal_strain": _tensor9(state.thermal_strain), "von_mises_Pa": state.von_mises_Pa,
            "stress_bearing": state.active.astype(np.float64)}
    if props is not None:
        cell["yield_ratio"] = state.von_mises_Pa / props.yield_stress_Pa
    m = meshio.Mesh(pts, [("hexahedron", mesh.hexahedra())], point_data=point_data,
                    cell_data={k: [np.ascontiguousarray(v)] for k, v in cell.items()})
    with atomic_path(path) as tmp:
        meshio.write(str(tmp), m, file_format="vtu")
    return Path(path)
