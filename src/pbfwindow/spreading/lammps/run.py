"""Run a written deck, detect failures, and read dumps back into a ParticleState.

A run counts as finished only when LAMMPS exited 0, its log has no ERROR line and
ends with the deck's completion mark, and the final dump holds every atom; a
killed, timed-out or crashed run raises LammpsRunError, and a dump of an
unfinished run is read back with complete=False so it is never taken as a layer.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...io import existing_file, read_json
from ...particles import ParticleState
from .deck import (
    COMPLETE_MARK,
    DUMP_COLUMNS,
    DUMP_DIR,
    FINAL_DUMP,
    INPUT_NAME,
    META_NAME,
    write_deck,
)
from .detect import LammpsInfo, find_lammps, run_env

LOG_NAME = "log.lammps"
SCREEN_NAME = "screen.txt"


class LammpsRunError(RuntimeError):
    """LAMMPS failed, was killed, timed out or left an incomplete result."""


@dataclass
class LammpsRun:
    deck_dir: Path
    command: list[str]
    returncode: int
    wall_s: float                  # whole process, including start-up and setup
    loop_s: float                  # LAMMPS "Loop time" of the last run command
    loop_steps: int
    loop_atoms: int
    ranks: int
    final_step: int


@dataclass
class LammpsResult:
    wall_s: float                  # LAMMPS loop time of the spreading stage
    steps: int
    n_spheres: int                 # all spheres in the deck (fixed base included)
    sphere_steps_per_s: float      # n_spheres * steps / wall_s
    version: str
    final_state: ParticleState
    ranks: int = 1
    process_wall_s: float = 0.0    # whole LAMMPS process including start-up, settle stage
    n_mobile: int = 0
    particles_lost: int = 0
    deck_dir: Path | None = None
    extra: dict = field(default_factory=dict)


#: The MPI launchers a case file may name: bare program names, looked up on PATH, followed at
#: most by a rank-count option.  Any other launcher (or any executable) is code, not data:
#: it must come from the command line (--launcher, --lammps) or the environment
#: ($PBFWINDOW_MPI_LAUNCHER, $PBFWINDOW_LAMMPS), never from a case file alone.
KNOWN_LAUNCHERS = ("mpirun", "mpiexec", "srun")
LAUNCHER_ENV = "PBFWINDOW_MPI_LAUNCHER"
_RANK_OPTIONS = ("-np", "-n", "--np", "--ntasks")
_CASE_LAMMPS_KEYS = ("ranks", "launcher", "timeout_s")


def _split(launcher, field: str) -> list[str]:
    """A launcher string (split like a shell would, but never run by one) or list as its parts."""
    try:
        return shlex.split(launcher) if isinstance(launcher, str) else [str(p) for p in launcher]
    except (ValueError, TypeError) as exc:
        raise InputError(field, launcher, f"must be a command line such as 'mpirun -np {{ranks}}' ({exc})") from None


def launcher_argv(launcher, ranks: int, field: str = "launcher") -> list[str]:
    """The launcher as an argv list, {ranks} replaced by the rank count; no shell ever runs it."""
    try:
        return [p.format(ranks=ranks) for p in _split(launcher, field)]
    except (ValueError, KeyError, IndexError) as exc:
        raise InputError(field, launcher, f"may hold only the {{ranks}} placeholder ({exc})") from None


def check_case_launcher(launcher, field: str = "spreading.lammps.launcher"):
    """A launcher named by a case file: one of KNOWN_LAUNCHERS, at most with a rank option."""
    parts = _split(launcher, field)
    rest = parts[1:]
    rank_option = (not rest
                   or (len(rest) == 2 and rest[0] in _RANK_OPTIONS and (rest[1] == "{ranks}" or rest[1].isdigit()))
                   or rest == ["--ntasks={ranks}"])
    if not parts or parts[0] not in KNOWN_LAUNCHERS or not rank_option:
        raise InputError(field, launcher,
                         f"must be one of {list(KNOWN_LAUNCHERS)} (a bare name), at most followed by a rank "
                         "option such as '-np {ranks}'; any other launcher is given on the command line "
                         f"(--launcher) or in ${LAUNCHER_ENV}, never by a case file")
    return launcher


def check_case_lammps(section: dict, where: str = "spreading.lammps") -> dict:
    """The [spreading.lammps] table of a case file: ranks, a known launcher, timeout_s; no program."""
    if not isinstance(section, dict):
        raise InputError(where, section, "must be a table")
    if "executable" in section:
        raise InputError(f"{where}.executable", section["executable"],
                         "a case file cannot name a program to run: pass --lammps EXE or set $PBFWINDOW_LAMMPS")
    for k in section:
        if k not in _CASE_LAMMPS_KEYS:
            raise InputError(f"{where}.{k}", section[k], f"is not a key; allowed: {list(_CASE_LAMMPS_KEYS)}")
    r = section.get("ranks", 1)
    if isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= 4096:
        raise InputError(f"{where}.ranks", r, "must be an integer in [1, 4096]")
    if section.get("launcher") is not None:
        check_case_launcher(section["launcher"], f"{where}.launcher")
    t = section.get("timeout_s")
    if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 < t < float("inf")):
        raise InputError(f"{where}.timeout_s", t, "must be a finite number > 0 (seconds)")
    return section


def _launcher(launcher, ranks: int, exe: str) -> list[str]:
    if launcher is None and os.environ.get(LAUNCHER_ENV, "").strip():
        launcher = os.environ[LAUNCHER_ENV]
    if launcher is not None:
        return launcher_argv(launcher, ranks)
    if ranks == 1:
        return []
    # the mpirun that belongs to the build: next to the executable (PyPI wheel), else PATH
    here = Path(exe).parent
    for name in ("mpirun", "mpiexec"):
        if (here / name).exists():
            return [str(here / name), "-np", str(ranks)]
    for name in ("mpirun", "mpiexec"):
        p = shutil.which(name)
        if p:
            return [p, "-np", str(ranks)]
    raise InputError("ranks", ranks, "needs mpirun/mpiexec on PATH (or launcher=...) for more than 1 rank")


def _log_tail(deck: Path, n: int = 15) -> str:
    for name in (LOG_NAME, SCREEN_NAME):
        p = deck / name
        if p.is_file():
            lines = p.read_text(errors="replace").splitlines()
            return "\n".join(lines[-n:])
    return "(no log)"


_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def run_lammps(deck_dir, ranks: int = 1, launcher=None, timeout_s: float | None = None,
               executable=None) -> LammpsRun:
    """Run the deck in deck_dir with `ranks` MPI ranks (mpirun -np N, or `launcher`).

    launcher: a string/list with an optional {ranks} placeholder, e.g. "srun -n {ranks}".
    Raises LammpsRunError when LAMMPS fails, is killed, times out or does not finish.
    """
    deck = Path(deck_dir)
    if not (deck / INPUT_NAME).is_file():
        raise InputError("deck_dir", str(deck_dir), f"has no {INPUT_NAME}; write it with write_deck first")
    meta = read_json(deck / META_NAME, "deck metadata")
    if int(ranks) != ranks or ranks < 1:
        raise InputError("ranks", ranks, "must be an integer >= 1")
    info = executable if isinstance(executable, LammpsInfo) else find_lammps(executable)
    if ranks > 1 and not info.mpi_enabled and launcher is None:
        raise InputError("ranks", ranks, f"the LAMMPS at {info.path} is a serial build ({info.mpi})")
    cmd = _launcher(launcher, int(ranks), info.path) + [info.path, "-in", INPUT_NAME, "-log", LOG_NAME,
                                                      "-nocite"]
    # results of an earlier run in this folder must not pass for this run's
    for stale in [deck / LOG_NAME, deck / FINAL_DUMP, *sorted((deck / DUMP_DIR).glob("traj.*.dump"))]:
        stale.unlink(missing_ok=True)
    t0 = time.perf_counter()
    with open(deck / SCREEN_NAME, "w") as screen:
        proc = subprocess.Popen(cmd, cwd=deck, stdout=screen, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=run_env(), start_new_session=True)
        try:
            rc = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            raise LammpsRunError(f"LAMMPS run in {deck} timed out after {timeout_s} s and was killed; "
                                 f"last log lines:\n{_log_tail(deck)}") from None
        except BaseException:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            raise
    wall = time.perf_counter() - t0
    log = (deck / LOG_NAME).read_text(errors="replace") if (deck / LOG_NAME).is_file() else ""
    screen_txt = (deck / SCREEN_NAME).read_text(errors="replace")
    err = [ln for ln in (log + "\n" + screen_txt).splitlines() if ln.startswith("ERROR")]
    if rc != 0 or err:
        how = f"was killed by signal {-rc}" if rc < 0 else f"exited with code {rc}"
        raise LammpsRunError(f"LAMMPS {how} in {deck}: {err[0] if err else ''}\nlast log lines:\n{_log_tail(deck)}")
    if COMPLETE_MARK not in log:
        raise LammpsRunError(f"LAMMPS stopped before the end of the deck in {deck} (no completion mark); "
                             f"last log lines:\n{_log_tail(deck)}")
    loops = _LOOP.findall(log)
    if not loops:
        raise LammpsRunError(f"LAMMPS log in {deck} has no 'Loop time' line")
    ls, lp, lsteps, latoms = loops[-1]
    return LammpsRun(deck_dir=deck, command=cmd, returncode=rc, wall_s=wall, loop_s=float(ls),
                     loop_steps=int(lsteps), loop_atoms=int(latoms), ranks=int(lp),
                     final_step=int(meta["final_step"]))


def parse_dump(path) -> tuple[int, np.ndarray, dict]:
    """(timestep, rows as float array with DUMP_COLUMNS order (+ iy if present), box) of a
    one-snapshot text dump."""
    p = existing_file(path, "LAMMPS dump")
    lines = p.read_text(errors="replace").splitlines()

    def bad(why):
        raise InputError("LAMMPS dump", str(path), why)

    try:
        i = lines.index("ITEM: TIMESTEP")
        step = int(lines[i + 1])
        j = lines.index("ITEM: NUMBER OF ATOMS")
        n = int(lines[j + 1])
        k = next(q for q, ln in enumerate(lines) if ln.startswith("ITEM: BOX BOUNDS"))
        box = [tuple(float(v) for v in lines[k + 1 + d].split()[:2]) for d in range(3)]
        h = next(q for q, ln in enumerate(lines) if ln.startswith("ITEM: ATOMS"))
    except (ValueError, IndexError, StopIteration):
        bad("is not a complete LAMMPS text dump (header items missing or malformed)")
    cols = lines[h].split()[2:]
    missing = [c for c in DUMP_COLUMNS if c not in cols]
    if missing:
        bad(f"lacks columns {missing}; has {cols}")
    body = [ln for ln in lines[h + 1:] if ln.strip()]
    if any(ln.startswith("ITEM:") for ln in body):
        bad("holds more than one snapshot; pass a single-snapshot dump")
    if len(body) != n:
        bad(f"is truncated: {len(body)} atom rows of {n}")
    try:
        arr = np.array([ln.split() for ln in body], dtype=np.float64)
    except ValueError:
        bad("has a malformed atom row (wrong number of fields or non-numeric value)")
    if arr.ndim != 2 or arr.shape[1] != len(cols):
        bad("has rows with a wrong number of fields")
    if not np.all(np.isfinite(arr)):
        bad("holds non-finite values (the run blew up)")
    order = [cols.index(c) for c in DUMP_COLUMNS] + ([cols.index("iy")] if "iy" in cols else [])
    return step, arr[:, order], {"x": box[0], "y": box[1], "z": box[2]}


def read_dump(path, like: ParticleState, *, deck_dir=None) -> ParticleState:
    """Read a LAMMPS dump back into the state `like` came from (ids are row numbers + 1).

    Radii, densities, species, clump ids and the fixed flag come from `like`; positions
    and velocities from the dump.  Atoms lost from the domain are dropped and counted in
    meta['particles_lost'].  complete is True only for the final dump of a finished run
    (the log in deck_dir, default the dump's folder, has the completion mark and the
    dump's timestep is the deck's last step).
    """
    step, arr, box = parse_dump(path)
    ids = arr[:, 0].astype(np.int64)
    if np.any(ids < 1) or np.any(ids > like.n) or len(np.unique(ids)) != len(ids):
        raise InputError("LAMMPS dump", str(path), f"atom ids must be unique and in 1..{like.n} (the `like` state)")
    rows = np.sort(ids) - 1
    order = np.argsort(ids)
    arr = arr[order]
    if not np.allclose(arr[:, 5], like.radius_m[rows], rtol=1e-6):
        raise InputError("LAMMPS dump", str(path), "radii do not match the `like` state: wrong state or deck")
    deck = Path(deck_dir) if deck_dir is not None else Path(path).parent
    complete, final_step, dt = False, None, None
    if (deck / META_NAME).is_file():
        meta = read_json(deck / META_NAME, "deck metadata")
        final_step, dt = int(meta["final_step"]), float(meta["time_step_s"])
        log = deck / LOG_NAME
        finished = log.is_file() and COMPLETE_MARK in log.read_text(errors="replace")
        complete = finished and step == final_step
    lost = like.n - len(ids)
    pos = arr[:, 2:5].copy()
    clump = np.asarray(like.clump_id)[rows]
    if np.any(clump >= 0):
        # periodic y: rebuild each clump from the unwrapped positions, its centre in the box
        if arr.shape[1] <= len(DUMP_COLUMNS):
            raise InputError("LAMMPS dump", str(path), "has clumps but no iy column to unwrap them")
        y0, y1 = float(like.box_m[2]), float(like.box_m[3])
        W = y1 - y0
        sel = clump >= 0
        yu = pos[sel, 1] + arr[sel, len(DUMP_COLUMNS)] * W
        _, inv = np.unique(clump[sel], return_inverse=True)
        cy = np.bincount(inv, weights=yu) / np.bincount(inv)
        pos[sel, 1] = yu - np.floor((cy[inv] - y0) / W) * W
    st = ParticleState(
        position_m=pos, radius_m=like.radius_m[rows], density_kg_m3=like.density_kg_m3[rows],
        velocity_m_s=arr[:, 6:9], clump_id=np.asarray(like.clump_id)[rows],
        species=np.asarray(like.species)[rows], species_names=like.species_names,
        fixed=np.asarray(like.fixed, dtype=bool)[rows], box_m=like.box_m,
        substrate_z_m=like.substrate_z_m, base_top_m=like.base_top_m,
        layer_thickness_m=like.layer_thickness_m,
        time_s=like.time_s + (step * dt if dt is not None else 0.0), complete=complete,
        meta={**like.meta, "engine": "lammps", "lammps_step": step, "particles_lost": lost,
              "source_ids_kept": len(ids)})
    return st


def run_spreading(state: ParticleState, material, *, layer_thickness_m: float, speed_m_s: float,
                  omega_rad_s: float, roller_diameter_m: float, roller_x0_m: float, time_step_s: float,
                  steps: int, ranks: int = 1, out_dir, dump_every: int | None = None, settle_steps: int = 0,
                  launcher=None, timeout_s: float | None = None, executable=None, size_bins: int = 4,
                  ) -> LammpsResult:
    """Write the deck, run it on `ranks` ranks and read the final layer back (the LAMMPS engine)."""
    info = executable if isinstance(executable, LammpsInfo) else find_lammps(executable)
    st = state
    if st.layer_thickness_m != layer_thickness_m:
        st = ParticleState(**{**st.__dict__, "layer_thickness_m": float(layer_thickness_m)})
    deck = write_deck(st, material, out_dir, layer_thickness_m=layer_thickness_m, speed_m_s=speed_m_s,
                      omega_rad_s=omega_rad_s, roller_diameter_m=roller_diameter_m, roller_x0_m=roller_x0_m,
                      time_step_s=time_step_s, steps=steps, dump_every=dump_every or steps,
                      settle_steps=settle_steps, lammps=info, size_bins=size_bins).parent
    run = run_lammps(deck, ranks=ranks, launcher=launcher, timeout_s=timeout_s, executable=info)
    final = read_dump(deck / FINAL_DUMP, st, deck_dir=deck)
    if not final.complete:
        raise LammpsRunError(f"final dump in {deck} is not that of a finished run")
    n = st.n
    return LammpsResult(wall_s=run.loop_s, steps=run.loop_steps, n_spheres=n,
                        sphere_steps_per_s=n * run.loop_steps / run.loop_s if run.loop_s > 0 else float("inf"),
                        version=info.version, final_state=final, ranks=run.ranks, process_wall_s=run.wall_s,
                        n_mobile=int((~st.fixed).sum()), particles_lost=int(final.meta["particles_lost"]),
                        deck_dir=deck, extra={"packages": list(info.packages), "mpi": info.mpi,
                                              "command": run.command})
