"""Transient heat conduction of the moving laser: explicit enthalpy stepping.

Why explicit: the powder's diffusivity is ~1e-7 m^2/s, so the conduction
stability limit of the fine mesh (~1e-4 s) is far longer than the time the
spot needs to cross a few elements.  Accuracy, not stability, sets the step.

Step control:
* stability: dt <= 0.9 * 2 / lambda_max with a Gershgorin bound of C^-1 K at the
  largest conductivity and smallest heat capacity of the tables, plus the
  linearised radiation + convection of the top face;
* accuracy: the largest nodal temperature change of a step is kept near
  `dT_tol_K` (default 10 K); a step that changes a node by more than twice that
  is rejected and retried at half the step; the next step grows or shrinks by
  the ratio, at most x2;
* the source is integrated exactly in time over each step (see source.py), so
  the delivered energy does not depend on the step size;
* bounds from METHOD 3.4: first step 1e-2 of the step time (the scan duration),
  minimum step 1e-5 of it.
Energy is conserved exactly: nodal enthalpy changes by delivered energy minus
conduction and top losses; `ThermalResult.energy` reports the balance.
The run goes on after the scan until no node above `watch_C` still raises its
peak temperature (the melt pool and HAZ stopped growing) and every requested
snapshot is taken, or until `dwell_max_s`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ...errors import InputError
from ...limits import bound
from . import kernels
from .bed import BedField
from .mesh import Mesh
from .properties import BedProperties
from .source import Beam, ScanPath, depth_profile, step_loads


@dataclass
class ThermalResult:
    mesh: Mesh
    path: ScanPath
    beam: Beam
    props: BedProperties
    preheat_C: float
    T_C: np.ndarray            # final temperature field (nx, ny, nz)
    T_peak_C: np.ndarray       # peak temperature over the run
    consolidation: np.ndarray  # phi in [0, 1]
    steps: int
    rejected_steps: int
    end_time_s: float
    wall_s: float
    energy: dict               # delivered, stored, top_loss, imbalance (J)
    snapshots: dict = field(default_factory=dict)   # time -> top-surface T along the centreline etc.
    converged_dwell: bool = True


def _nodal_sizes(c: np.ndarray) -> np.ndarray:
    h = np.diff(c)
    v = np.zeros(len(c))
    v[:-1] += 0.5 * h
    v[1:] += 0.5 * h
    return v


def simulate(props: BedProperties, path: ScanPath, beam: Beam, mesh: Mesh, *,
             preheat_C: float, ambient_C: float | None = None, dT_tol_K: float = 10.0,
             watch_C: float | None = None, dwell_max_s: float | None = None,
             bed: BedField | None = None,
             snapshot_times_s: tuple[float, ...] = (), progress=None,
             max_steps: int | None = None) -> ThermalResult:
    """Run the scan path over the bed from a uniform preheat; return fields and bookkeeping.

    bed: the heterogeneous solid-fraction field (thermal/bed.py, pbfwindow.coupling.mapping);
    None is the homogeneous bed of porosity props.porosity.
    """
    if dT_tol_K <= 0:
        raise InputError("dT_tol_K", dT_tol_K, "must be > 0")
    t_wall = time.perf_counter()
    Tamb = preheat_C if ambient_C is None else float(ambient_C)
    watch = props.melt_onset_C if watch_C is None else float(watch_C)
    nx, ny, nz = mesh.shape
    x, y, z = mesh.x, mesh.y, mesh.z
    vx, vy, vz = _nodal_sizes(x), _nodal_sizes(y), _nodal_sizes(z)
    Tg0 = float(props.T_grid_C[0])
    dTg = float(props.T_grid_C[1] - props.T_grid_C[0])
    hgrid, ksg = props.h_grid_J_m3, props.ksolid_grid_W_mK
    eps_sigma = props.emissivity * kernels.SIGMA_SB
    if bed is None:  # homogeneous: the uniform arrays, exactly today's relations
        s_ref = 1.0 - props.porosity
        sfield = np.full((nx - 1, ny - 1, nz - 1), s_ref)
        kdfield = np.ones_like(sfield)
        cap = np.ones((nx, ny, nz))
        Ez = np.ascontiguousarray(np.broadcast_to(depth_profile(z, beam), (nx, ny, nz)))
    else:
        if not isinstance(bed, BedField):
            raise InputError("bed", type(bed).__name__, "must be a BedField or None")
        bed.check_mesh(mesh)
        if abs(bed.reference_solid_fraction - (1.0 - props.porosity)) > 1e-12:
            raise InputError("bed reference solid fraction", bed.reference_solid_fraction,
                             f"must equal 1 - porosity of the bed properties = {1.0 - props.porosity}")
        sfield, kdfield = bed.solid_fraction, bed.dense_factor()
        cap = bed.node_capacity(mesh)
        Ez = bed.depth_profiles(mesh, beam)
    cinv = np.ascontiguousarray(1.0 / cap)
    Ez_col = Ez.sum(axis=2)   # energy per unit (Ex Ey) of every column: the delivered-energy tally

    T = np.full((nx, ny, nz), float(preheat_C))
    h = cap * float(props.enthalpy(preheat_C))
    h0 = h.copy()
    Tpeak = T.copy()
    phi = np.clip((T - props.melt_onset_C) / (props.melt_end_C - props.melt_onset_C), 0.0, 1.0)
    h_new, T_new = np.empty_like(h), np.empty_like(T)
    eflux = np.zeros((nx - 1, ny - 1, nz - 1, 8))
    dTmax_i, loss_i, rising_i = np.zeros(nx), np.zeros(nx), np.zeros(nx, dtype=np.int64)

    # stability bound (hottest plausible surface for the radiation term)
    T_hot = max(3.0 * props.melt_end_C, 2000.0) + kernels.KELVIN
    top_coeff = 4.0 * eps_sigma * T_hot**3 + props.convection_W_m2K
    k_bound = np.ascontiguousarray(props.k_max_W_mK * np.maximum(sfield, kdfield))
    rate = kernels.gershgorin_rate(x, y, z, k_bound, props.rho_powder_kg_m3 * props.cp_min_J_kgK * cap, top_coeff)
    dt_stable = 0.9 * 2.0 / rate
    t_scan = path.end_time_s
    # a step never exceeds dt_stable: the scan alone needs t_scan / dt_stable steps, refused up front
    max_steps = int(bound("thermal_steps")) if max_steps is None else int(max_steps)
    if not t_scan / dt_stable <= max_steps:
        raise InputError("thermal track", f"{t_scan:.3g} s scan at a stable step of {dt_stable:.3g} s",
                         f"needs about {t_scan / dt_stable:.3g} time steps, above the bound {max_steps} "
                         "(a very slow scan or a very conductive material; set $PBFWINDOW_MAX_THERMAL_STEPS "
                         "to allow more)")
    dt_min, dt = 1e-5 * t_scan, min(1e-2 * t_scan, dt_stable)
    dwell_max = dwell_max_s if dwell_max_s is not None else max(2.0 * t_scan, 2e-3)
    t_end_max = t_scan + dwell_max

    t, steps, rejected, delivered, lost = 0.0, 0, 0, 0.0, 0.0
    snaps_pending = sorted({float(v) for v in snapshot_times_s if v > 0})
    snapshots = {}
    converged = False
    while steps < max_steps:
        if t >= t_scan:
            if rising_i.sum() == 0 and steps > 0 and not snaps_pending:
                converged = True
                break
            if t >= t_end_max:
                break
        dt = min(dt, dt_stable)
        if t < t_scan:
            dt = min(dt, t_scan - t) if t_scan - t > 1e-3 * dt else dt
        if snaps_pending and t < snaps_pending[0] < t + dt:
            dt = snaps_pending[0] - t
        loads, nominal = step_loads(path, beam, x, y, t, t + dt)
        if loads:
            Ex = np.ascontiguousarray(np.array([a for a, _ in loads]))
            Ey = np.ascontiguousarray(np.array([b for _, b in loads]))
        else:
            Ex, Ey = np.zeros((0, nx)), np.zeros((0, ny))
        kernels.element_pass(T, phi, x, y, z, Tg0, dTg, ksg, sfield, kdfield, eflux)
        kernels.node_pass(h, T, eflux, vx, vy, vz, dt, Ex, Ey, Ez, cinv, eps_sigma,
                          props.convection_W_m2K, Tamb, Tg0, dTg, hgrid, h_new, T_new, dTmax_i, loss_i)
        dTmax = float(dTmax_i.max())
        if dTmax > 2.0 * dT_tol_K and dt > 2.0 * dt_min:
            dt *= 0.5
            rejected += 1
            continue
        # accept
        delivered += sum(float(a @ Ez_col @ b) for a, b in loads)
        lost += float(loss_i.sum())
        h, h_new = h_new, h
        T, T_new = T_new, T
        kernels.commit_pass(T, Tpeak, phi, props.melt_onset_C, props.melt_end_C, watch, rising_i)
        t += dt
        steps += 1
        while snaps_pending and snaps_pending[0] <= t * (1 + 1e-9) + 1e-15:
            snapshots[snaps_pending.pop(0)] = T.copy()
        if progress is not None:
            progress(min(t, t_scan) / t_scan)
        ratio = dT_tol_K / max(dTmax, 1e-12)
        dt = max(dt_min, dt * min(2.0, max(0.5, ratio)))
    else:
        raise InputError("max_steps", max_steps, "was reached before the run finished; raise it "
                         "($PBFWINDOW_MAX_THERMAL_STEPS) or coarsen the time-step tolerance")

    stored = float(np.sum((h - h0) * vx[:, None, None] * vy[None, :, None] * vz[None, None, :]))
    energy = {"delivered_J": delivered, "stored_J": stored, "top_loss_J": lost,
              "imbalance_J": delivered - stored - lost,
              "relative_imbalance": (delivered - stored - lost) / delivered if delivered else 0.0}
    return ThermalResult(mesh=mesh, path=path, beam=beam, props=props, preheat_C=float(preheat_C),
                         T_C=T, T_peak_C=Tpeak, consolidation=phi, steps=steps, rejected_steps=rejected,
                         end_time_s=t, wall_s=time.perf_counter() - t_wall, energy=energy,
                         snapshots=snapshots, converged_dwell=converged)
