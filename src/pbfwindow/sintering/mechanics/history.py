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
from dataclasses import asdict, dataclass, field

import numpy as np

from ...errors import InputError, require_range
from ...materials import Material, load_material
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


@dataclass
class MechanicsSettings:
    boundary: str = "bottom"               # see solver.boundary_dofs
    soft_ratio: float = 1e-6               # stiffness of powder and melt / solid
    solidification_C: float | None = None  # None: the material's melt onset
    cooled_C: float | None = None          # None: the preheat (uniform bed after cooling)
    consolidated_min: float = 1.0          # element phi (mean of its nodes) that counts as consolidated
    snapshot_fractions: tuple[float, ...] = (0.5, 1.0)   # of the scan time: stress steps during the scan
    cooling_ms: tuple[float, ...] = (200.0, 300.0, 400.0, 500.0, 700.0)  # after the scan: stress steps while it solidifies
    crop_margin_elements: int | None = 2   # solve on the stress-bearing box + this many soft layers; None: whole mesh
    rtol: float = 1e-8                     # CG relative residual

    def __post_init__(self):
        if self.boundary not in BOUNDARIES:
            raise InputError("boundary", self.boundary, f"must be one of {list(BOUNDARIES)}")
        require_range("soft_ratio", self.soft_ratio, 0.0, 1.0, lo_open=True)
        require_range("consolidated_min", self.consolidated_min, 0.0, 1.0, lo_open=True)
        require_range("rtol", self.rtol, 0.0, 1e-3, lo_open=True)
        fr = tuple(float(f) for f in self.snapshot_fractions)
        for f in fr:
            require_range("snapshot fraction", f, 0.0, 1.0, lo_open=True)
        self.snapshot_fractions = tuple(sorted(set(fr)))
        cm = tuple(float(c) for c in self.cooling_ms)
        for c in cm:
            require_range("cooling time (ms)", c, 0.0, 1e4, lo_open=True)
        self.cooling_ms = tuple(sorted(set(cm)))
        if self.crop_margin_elements is not None:
            if int(self.crop_margin_elements) != self.crop_margin_elements or self.crop_margin_elements < 1:
                raise InputError("crop_margin_elements", self.crop_margin_elements, "must be an integer >= 1 or None")
            self.crop_margin_elements = int(self.crop_margin_elements)
        for name in ("solidification_C", "cooled_C"):
            v = getattr(self, name)
            if v is not None:
                setattr(self, name, require_range(name, v, -273.15, 3000.0))

    def to_dict(self):
        return asdict(self)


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
        return {"settings": self.settings.to_dict(), "after_cooling": self.summaries[-1],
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
