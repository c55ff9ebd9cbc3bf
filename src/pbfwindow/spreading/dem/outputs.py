"""What a spreading run writes: the layer state, the VTU series, and intact checkpoints."""

from __future__ import annotations

import hashlib
import json

import numpy as np

from ...errors import InputError
from ...io import atomic_path, load_npz, write_text
from ...particles import ParticleState
from .case import SpreadCase
from .engine import Dem


def layer_state(setup, complete: bool, meta: dict | None = None) -> ParticleState:
    """ParticleState of the active spheres (input order), lost bodies left out."""
    e = setup.engine
    act = np.empty(e.n_spheres, bool)
    act[e.order] = e.bactive[e.sbody] != 0
    pos = e.sphere_positions()
    vel = e.sphere_velocity()
    rad = np.empty(e.n_spheres)
    rad[e.order] = e.srad
    rho = np.empty(e.n_spheres)
    rho[e.order] = e.srho
    spec = np.empty(e.n_spheres, np.int64)
    spec[e.order] = e.sspec
    cid = np.empty(e.n_spheres, np.int64)
    cid[e.order] = e.scid
    fix = np.empty(e.n_spheres, bool)
    fix[e.order] = e.base_bodies()[e.sbody]
    c = setup.case
    m = {"time_step_s": setup.dt, "roller_x_m": e.walls.roller_x0_m + e.walls.speed_m_s * e.time_s,
         "roller_z_m": setup.roller_z, "roller_radius_m": c.roller_radius_m,
         "speed_m_s": c.speed_m_s, "omega_rad_s": c.omega_rad_s, "material": c.material,
         "base": c.base, "steps": e.steps, "particles_lost": e.lost}
    m.update(meta or {})
    return ParticleState(position_m=pos[act], radius_m=rad[act], density_kg_m3=rho[act],
                         velocity_m_s=vel[act], clump_id=cid[act], species=spec[act],
                         species_names=setup.dem.names, fixed=fix[act],
                         box_m=(0.0, c.bed_length_m, 0.0, c.bed_width_m), substrate_z_m=0.0,
                         base_top_m=setup.base_top, layer_thickness_m=c.layer_thickness_m,
                         time_s=e.time_s, complete=complete, meta=m)


def write_vtu(path, state: ParticleState):
    """Spheres as VTK unstructured-grid vertices (radius, velocity, ... as point data)."""
    import meshio
    n = state.n
    mesh = meshio.Mesh(state.position_m, [("vertex", np.arange(n).reshape(-1, 1))],
                       point_data={"radius_m": state.radius_m, "velocity_m_s": state.velocity_m_s,
                                   "species": state.species.astype(np.int32),
                                   "clump_id": state.clump_id.astype(np.int32),
                                   "fixed": state.fixed.astype(np.int32)})
    with atomic_path(path) as tmp:
        meshio.write(str(tmp), mesh, file_format="vtu")


def write_pvd(path, entries):
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "<Collection>"]
    for t, name in entries:
        lines.append(f'<DataSet timestep="{t:.9g}" part="0" file="{name}"/>')
    lines += ["</Collection>", "</VTKFile>", ""]
    write_text(path, "\n".join(lines))


def case_hash(case: SpreadCase) -> str:
    d = case.model_dump()
    d.pop("max_steps", None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def arrays_digest(arrays: dict) -> str:
    """A hash of every array (name, dtype, shape, bytes): a checkpoint is resumed only intact."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        if k == "digest":
            continue
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def read_checkpoint(path, chash: str):
    """(engine, run info) of an intact engine checkpoint of this case; else an InputError."""
    d = load_npz(path, "engine checkpoint")
    why = "it is damaged or was not written by this version"
    try:
        if str(d.get("digest", "")) != arrays_digest(d):
            raise ValueError("its arrays do not match their digest")
        info = json.loads(str(d.pop("run_info")))
        d.pop("digest")
        if info["case_hash"] != chash:
            raise InputError("--resume", str(path.parent), "the checkpoint belongs to a different case "
                             "(rerun without --resume, with --overwrite, to start over)")
        return Dem.from_arrays(d), info
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise InputError("--resume", str(path), f"the checkpoint cannot be resumed: {why} ({exc}); "
                         "rerun with --overwrite to start over") from None

