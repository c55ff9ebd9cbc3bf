"""Melt pool metrics from the peak-temperature field (METHOD 3.5).

A node belongs to the melt pool if its peak temperature exceeded the melt end
(383.5 C for PEEK).  In each cross-section normal to the track over the steady
part (default: the track minus 0.7 mm, ~2.3 spot radii, at each end, where
the spot's Gaussian tail has fully passed) the isotherm positions are found by
linear interpolation of the nodal peak temperature between neighbouring nodes,
which is the finite-element field itself along element edges, so w and d are
resolved below the mesh size:

* width w: the largest extent across the track of the melted region, over the depth rows;
* depth d: the largest depth of the melted region, over the columns (from the surface to
  the bottom of the melted run that starts at the column's first melted node: the top
  node on a homogeneous bed; below a bare patch of a mapped layer, the powder under it);
* HAZ: one-sided width of the band between the melt boundary and the outer
  threshold (default melt onset, 351 C): (w_outer - w) / 2;
* T_max: the peak temperature in the section.
Values are averaged over the steady sections; their min, max and SD are kept
(the variation along the track matters on heterogeneous beds), and, given the
layer thickness t, the shares of the steady track with d < t (lack of fusion)
and d > 2 t (over-sintering).
Melt pool length: the extent along the track, on the top surface centreline, of
material above the melt end at the moment the spot passes mid-track.

`MeltPoolRow` is one row of a melt-pool table (melt_pools.csv, the sweep's result,
the input of the laser window): the track's (P, v), E_P and pool in mm and C.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np
from pydantic import ConfigDict, Field, ValidationInfo, field_validator
from pydantic_core import PydanticCustomError

from ..errors import InputError
from ..schema import Cell, Number, Record
from .laser import SPOT_DIAMETER_MM, energy_density_J_mm2
from .thermal.solver import ThermalResult

#: The columns of a melt-pool table that the laser window fits (METHOD 4); a table read
#: from a file may leave energy_density_J_mm2 (computed from P, v) and haz_mm empty.
MELT_POOL_COLUMNS = ("power_W", "speed_mm_s", "energy_density_J_mm2", "width_mm", "depth_mm",
                     "peak_temperature_C", "haz_mm")
#: melt_pools.csv: those, the pool's variation along the track and the track's cost.
MELT_POOLS_CSV_COLUMNS = MELT_POOL_COLUMNS + (
    "length_mm", "depth_sd_mm", "width_sd_mm", "depth_min_mm", "depth_max_mm", "width_min_mm",
    "width_max_mm", "lack_of_fusion_fraction", "over_sintering_fraction", "nodes", "time_steps", "wall_s")
# a given energy_density_J_mm2 may differ from P / (Phi v) by rounding, not more
E_CONSISTENCY_RTOL = 0.05


def _run_extent(coord: np.ndarray, f: np.ndarray, level: float, centre: int):
    """Interpolated [lo, hi] of the contiguous run of f > level that contains index centre."""
    n = len(f)
    if f[centre] <= level:
        return None
    a = centre
    while a > 0 and f[a - 1] > level:
        a -= 1
    b = centre
    while b < n - 1 and f[b + 1] > level:
        b += 1
    lo = coord[a] if a == 0 else coord[a - 1] + (level - f[a - 1]) / (f[a] - f[a - 1]) * (coord[a] - coord[a - 1])
    hi = coord[b] if b == n - 1 else coord[b] + (f[b] - level) / (f[b] - f[b + 1]) * (coord[b + 1] - coord[b])
    return lo, hi, (a == 0 or b == n - 1)


def section_extents(y: np.ndarray, z: np.ndarray, F: np.ndarray, level: float, j0: int):
    """(width, depth) of the region F > level in one (y, z) section, interpolated; 0 if none."""
    width = 0.0
    for k in range(F.shape[1]):
        jc = j0 if F[j0, k] > level else int(np.argmax(F[:, k]))
        e = _run_extent(y, F[:, k], level, jc)
        if e is not None:
            width = max(width, e[1] - e[0])
    depth = 0.0
    for j in range(F.shape[0]):
        # from the first melted node of the column: 0 on a homogeneous bed; deeper under a
        # bare spot of a heterogeneous bed, whose near-empty top cells take no energy
        top = int(np.argmax(F[j, :] > level))
        e = _run_extent(z, F[j, :], level, top)
        if e is not None:
            depth = max(depth, e[1])
    return width, depth


@dataclass
class MeltPool:
    width_m: float
    depth_m: float
    peak_temperature_C: float
    haz_m: float
    length_m: float
    width_sd_m: float
    depth_sd_m: float
    width_min_m: float
    width_max_m: float
    depth_min_m: float
    depth_max_m: float
    sections: int
    length_truncated: bool
    depth_truncated: bool
    width_truncated: bool
    lack_of_fusion_fraction: float = float("nan")   # share of steady sections with d < t
    over_sintering_fraction: float = float("nan")   # share with d > 2 t (NaN: t not given)

    def to_dict(self):
        return asdict(self)


def melt_pool_metrics(res: ThermalResult, *, segment: int = 0, melt_C: float | None = None,
                      outer_C: float | None = None, end_margin_m: float = 0.7e-3,
                      layer_thickness_m: float | None = None) -> MeltPool:
    """Melt pool figures of one straight pass along x of the scan path.

    layer_thickness_m: also the fractions of the steady track where d < t (lack of
    fusion) and d > 2 t (over-sintering).
    """
    seg = res.path.segments[segment]
    if not seg.along_x:
        raise InputError("segment", segment, "melt pool metrics need a pass along x")
    melt = res.props.melt_end_C if melt_C is None else float(melt_C)
    outer = res.props.melt_onset_C if outer_C is None else float(outer_C)
    if not outer < melt:
        raise InputError("HAZ outer threshold (C)", outer, f"must be below the melt threshold {melt}")
    x, y, z = res.mesh.x, res.mesh.y, res.mesh.z
    xa, xb = sorted((seg.x0, seg.x1))
    sel = np.nonzero((x >= xa + end_margin_m) & (x <= xb - end_margin_m))[0]
    if len(sel) < 3:
        raise InputError("track length (m)", xb - xa,
                         f"must exceed 2 x {end_margin_m} m plus 3 mesh cells to have a steady part")
    j0 = int(np.argmin(np.abs(y - seg.y0)))
    W, D, H, Tm = [], [], [], []
    for i in sel:
        F = res.T_peak_C[i]
        w, d = section_extents(y, z, F, melt, j0)
        wo, _ = section_extents(y, z, F, outer, j0)
        W.append(w)
        D.append(d)
        H.append(0.5 * (wo - w))
        Tm.append(F.max())
    W, D, H, Tm = map(np.asarray, (W, D, H, Tm))
    lof = ovs = float("nan")
    if layer_thickness_m is not None:
        tl = float(layer_thickness_m)
        if not tl > 0:
            raise InputError("layer thickness (m)", layer_thickness_m, "must be > 0")
        lof, ovs = float(np.mean(D < tl)), float(np.mean(D > 2.0 * tl))
    # length at the mid-track snapshot, if recorded
    length, trunc = float("nan"), False
    t_mid = res.path.start_times_s[segment] + 0.5 * seg.duration_s
    snap = res.snapshots.get(t_mid)
    if snap is not None:
        xs = seg.x0 + 0.5 * (seg.x1 - seg.x0)
        ic = int(np.argmin(np.abs(x - xs)))
        row = snap[:, j0, 0]
        ic = ic if row[ic] > melt else int(np.argmax(row))
        e = _run_extent(x, row, melt, ic)
        if e is not None:
            length = e[1] - e[0]
            trunc = bool(e[0] <= xa + 1e-12 or e[1] >= xb - 1e-12 or e[2])
        else:
            length = 0.0
    return MeltPool(width_m=float(W.mean()), depth_m=float(D.mean()), peak_temperature_C=float(Tm.mean()),
                    haz_m=float(H.mean()), length_m=float(length), width_sd_m=float(W.std()),
                    depth_sd_m=float(D.std()), width_min_m=float(W.min()), width_max_m=float(W.max()),
                    depth_min_m=float(D.min()), depth_max_m=float(D.max()), sections=len(sel),
                    length_truncated=trunc, depth_truncated=bool(D.max() >= z[-1] - 1e-12),
                    width_truncated=bool(W.max() >= y[-1] - y[0] - 1e-12),
                    lack_of_fusion_fraction=lof, over_sintering_fraction=ovs)


class MeltPoolRow(Record):
    """One row of a melt-pool table: a track's (P, v), E_P and melt pool (mm, C).

    A table read from a file may leave energy_density_J_mm2 empty (it is then
    P / (Phi v), Phi from the validation context "spot_diameter_mm", default 0.6 mm;
    a given one must agree with it within 5 %) and haz_mm empty (no HAZ).  The other
    fields are the sweep's: the pool's variation along the track, the fractions not
    fused through / over-sintered, and the track's cost.  Other columns are ignored.
    """

    model_config = ConfigDict(extra="ignore")

    power_W: Number(gt=0)
    speed_mm_s: Number(gt=0)
    energy_density_J_mm2: Cell(gt=0) = Field(None, validate_default=True)
    width_mm: Number(ge=0)
    depth_mm: Number(ge=0)
    peak_temperature_C: Number()
    haz_mm: Cell(ge=0) = None
    length_mm: Cell(ge=0) = None
    depth_sd_mm: Cell(ge=0) = None
    width_sd_mm: Cell(ge=0) = None
    depth_min_mm: Cell(ge=0) = None
    depth_max_mm: Cell(ge=0) = None
    width_min_mm: Cell(ge=0) = None
    width_max_mm: Cell(ge=0) = None
    lack_of_fusion_fraction: Cell(ge=0, le=1) = None
    over_sintering_fraction: Cell(ge=0, le=1) = None
    nodes: Optional[int] = None
    time_steps: Optional[int] = None
    wall_s: Cell(ge=0) = None
    energy_imbalance: Cell() = None

    @field_validator("energy_density_J_mm2", mode="after")
    @classmethod
    def _energy_density_of_P_and_v(cls, e, info: ValidationInfo):
        p, v = info.data.get("power_W"), info.data.get("speed_mm_s")
        if p is None or v is None:           # their own errors are the ones to report
            return e
        phi = (info.context or {}).get("spot_diameter_mm", SPOT_DIAMETER_MM)
        e_pv = energy_density_J_mm2(p, v, phi)
        if e is None:
            return e_pv
        if abs(e - e_pv) > E_CONSISTENCY_RTOL * e_pv:
            raise PydanticCustomError(
                "energy_density", "must equal power_W / (spot_diameter_mm * speed_mm_s) = {e:.6g} "
                "within {tol:.0%} (spot diameter {phi} mm)", {"e": e_pv, "tol": E_CONSISTENCY_RTOL, "phi": phi})
        return e


def melt_pool_rows(rows, spot_diameter_mm: float = SPOT_DIAMETER_MM) -> list[MeltPoolRow]:
    """A melt-pool table (mappings or MeltPoolRows) as checked rows, E_P filled in from P, v."""
    if isinstance(rows, Mapping) or not isinstance(rows, Sequence) or isinstance(rows, (str, bytes)):
        raise InputError("melt pool rows", type(rows).__name__, "must be a list of row mappings")
    ctx = {"spot_diameter_mm": spot_diameter_mm}
    out = []
    for i, row in enumerate(rows):
        data = row.model_dump() if isinstance(row, MeltPoolRow) else row
        if not isinstance(data, Mapping):
            raise InputError(f"melt pool row {i}", row, "must be a mapping of column -> value")
        out.append(MeltPoolRow.model_validate(data, where=f"melt pool row {i} column ", context=ctx))
    return out


def melt_pool_row(power_W, speed_mm_s, mp: MeltPool, spot_diameter_mm: float, **cost) -> MeltPoolRow:
    """The melt-pool table row of one track (units of the table: mm, W, mm/s, J/mm^2);
    `cost`: nodes, time_steps, wall_s, energy_imbalance of its thermal run."""
    data = dict(
        power_W=float(power_W), speed_mm_s=float(speed_mm_s),
        energy_density_J_mm2=energy_density_J_mm2(power_W, speed_mm_s, spot_diameter_mm),
        width_mm=mp.width_m * 1e3, depth_mm=mp.depth_m * 1e3,
        peak_temperature_C=mp.peak_temperature_C, haz_mm=mp.haz_m * 1e3,
        length_mm=mp.length_m * 1e3, depth_sd_mm=mp.depth_sd_m * 1e3, width_sd_mm=mp.width_sd_m * 1e3,
        depth_min_mm=mp.depth_min_m * 1e3, depth_max_mm=mp.depth_max_m * 1e3,
        width_min_mm=mp.width_min_m * 1e3, width_max_mm=mp.width_max_m * 1e3,
        lack_of_fusion_fraction=mp.lack_of_fusion_fraction, over_sintering_fraction=mp.over_sintering_fraction,
        **cost)
    return MeltPoolRow.model_validate(data, context={"spot_diameter_mm": spot_diameter_mm})
