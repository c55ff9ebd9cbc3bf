"""The stress history of a thermal run: thermal result of a track -> residual stress after cooling.

(The thermal runs that feed it, and the stress of a window's operating points, are
driven from pbfwindow.sintering.track: thermal_for_mechanics, run_mechanics_for_track,
mechanics_for_window.)

Which elements bear stress at a step (the soft-element / element-birth scheme):
an element is consolidated when all its nodes melted through (phi = 1; the
thermal model keeps phi, which never decreases) and it has solidified when its
mean temperature is back below the solidification temperature (the melt onset
by default: the reference model has no crystallisation kinetics).  It is then
born stress-free at that solidification temperature.  Powder (phi < 1) and
melt (T above it) stay soft.

The steps of the history: the thermal snapshots taken during the scan (each
node counts as melted from the first snapshot in which it is seen above the
melt onset), the end of the thermal run, and the end of cooling: the bed
uniform at `cooled_C` (the preheat by default: the part lies in the heated bed;
pass e.g. 20 C for the part cooled to room temperature after the build).  The
cooling between the end of the thermal run and the uniform state is not
resolved: material that solidifies in it is born in the last step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Annotated, Optional

import numpy as np
from pydantic import AfterValidator, Field, field_validator

from ...errors import InputError
from ...materials import Material, load_material
from ...schema import Number, Record
from ..thermal.mesh import Mesh
from ..thermal.solver import ThermalResult
from .elastic import ElasticProperties
from .solver import (
    BOUNDARIES,
    MechanicalState,
    _element_nodes,
    crop_box,
    solve_history,
    summary,
)


def _sorted_set(values: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(sorted(set(values)))


class MechanicsSettings(Record):
    """The options of a stress history: support, soft elements, birth, steps, cropping, solver."""

    boundary: str = "bottom"                        # see solver.boundary_dofs
    soft_ratio: Number(gt=0, le=1) = 1e-6           # stiffness of powder and melt / solid
    solidification_C: Number(ge=-273.15, le=3000, optional=True) = None  # None: the material's melt onset
    cooled_C: Number(ge=-273.15, le=3000, optional=True) = None          # None: the preheat (uniform bed)
    consolidated_min: Number(gt=0, le=1) = 1.0      # element phi (mean of its nodes) that counts as consolidated
    # of the scan time: stress steps during the scan
    snapshot_fractions: Annotated[tuple[Number(gt=0, le=1), ...], AfterValidator(_sorted_set)] = (0.5, 1.0)
    # after the scan (ms): stress steps while it solidifies
    cooling_ms: Annotated[tuple[Number(gt=0, le=1e4), ...], AfterValidator(_sorted_set)] = (
        200.0, 300.0, 400.0, 500.0, 700.0)
    crop_margin_elements: Optional[int] = Field(2, ge=1)  # the stress-bearing box + this many soft layers; None: whole mesh
    rtol: Number(gt=0, le=1e-3) = 1e-8              # CG relative residual

    @field_validator("boundary")
    @classmethod
    def _known_boundary(cls, b):
        if b not in BOUNDARIES:
            raise InputError("boundary", b, f"must be one of {list(BOUNDARIES)}")
        return b


def element_mean(mesh: Mesh, nodal: np.ndarray) -> np.ndarray:
    """Mean of a nodal field over each element's 8 nodes (n_el,)."""
    return np.asarray(nodal, dtype=float).reshape(-1)[_element_nodes(mesh)].mean(axis=1)


@dataclass
class TrackMechanics:
    states: list[MechanicalState]
    summaries: list[dict]
    settings: MechanicsSettings
    props: ElasticProperties
    mesh: Mesh
    wall_s: float
    warnings: list[str] = field(default_factory=list)

    @property
    def final(self) -> MechanicalState:
        return self.states[-1]

    def report(self) -> dict:
        """JSON-ready: settings, the end-of-cooling summary and every step's summary."""
        return {"settings": self.settings.model_dump(), "after_cooling": self.summaries[-1],
                "steps": self.summaries, "wall_s": self.wall_s, "warnings": list(self.warnings),
                "yield_stress_MPa": self.props.yield_stress_Pa * 1e-6,
                "n_nodes": self.mesh.n_nodes, "n_elements": self.mesh.n_elements}


def mechanics_from_thermal(res: ThermalResult, material: Material | str,
                           settings: MechanicsSettings | None = None, *,
                           props: ElasticProperties | None = None, progress=None) -> TrackMechanics:
    """Stress history of a thermal run (its snapshots, its end, the cooled bed)."""
    t0 = time.perf_counter()
    material = load_material(material) if isinstance(material, str) else material
    s = settings or MechanicsSettings()
    props = props or ElasticProperties.from_material(material)
    mesh = res.mesh
    onset = res.props.melt_onset_C
    T_sol = onset if s.solidification_C is None else s.solidification_C
    T_cool = res.preheat_C if s.cooled_C is None else s.cooled_C
    phi_final = np.asarray(res.consolidation, dtype=float)
    if phi_final.shape != mesh.shape:
        raise InputError("consolidation shape", phi_final.shape, f"must match the mesh {mesh.shape}")
    fields, labels, times, phis = [], [], [], []
    seen = np.zeros(mesh.shape, dtype=bool)
    for t in sorted(res.snapshots):
        T = np.asarray(res.snapshots[t])
        if T.shape != mesh.shape:
            raise InputError(f"snapshot at {t} s shape", T.shape, f"must match the mesh {mesh.shape}")
        seen |= T >= onset
        fields.append(T)
        phase = "scan" if t <= res.path.end_time_s * (1 + 1e-9) else "cooling"
        labels.append(f"{phase} t={t * 1e3:.4g} ms")
        times.append(float(t))
        phis.append(np.where(seen, phi_final, 0.0))
    if not times or abs(res.end_time_s - times[-1]) > 1e-9 * max(res.end_time_s, 1e-30):
        fields.append(np.asarray(res.T_C))        # (a snapshot at the end time is the same field)
        labels.append(f"end of thermal run t={res.end_time_s * 1e3:.4g} ms")
        times.append(float(res.end_time_s))
        phis.append(phi_final)
    fields.append(np.full(mesh.shape, float(T_cool)))
    labels.append(f"cooled to {T_cool:g} C")
    times.append(None)
    phis.append(phi_final)
    def actives_on(msh, flds, phs):
        return [(element_mean(msh, ph) >= s.consolidated_min - 1e-12) & (element_mean(msh, T) < T_sol)
                for T, ph in zip(flds, phs)]

    actives = actives_on(mesh, fields, phis)
    if s.crop_margin_elements is not None:
        sl, mesh = crop_box(mesh, np.logical_or.reduce(actives), s.crop_margin_elements)
        fields = [np.ascontiguousarray(T[sl]) for T in fields]
        phis = [np.ascontiguousarray(ph[sl]) for ph in phis]
        actives = actives_on(mesh, fields, phis)
    states = solve_history(mesh, props, fields, actives, T_sol, boundary=s.boundary,
                           soft_ratio=s.soft_ratio, labels=labels, times_s=times, rtol=s.rtol,
                           progress=progress)
    sums = [summary(mesh, st, props) for st in states]
    warn = []
    n_final = int(states[-1].active.sum())
    n_late = n_final - (int(states[-2].active.sum()) if len(states) > 1 else 0)
    if n_final and n_late > 0.1 * n_final:
        warn.append(f"{n_late} of {n_final} stress-bearing elements solidified after the thermal run ended "
                    f"(t = {res.end_time_s:.3g} s) and were born at once in the cooled step: the stress "
                    f"history is truncated there (the thermal run stops when no node still heats up)")
    sums[-1]["born_in_cooled_step"] = n_late
    return TrackMechanics(states, sums, s, props, mesh, time.perf_counter() - t0, warn)
