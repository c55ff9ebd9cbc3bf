"""A spreading run: factory -> settle -> spread -> settle (scenario.py), as a loop of actions
(actions.py), with its outputs (outputs.py); several layers spread onto each other."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numba
import numpy as np

from ...io import check_out_dir, claim_out_dir, inside, read_json, run_scope, write_json
from ...particles import ParticleState
from .actions import Checkpointer, Feeder, Freezer, Progress, Reporter, RollerMotion, Snapshots, run_pass
from .case import SpreadCase
from .engine import FROZEN
from .outputs import case_hash, layer_state, read_checkpoint
from .params import load_dem
from .scenario import Setup, build_setup, check_cost, phase_steps


@dataclass
class SpreadResult:
    """What a spreading engine returns (engines.SpreadEngine.run): its folder, the layer (None for
    a LAMMPS deck only written), and summary.json's contents."""

    out_dir: Path
    layer: ParticleState | None
    summary: dict = field(default_factory=dict)

    @property
    def wall_s(self) -> float:
        return self.summary["wall_s"]

    @property
    def sphere_steps_per_s(self) -> float:
        return self.summary["sphere_steps_per_s"]


def prepare_pile(case: SpreadCase, progress: bool = False) -> ParticleState:
    """Factory + settle: the pile (and fixed base) at rest before spreading.

    meta holds roller_x0_m (axis x at the start of spreading), roller_z_m and
    time_step_s, so another engine (LAMMPS backend) can spread the same pile.
    """
    setup = build_setup(case)
    n = int(round(case.settle_time_s / setup.dt))
    setup.engine.run(n)
    return layer_state(setup, complete=False, meta={"stage": "settled_pile", "roller_x0_m": 0.0})


#: what a spreading run writes in its folder (removed when the folder is overwritten)
SPREAD_RESULTS = ("layer.npz", "summary.json", "mid_spread.npz", "snapshots", "snapshots.pvd",
                  "checkpoint.npz", "checkpoint_engine.npz", "lammps", "layers")


@run_scope()   # the folders it claims stay locked while it runs
def spread(case: SpreadCase, out_dir, *, resume: bool = False, overwrite: bool = False,
           progress: bool | Callable[[int, int], None] = True) -> SpreadResult:
    """Spread `case.layers` layers, each onto the previous ones; the result is the last.

    progress: a step bar (True), none (False), or a callable (steps done, steps in all) that
    the engine calls as it goes (a study shows its runs' progress from it).

    One layer: the run below, in out_dir.  Several: pass k runs in
    out_dir/layers/layer_kk (each checkpoints and resumes on its own; a finished pass is
    not redone), and out_dir gets the last pass's layer.npz and a summary.json that
    lists every pass.
    """
    if case.layers == 1:
        return _spread_pass(case, out_dir, resume=resume, overwrite=overwrite, progress=progress)
    check_cost(case)            # before the folder is claimed
    chash = case_hash(case)
    out, _ = claim_out_dir(out_dir, chash, overwrite=overwrite, results=SPREAD_RESULTS, command="spread")
    one = case.model_copy(update={"layers": 1})
    prior, passes = None, []
    for k in range(1, case.layers + 1):
        sub, pass_hash = f"layers/layer_{k:02d}", f"{chash}-{k}"
        done = inside(out, sub + "/layer.npz")
        st = ParticleState.load(done) if resume and done.is_file() else None
        if st is not None and st.complete and st.meta.get("pass_hash") == pass_hash:
            prior = st
        else:
            prior = _spread_pass(one, inside(out, sub), resume=resume, overwrite=overwrite,
                                 progress=progress, prior=prior, layer_index=k,
                                 pass_hash=pass_hash).layer
        passes.append({"layer_index": k, "dir": sub})
    prior.save(inside(out, "layer.npz"))
    summary = dict(read_json(inside(out, passes[-1]["dir"] + "/summary.json")),
                   layers=case.layers, passes=passes, case=case.model_dump())
    write_json(inside(out, "summary.json"), summary)
    return SpreadResult(out, prior, summary)


def _spread_pass(case: SpreadCase, out_dir, *, resume: bool = False, overwrite: bool = False,
                 progress: bool | Callable[[int, int], None] = True, prior: ParticleState | None = None,
                 layer_index: int = 1,
                 pass_hash: str | None = None) -> SpreadResult:
    """Run factory -> settle -> spread -> settle and write the results into out_dir.

    Writes layer.npz (ParticleState, complete=True unless stopped by max_steps),
    summary.json, mid_spread.npz (velocities around the roller at mid-spread),
    snapshots/*.vtu + snapshots.pvd, checkpoint.npz + checkpoint_engine.npz.
    `resume=True` continues from the checkpoint to the same result.  The folder belongs to
    one case (io.claim_out_dir): another case's folder is refused unless `overwrite`, which
    clears it first.  snapshots = 0 writes no VTU at all.
    """
    chash = pass_hash or case_hash(case)
    # the folder is checked, then a fresh run builds (and so checks) its bed, and only then is the
    # folder claimed (cleared with overwrite): a refused case leaves the folder as it was
    check_out_dir(out_dir, chash, overwrite=overwrite, results=SPREAD_RESULTS)
    ck_eng = Path(out_dir) / "checkpoint_engine.npz"
    resuming = resume and ck_eng.is_file()
    setup = None if resuming else build_setup(case, prior=prior, layer_index=layer_index)
    out, _ = claim_out_dir(out_dir, chash, overwrite=overwrite, results=SPREAD_RESULTS, command="spread")
    wall_before, written = 0.0, []
    if resuming:
        eng, info = read_checkpoint(ck_eng, chash)
        setup = Setup(case, load_dem(case.material, case.shear_modulus_Pa), eng.par, eng.dt, info["rayleigh_s"],
                      info["base_top"], info["roller_z"], info["pile_length"], eng)
        wall_before, written = info["wall_s"], info["snapshots"]
    eng, dt = setup.engine, setup.dt
    n_settle, n_spread, n_final = phase_steps(case, dt)
    n_total = n_settle + n_spread + n_final
    stop_at = min(n_total, case.max_steps) if case.max_steps else n_total
    vtu = ({0, n_settle, n_total} | {n_settle + (n_spread * k) // case.snapshots
                                     for k in range(1, case.snapshots + 1)}) if case.snapshots else set()
    snapshots = Snapshots(setup, out, vtu, n_settle + n_spread // 2, written)
    checkpoints = Checkpointer(setup, out, chash, case.checkpoint_interval_steps, stop_at, snapshots, wall_before)
    # progress: True, a step bar; a callable, report(steps, of) after every chunk (the study's bars)
    bar = (Reporter(progress, stop_at) if callable(progress) else Progress(stop_at, eng.steps)) if progress else None
    # after every chunk: freezer, feeder, bar; at every stop: snapshots, checkpoint, then the roller
    actions = ([Freezer(case, n_settle)] if case.freeze_lag_m is not None else []) + \
        ([Feeder(setup, n_settle, layer_index)] if case.steady_pile_m is not None else []) + \
        [snapshots, checkpoints] + ([bar] if bar else []) + [RollerMotion(case, dt, n_settle, n_spread, n_total)]
    try:
        run_pass(eng, actions, stop_at)
    finally:
        if bar is not None:
            bar.close()
    complete = eng.steps >= n_total
    if eng.lost:
        warnings.warn(f"{eng.lost} particle(s) left the domain and were removed from the run "
                      "(counted in summary.json particles_lost)")
    layer = layer_state(setup, complete=complete, meta={"stage": "layer" if complete else "stopped_early",
                                                        "layer_index": layer_index, "pass_hash": chash})
    layer.save(inside(out, "layer.npz"))
    summary = run_summary(setup, case, (n_settle, n_spread, n_final), checkpoints.wall_s(), complete)
    write_json(inside(out, "summary.json"), summary)
    return SpreadResult(out, layer, summary)


def run_summary(setup: Setup, case: SpreadCase, phases: tuple[int, int, int], wall: float, complete: bool) -> dict:
    """summary.json of a pass: counts, steps, time step, wall time, throughput, the case."""
    eng = setup.engine
    moving = ~eng.base_bodies()
    n_settle, n_spread, n_final = phases
    try:
        threads = numba.get_num_threads()
    except Exception:  # pragma: no cover
        threads = 1
    return {
        "particles": int(np.count_nonzero(moving)),
        "spheres": int(np.count_nonzero(moving[eng.sbody])),
        "base_particles": int(np.count_nonzero(~moving)),
        "clumps": int(np.count_nonzero(eng.bisclump & moving)),
        "steps": int(eng.steps),
        "steps_settle": n_settle, "steps_spread": n_spread, "steps_final_settle": n_final,
        "time_step_s": setup.dt,
        "rayleigh_time_step_s": setup.rayleigh_s,
        "simulated_time_s": eng.time_s,
        "wall_s": wall,
        "sphere_steps_per_s": eng.sphere_steps / wall if wall > 0 else 0.0,
        "moving_sphere_steps": int(eng.sphere_steps),
        "frozen_at_end": int(np.count_nonzero(eng.bfixed[eng.sbody] == FROZEN)),
        "particles_lost": int(eng.lost),
        "held_released": int(eng.released),
        "base_tethered": int(eng.tethered),
        "neighbour_rebuilds": int(eng.rebuilds),
        "complete": bool(complete),
        "base_top_m": setup.base_top,
        "layer_thickness_m": case.layer_thickness_m,
        "roller_z_m": setup.roller_z,
        "pile_length_m": setup.pile_length,
        "threads": threads,
        "case": case.model_dump(),
    }
