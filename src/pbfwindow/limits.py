"""Resource bounds: the cost of a run (steps, nodes, particles, bytes) is estimated before
anything is allocated or looped over, and refused when it exceeds a bound.

Every bound has a default sized for one workstation and can be raised (or lowered) with
its environment variable; the refusal names it:

=================  ===========================  ==========  ==========================================
bound              environment variable         default     what it bounds
=================  ===========================  ==========  ==========================================
dem_steps          PBFWINDOW_MAX_DEM_STEPS      50 000 000  time steps of one DEM spreading run
particles          PBFWINDOW_MAX_PARTICLES      5 000 000   spheres/bodies of one DEM run (pile, base)
mesh_nodes         PBFWINDOW_MAX_MESH_NODES     4 000 000   nodes of one thermal track mesh (~0.7 GB)
thermal_steps      PBFWINDOW_MAX_THERMAL_STEPS  2 000 000   time steps of one thermal track
npz_bytes          PBFWINDOW_MAX_NPZ_BYTES      2 GiB       uncompressed size of an npz file read
workers            PBFWINDOW_MAX_WORKERS        256         --workers of a Dask LocalCluster
=================  ===========================  ==========  ==========================================
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from .errors import InputError


@dataclass(frozen=True)
class Bound:
    env: str
    default: float
    unit: str


BOUNDS = {
    "dem_steps": Bound("PBFWINDOW_MAX_DEM_STEPS", 50_000_000, "time steps"),
    "particles": Bound("PBFWINDOW_MAX_PARTICLES", 5_000_000, "particles"),
    "mesh_nodes": Bound("PBFWINDOW_MAX_MESH_NODES", 4_000_000, "mesh nodes"),
    "thermal_steps": Bound("PBFWINDOW_MAX_THERMAL_STEPS", 2_000_000, "time steps"),
    "npz_bytes": Bound("PBFWINDOW_MAX_NPZ_BYTES", 2 * 1024**3, "bytes"),
    "workers": Bound("PBFWINDOW_MAX_WORKERS", 256, "workers"),
}


def bound(name: str) -> float:
    """The bound `name` (see the module doc): its environment variable, else the default."""
    b = BOUNDS[name]
    text = os.environ.get(b.env, "").strip()
    if not text:
        return float(b.default)
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not v > 0 or v == float("inf"):
        raise InputError(f"${b.env}", text, "must be a finite number > 0")
    return v


def check(name: str, estimate: float, field: str, value, why: str = "") -> None:
    """Raise InputError (naming field and value) when `estimate` exceeds the bound `name`."""
    limit = bound(name)
    if not estimate <= limit:   # NaN counts as too much
        b = BOUNDS[name]
        reason = f" ({why})" if why else ""
        raise InputError(field, value, f"needs about {estimate:.3g} {b.unit}{reason}, above the bound "
                                       f"{limit:.3g} (set ${b.env} to allow more)")
