"""VTU output of the thermal fields for ParaView (z up: depth is written as -z)."""

from __future__ import annotations

import meshio
import numpy as np

from ...io import atomic_path
from .solver import ThermalResult


def write_vtu(res: ThermalResult, path) -> None:
    pts = res.mesh.points().copy()
    pts[:, 2] *= -1.0
    cells = [("hexahedron", res.mesh.hexahedra())]
    data = {"temperature_C": res.T_C.ravel(), "peak_temperature_C": res.T_peak_C.ravel(),
            "consolidation": res.consolidation.ravel(),
            "melted": (res.T_peak_C.ravel() > res.props.melt_end_C).astype(np.float64)}
    with atomic_path(path) as tmp:
        meshio.write(str(tmp), meshio.Mesh(pts, cells, point_data=data), file_format="vtu")
