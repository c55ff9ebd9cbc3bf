"""The sintering stage: one laser track -> melt pool, and sweeps of (P, v).

The bed is the homogeneous powder of METHOD 3 (porosity from the tap density,
or the one measured on the spread layer), preheated, scanned by one straight
track; the melt pool figures are taken over the steady part of the track at
the end of the scan (post-scan conduction deepens the pool further: see
docs/thermal.md).  The layer thickness sets the mesh depth and the window's
depth criteria.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ..errors import InputError, require_positive
from ..materials import Material, load_material
from .melt_pool import MeltPool, melt_pool_metrics
from .thermal import MESH_PRESETS, Beam, BedProperties, build_mesh, simulate, single_track
from .thermal.solver import ThermalResult

SPOT_DIAMETER_M = 0.6e-3

#: Default (P [W], v [mm/s]) points of the sweep (issue 2).
DEFAULT_POINTS = [(8, 4000), (8, 3000), (12, 3000), (20, 4000), (16, 3000), (20, 3000),
                  (32, 4000), (20, 2000), (25, 2000), (16, 1000)]


def parse_mesh(spec) -> tuple[float, float, float]:
    """'reference', 'converged' or 'dx,dy,dz' in mm -> spacings in metres."""
    if isinstance(spec, (tuple, list)):
        vals = tuple(float(v) for v in spec)
    elif str(spec) in MESH_PRESETS:
        return MESH_PRESETS[str(spec)]
    else:
        try:
            vals = tuple(float(v) * 1e-3 for v in str(spec).split(","))
        except ValueError:
            raise InputError("--mesh", spec, "must be 'reference', 'converged' or 'dx,dy,dz' in mm") from None
    if len(vals) != 3:
        raise InputError("--mesh", spec, "needs three sizes dx,dy,dz")
    for a, v in zip("xyz", vals):
        require_positive(f"mesh size d{a}", v)
    return vals


@dataclass
class SinterSettings:
    layer_thickness_m: float = 0.13e-3
    mesh: tuple[float, float, float] = MESH_PRESETS["reference"]
    spot_radius_m: float = 0.5 * SPOT_DIAMETER_M
    track_length_m: float = 2.4e-3
    porosity: float | None = None          # None: from the material's tap density
    preheat_C: float | None = None         # None: the material's preheat
    ambient_C: float | None = None         # None: the preheat (heated build chamber)
    haz_outer_C: float | None = None       # None: melt onset
    dT_tol_K: float = 10.0
    dwell_s: float = 0.0                   # extra cooling time after the scan

    def __post_init__(self):
        require_positive("layer thickness (m)", self.layer_thickness_m)
        require_positive("spot radius (m)", self.spot_radius_m)
        require_positive("track length (m)", self.track_length_m)
        self.mesh = parse_mesh(self.mesh)
        if self.porosity is not None and not 0.0 <= self.porosity < 1.0:
            raise InputError("porosity", self.porosity, "must lie in [0, 1)")
        if self.dwell_s < 0:
            raise InputError("dwell (s)", self.dwell_s, "must be >= 0")

    def to_dict(self):
        return asdict(self)


def beam_of(material: Material, settings: SinterSettings, attenuation_per_m=None, absorptivity=None) -> Beam:
    if material.optics is None and attenuation_per_m is None:
        raise InputError("material optics", material.key,
                         "has no calibrated attenuation; run `pbfwindow calibrate` and pass --calibration")
    beta = attenuation_per_m if attenuation_per_m is not None else material.optics.attenuation_per_m
    A = absorptivity if absorptivity is not None else material.optics.absorptivity
    return Beam(settings.spot_radius_m, float(beta), float(A))


def track_setup(material: Material, power_W: float, speed_mm_s: float, s: SinterSettings, *,
                attenuation_per_m=None, absorptivity=None, props: BedProperties | None = None):
    """(props, path, beam, mesh, preheat_C) of one straight track: the inputs of `simulate`."""
    P = require_positive("power_W", power_W)
    v = require_positive("speed_mm_s", speed_mm_s) * 1e-3
    beam = beam_of(material, s, attenuation_per_m, absorptivity)
    props = props or BedProperties.from_material(material, porosity=s.porosity)
    path = single_track(P, v, s.track_length_m)
    mesh = build_mesh(path.bbox, s.mesh, beam.spot_radius_m, s.layer_thickness_m, beam.attenuation_per_m)
    preheat = material.powder.preheat_C if s.preheat_C is None else s.preheat_C
    return props, path, beam, mesh, preheat


def simulate_track(material: Material | str, power_W: float, speed_mm_s: float,
                   settings: SinterSettings | None = None, *, attenuation_per_m=None,
                   absorptivity=None, props: BedProperties | None = None,
                   snapshot_times_s: tuple[float, ...] = (), dwell_s: float | None = None,
                   watch_C: float | None = None, bed=None, layer_state=None,
                   smoothing_m: float | None = None) -> tuple[MeltPool, ThermalResult]:
    """One straight track at (P, v): the melt pool and the full thermal result.

    bed: a BedField on this track's mesh (thermal/bed.py); or layer_state: a spread layer's
    ParticleState (or its .npz path), mapped onto the mesh by pbfwindow.coupling.mapping with the
    smoothing length smoothing_m (default the layer's D50).  Neither: the homogeneous bed.

    snapshot_times_s: extra times (s) at which the whole field is kept; the run goes on
    until the last one (bounded by dwell_s, default settings.dwell_s).
    """
    material = load_material(material) if isinstance(material, str) else material
    s = settings or SinterSettings()
    props, path, beam, mesh, preheat = track_setup(material, power_W, speed_mm_s, s,
                                                   attenuation_per_m=attenuation_per_m,
                                                   absorptivity=absorptivity, props=props)
    if layer_state is not None:
        if bed is not None:
            raise InputError("bed", "bed and layer_state", "give one of them, not both")
        from ..coupling.mapping import solid_fraction_field
        from ..particles import ParticleState
        st = layer_state if isinstance(layer_state, ParticleState) else ParticleState.load(layer_state)
        bed = solid_fraction_field(st, mesh, 1.0 - props.porosity, smoothing_m=smoothing_m)
    res = simulate(props, path, beam, mesh, preheat_C=preheat, ambient_C=s.ambient_C,
                   dT_tol_K=s.dT_tol_K, dwell_max_s=s.dwell_s if dwell_s is None else dwell_s,
                   watch_C=s.haz_outer_C if watch_C is None else watch_C,
                   snapshot_times_s=(0.5 * path.end_time_s,) + tuple(snapshot_times_s), bed=bed)
    return melt_pool_metrics(res, outer_C=s.haz_outer_C, layer_thickness_m=s.layer_thickness_m), res


def energy_density_J_mm2(power_W: float, speed_mm_s: float, spot_diameter_mm: float = 0.6) -> float:
    """Areal energy density E_P = P / (Phi v) (METHOD 4)."""
    return float(power_W) / (spot_diameter_mm * float(speed_mm_s))


MELT_POOL_COLUMNS = ["power_W", "speed_mm_s", "energy_density_J_mm2", "width_mm", "depth_mm",
                     "peak_temperature_C", "haz_mm"]


def melt_pool_row(power_W, speed_mm_s, mp: MeltPool, spot_diameter_mm: float) -> dict:
    return {"power_W": float(power_W), "speed_mm_s": float(speed_mm_s),
            "energy_density_J_mm2": energy_density_J_mm2(power_W, speed_mm_s, spot_diameter_mm),
            "width_mm": mp.width_m * 1e3, "depth_mm": mp.depth_m * 1e3,
            "peak_temperature_C": mp.peak_temperature_C, "haz_mm": mp.haz_m * 1e3,
            "length_mm": mp.length_m * 1e3, "depth_sd_mm": mp.depth_sd_m * 1e3,
            "width_sd_mm": mp.width_sd_m * 1e3,
            "depth_min_mm": mp.depth_min_m * 1e3, "depth_max_mm": mp.depth_max_m * 1e3,
            "width_min_mm": mp.width_min_m * 1e3, "width_max_mm": mp.width_max_m * 1e3,
            "lack_of_fusion_fraction": mp.lack_of_fusion_fraction,
            "over_sintering_fraction": mp.over_sintering_fraction}


def _track_task(task: dict) -> dict:
    """Sweep task (plain data in, plain data out: runs in-process or on a Dask worker)."""
    from ..materials import Material as _M
    material = _M.model_validate(task["material"])
    s = SinterSettings(**task["settings"])
    mp, res = simulate_track(material, task["power_W"], task["speed_mm_s"], s,
                             layer_state=task.get("layer_state_path"), smoothing_m=task.get("smoothing_m"))
    if task.get("vtu_path"):
        from .thermal.vtk import write_vtu
        write_vtu(res, task["vtu_path"])
    row = melt_pool_row(task["power_W"], task["speed_mm_s"], mp, 2e3 * s.spot_radius_m)
    row.update({"nodes": res.mesh.n_nodes, "time_steps": res.steps, "wall_s": res.wall_s,
                "energy_imbalance": res.energy["relative_imbalance"]})
    return row


def sinter_sweep(material: Material | str, points=None, settings: SinterSettings | None = None,
                 *, store_dir=None, scheduler: str | None = None, progress: bool = True,
                 vtu_dir=None, layer_state=None, smoothing_m: float | None = None) -> list[dict]:
    """Melt pools of a list of (P [W], v [mm/s]) points, ordered by energy density.

    layer_state: path of a spread layer's particle state (.npz): every track runs on that
    layer mapped onto its mesh (the task carries the path, plain data, and maps inside).

    vtu_dir: also write each track's fields there (track_P<P>W_v<v>mm_s.vtu).
    """
    material = load_material(material) if isinstance(material, str) else material
    s = settings or SinterSettings()
    pts = list(points) if points is not None else list(DEFAULT_POINTS)
    if not pts:
        raise InputError("points", "[]", "need at least one (power_W, speed_mm_s) point")
    for P, v in pts:
        require_positive("power_W", P)
        require_positive("speed_mm_s", v)
    beam = beam_of(material, s)  # fail early: no optics, a mesh too coarse for the spot
    build_mesh((0.0, s.track_length_m, 0.0, 0.0), s.mesh, beam.spot_radius_m, s.layer_thickness_m,
               beam.attenuation_per_m)
    mat = material.model_dump()
    tasks = [{"material": mat, "settings": s.to_dict(), "power_W": float(P), "speed_mm_s": float(v)}
             for P, v in pts]
    if layer_state is not None:
        from pathlib import Path

        from ..particles import ParticleState
        lp = str(Path(layer_state).resolve())
        ParticleState.load(lp)  # fail early on a bad file
        for t in tasks:
            t["layer_state_path"] = lp
            if smoothing_m is not None:
                t["smoothing_m"] = float(require_positive("smoothing (m)", smoothing_m))
    if vtu_dir is not None:
        from ..io import inside
        for t in tasks:
            t["vtu_path"] = str(inside(vtu_dir, f"track_P{t['power_W']:g}W_v{t['speed_mm_s']:g}mm_s.vtu"))
    from ..sweep import run_points
    out = run_points(_track_task, tasks, store_dir, scheduler=scheduler, progress=progress, desc="tracks")
    if out.failed:
        msgs = "; ".join(f"P={t['power_W']} W v={t['speed_mm_s']} mm/s: {e}" for t, e in out.failed)
        raise RuntimeError(f"{len(out.failed)} sweep point(s) failed: {msgs}")
    return sorted(out.results, key=lambda r: r["energy_density_J_mm2"])


#: Default machine limits (a 50 W CO2 polymer machine); set your own with the CLI flags.
DEFAULT_MACHINE = {"power_min_W": 1.0, "power_max_W": 50.0, "speed_min_mm_s": 500.0, "speed_max_mm_s": 5000.0}


def read_points(path) -> list[tuple[float, float]]:
    """A points CSV with columns power_W, speed_mm_s."""
    from ..io import read_csv
    rows = read_csv(path, ["power_W", "speed_mm_s"], what="points file")
    pts = []
    for i, r in enumerate(rows, start=1):
        require_positive(f"points file row {i} power_W", r["power_W"])
        require_positive(f"points file row {i} speed_mm_s", r["speed_mm_s"])
        pts.append((r["power_W"], r["speed_mm_s"]))
    return pts


def run_sinter(material: Material | str = "peek", *, points=None, settings: SinterSettings | None = None,
               out_dir=None, machine: dict | None = None, scheduler: str | None = None,
               vtu: bool = False, progress: bool = True, plots: bool = True,
               mechanics: bool = False, layer_state=None, smoothing_m: float | None = None) -> dict:
    """The sintering stage end to end: sweep -> melt_pools.csv -> window.json + plots.

    mechanics: also the thermal stress and distortion of the contour and interior tracks
    (pbfwindow.sintering.mechanics), stored in window["mechanics"].
    layer_state: a spread layer's particle state (.npz path): the sweep and the window on
    that mapped bed; its layer thickness replaces settings.layer_thickness_m.
    Returns {"rows", "window", "files", "wall_s"}.  Finished tracks are kept in
    out_dir/points/ so a rerun resumes.
    """
    import time

    from ..io import inside, write_csv, write_json
    from ..io import out_dir as _out
    from .window import window_from_melt_pools
    from .plots import write_window_outputs

    t0 = time.perf_counter()
    material = load_material(material) if isinstance(material, str) else material
    s = settings or SinterSettings()
    if layer_state is not None:
        from dataclasses import replace

        from ..particles import ParticleState
        s = replace(s, layer_thickness_m=ParticleState.load(layer_state).layer_thickness_m)
    lim = dict(DEFAULT_MACHINE, **(machine or {}))
    root = _out(out_dir) if out_dir is not None else None
    vtu_dir = inside(root, "vtu") if (vtu and root is not None) else None
    rows = sinter_sweep(material, points, s, store_dir=inside(root, "points") if root else None,
                        scheduler=scheduler, progress=progress, vtu_dir=vtu_dir,
                        layer_state=layer_state, smoothing_m=smoothing_m)
    files = {}  # the melt pools are kept even when no window can be derived from them
    if root is not None:
        cols = MELT_POOL_COLUMNS + ["length_mm", "depth_sd_mm", "width_sd_mm", "depth_min_mm", "depth_max_mm",
                                    "width_min_mm", "width_max_mm", "lack_of_fusion_fraction",
                                    "over_sintering_fraction", "nodes", "time_steps", "wall_s"]
        files["melt_pools_csv"] = write_csv(inside(root, "melt_pools.csv"), cols,
                                            [[r[c] for c in cols] for r in rows])
    # no interior point (d = 1.5 t beyond the SSR) still leaves a window and a contour: kept, flagged
    window = window_from_melt_pools(rows, layer_thickness_mm=s.layer_thickness_m * 1e3, material=material,
                                    spot_diameter_mm=2e3 * s.spot_radius_m, require_interior=False, **lim)
    window["optics"] = {"attenuation_per_m": material.optics.attenuation_per_m,
                        "absorptivity": material.optics.absorptivity,
                        "porosity": BedProperties.from_material(material, s.porosity).porosity}
    if mechanics:
        from .mechanics.history import mechanics_for_window
        window["mechanics"] = mechanics_for_window(material, window, s,
                                                   out_dir=inside(root, "mechanics") if root else None)
    if root is not None:
        if vtu_dir is not None:
            files["vtu_dir"] = vtu_dir
        files.update(write_window_outputs(rows, window, root, plots=plots))
        files["sinter_json"] = write_json(inside(root, "sinter.json"), {
            "material": material.key, "settings": s.to_dict(), "machine": lim,
            "optics": window["optics"], "points": len(rows),
            "layer_state": str(layer_state) if layer_state is not None else None,
            "wall_s": time.perf_counter() - t0})
    return {"rows": rows, "window": window, "files": files, "wall_s": time.perf_counter() - t0}
