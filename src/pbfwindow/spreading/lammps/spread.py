"""The spreading scenario on LAMMPS: the same case as `pbfwindow.spreading.dem.spread`, as an MPI run.

The built-in engine's static particle factory makes and settles the pile (and
the fixed base), so both engines start from the very same particles; LAMMPS
then spreads it (roller translating at u and counter-rotating at omega over the
bed length) and its final dump is read back into a ParticleState, which the
layer analysis takes as it takes the built-in engine's layer.  The built-in
run's final settle (roller at rest) is not reproduced: the LAMMPS layer is the
state when the roller reaches the end of its travel.
"""

from __future__ import annotations

import time
from pathlib import Path

from ...errors import InputError
from ...io import case_hash, claim_out_dir, inside, run_scope, write_json
from ...materials import load_material
from ...particles import ParticleState
from ..dem.case import verlet_skin_m
from ..dem.law import DEFAULT_LAW
from ..dem.scenario import phase_steps
from ..dem.spread import SPREAD_RESULTS, SpreadResult, prepare_pile
from .deck import write_deck
from .run import run_spreading


def check_case(case) -> None:
    """What the deck cannot do: a steady pile (it spreads one heap) or another contact law than the
    default one it maps to `pair granular`."""
    if case.steady_pile_m is not None:
        raise InputError("steady_pile_m", case.steady_pile_m,
                         "must be unset for the LAMMPS engine: the deck spreads one heap and pours "
                         "nothing (a steady pile is the built-in engine's)")
    if case.contact != DEFAULT_LAW:
        raise InputError("contact", case.contact.model_dump(),
                         f"the LAMMPS deck maps the default law only ({DEFAULT_LAW.model_dump()})")
    if not case.pair_scales.is_identity:
        raise InputError("pair_scales", case.pair_scales.model_dump(),
                         "must be all 1 for the LAMMPS engine: its deck maps the material's own pair coefficients "
                         "(a powder calibration runs on the built-in engine)")


@run_scope()   # the folders it claims stay locked while it runs
def spread_lammps(case, out_dir, *, ranks: int = 1, launcher=None, executable=None, write_only: bool = False,
                  lammps_version: str | None = None, timeout_s: float | None = None, progress: bool = False,
                  overwrite: bool = False) -> SpreadResult:
    """Run (or only write, for a cluster's batch system) the LAMMPS deck of a SpreadCase.

    Writes layer.npz and summary.json like the built-in engine (complete layers only; a deck
    written only has no layer).  The folder belongs to one case: another case's is refused unless
    `overwrite` (io.claim_out_dir).
    """
    check_case(case)
    out, _ = claim_out_dir(out_dir, case_hash({"engine": "lammps", "case": case.model_dump()}),
                           overwrite=overwrite, results=SPREAD_RESULTS, command="spread --engine lammps")
    t0 = time.perf_counter()
    pile = prepare_pile(case, progress=progress)
    # the built-in engine's base reaches beyond the bed ends (under the roller's start and
    # past the end of its travel): the LAMMPS box spans every particle, plus the travel
    x, r = pile.position_m[:, 0], pile.radius_m
    box = (min(pile.box_m[0], float((x - r).min())) - 1e-6,
           max(pile.box_m[1], float((x + r).max()), case.travel_m + case.roller_radius_m) + 1e-6,
           pile.box_m[2], pile.box_m[3])
    pile = ParticleState(**{**pile.__dict__, "box_m": box})
    dt = float(pile.meta["time_step_s"])
    steps = case.max_steps or phase_steps(case, dt)[1]
    material = load_material(case.material)
    kw = dict(layer_thickness_m=case.layer_thickness_m, speed_m_s=case.speed_m_s, omega_rad_s=case.omega_rad_s,
              roller_diameter_m=case.roller_diameter_m, roller_x0_m=float(pile.meta["roller_x0_m"]),
              time_step_s=dt, steps=steps, skin_m=verlet_skin_m(case, float(pile.radius_m.min())))
    deck_dir = inside(out, "lammps")
    if write_only:
        deck = write_deck(pile, material, deck_dir, dump_every=steps, lammps=executable,
                          lammps_version=lammps_version, **kw)
        summary = {"engine": "lammps", "deck": str(deck), "deck_dir": str(Path(deck).parent), "steps": steps,
                   "time_step_s": dt, "spheres": pile.n, "written_only": True}
        write_json(inside(out, "summary.json"), summary)
        return SpreadResult(out, None, summary)
    res = run_spreading(pile, material, ranks=int(ranks), out_dir=deck_dir, launcher=launcher,
                        executable=executable, timeout_s=timeout_s, **kw)
    fin = res.final_state
    meta = dict(fin.meta, engine="lammps", lammps_version=res.version, material=case.material,
                roller_x_m=kw["roller_x0_m"] + case.speed_m_s * steps * dt,
                roller_radius_m=case.roller_radius_m)
    layer = ParticleState(**{**fin.__dict__, "meta": meta, "complete": True})
    layer.save(inside(out, "layer.npz"))
    summary = {"engine": "lammps", "lammps_version": res.version, "ranks": res.ranks,
               "particles": int((~pile.fixed).sum()), "spheres": pile.n,
               "base_particles": int(pile.fixed.sum()), "steps": res.steps, "time_step_s": dt,
               "wall_s": time.perf_counter() - t0, "lammps_loop_s": res.wall_s,
               "sphere_steps_per_s": res.sphere_steps_per_s, "particles_lost": res.particles_lost,
               "deck_dir": str(res.deck_dir), "complete": True, "case": case.model_dump()}
    write_json(inside(out, "summary.json"), summary)
    return SpreadResult(out, layer, summary)
