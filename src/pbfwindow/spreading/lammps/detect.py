"""Find a LAMMPS executable and learn what it can do (version, packages, MPI).

The LAMMPS builds users have differ in ways that change the physics of a deck
(docs/lammps.md, PRIOR_ART.md): the 2021 Debian build's `damping tsuji` lacks a
sqrt(2) factor and its granular walls mix the modulus as E/(2(1-nu)); the 2022+
refactored GRANULAR package (stable 2Aug2023 and later) fixed both and refuses
`jkr` with `tsuji`/`coeff_restitution`.  `rules` records which regime a
detected version is in, so the deck writer can apply the documented correction.
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import InputError

#: Executable names tried on PATH, in order.
CANDIDATES = ("lmp", "lmp_serial", "lmp_mpi", "lmp_openmpi", "lmp_mpich")
#: Environment variable that names the executable explicitly.
ENV_VAR = "PBFWINDOW_LAMMPS"
INSTALL_HINT = ("install LAMMPS with its GRANULAR package: `apt-get install lammps` (Debian/Ubuntu) "
                "or `pip install 'pbfwindow[lammps]'` (the PyPI wheel with MPICH), or pass the "
                f"executable (--lammps / executable=... / ${ENV_VAR})")

#: First stable release with the refactored GRANULAR package (GranularModel):
#: tsuji carries sqrt(2), walls mix E/(2(1-nu^2)), jkr refuses tsuji/coeff_restitution.
MODERN_GRANULAR = _dt.date(2023, 8, 2)
#: Versions whose behaviour was measured here (PRIOR_ART.md, tests/lammps).
MEASURED_VERSIONS = (_dt.date(2021, 9, 29), _dt.date(2025, 7, 22))

_MONTHS = {m: i for i, m in enumerate(
    ("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"), start=1)}


@dataclass(frozen=True)
class LammpsRules:
    """Version-dependent behaviour of the GRANULAR package that a deck must respect."""

    tsuji_has_sqrt2: bool          # damping tsuji multiplies Tsuji's alpha by sqrt(2)
    has_coeff_restitution: bool    # `damping coeff_restitution` exists (EDEM formula, exact)
    jkr_allows_tsuji: bool         # jkr may be combined with tsuji damping
    wall_jkr_safe: bool            # jkr on a granular wall is usable (2021: blew up)
    wall_E_bug: bool               # wall E_eff = E/(2(1-nu)) instead of E/(2(1-nu^2))

    @classmethod
    def for_date(cls, date: _dt.date) -> LammpsRules:
        modern = date >= MODERN_GRANULAR
        return cls(tsuji_has_sqrt2=modern, has_coeff_restitution=modern,
                   jkr_allows_tsuji=not modern, wall_jkr_safe=modern, wall_E_bug=not modern)


@dataclass(frozen=True)
class LammpsInfo:
    path: str                      # absolute path of the executable
    version: str                   # as printed, e.g. "29 Sep 2021 - Update 2"
    date: _dt.date                 # release date parsed from the version
    packages: tuple[str, ...]      # installed packages listed by `lmp -h`
    mpi: str                       # MPI library line ("MPI STUBS" for serial builds)
    rules: LammpsRules = field(repr=False)
    measured: bool = True          # version is one of MEASURED_VERSIONS

    @property
    def mpi_enabled(self) -> bool:
        return "STUBS" not in self.mpi.upper() and bool(self.mpi)

    def require(self, package: str, why: str) -> None:
        """Raise InputError unless `package` is installed in this build."""
        if package.upper() not in self.packages:
            raise InputError("LAMMPS packages", " ".join(self.packages) or "(none)",
                             f"the LAMMPS at {self.path} lacks the {package} package, needed for {why}",
                             INSTALL_HINT)

    def as_dict(self) -> dict:
        return {"path": self.path, "version": self.version, "date": self.date.isoformat(),
                "packages": list(self.packages), "mpi": self.mpi, "measured_version": self.measured,
                "rules": self.rules.__dict__.copy()}


def parse_help(text: str) -> tuple[str, _dt.date, tuple[str, ...], str]:
    """(version, date, packages, mpi) from the output of `lmp -h`."""
    m = re.search(r"Massively Parallel Simulator\s*-\s*((\d{1,2}) (\w{3}) (\d{4})(?:\s*-\s*[^\n]*)?)", text)
    if not m or m.group(3) not in _MONTHS:
        raise InputError("LAMMPS executable output", text[:120], "does not look like `lmp -h` of LAMMPS")
    version = m.group(1).strip()
    date = _dt.date(int(m.group(4)), _MONTHS[m.group(3)], int(m.group(2)))
    pk = re.search(r"Installed packages:\s*\n(.*?)\n\s*\n", text, re.DOTALL)
    packages = tuple(sorted(set(pk.group(1).split()))) if pk else ()
    mpi = ""
    mm = re.search(r"^(MPI v[^\n]*|MPI STUBS[^\n]*)", text, re.MULTILINE)
    if mm:
        mpi = mm.group(1).strip()
    return version, date, packages, mpi


def _candidates(executable):
    if executable:
        return [str(executable)]
    if os.environ.get(ENV_VAR):
        return [os.environ[ENV_VAR]]
    return list(CANDIDATES)


def find_lammps(executable: str | os.PathLike | None = None, *, need_granular: bool = True) -> LammpsInfo:
    """Locate LAMMPS (explicit path, $PBFWINDOW_LAMMPS, then lmp/lmp_serial/lmp_mpi on PATH).

    Raises InputError naming what is missing and how to install it.
    """
    tried = []
    for name in _candidates(executable):
        path = shutil.which(name) if os.sep not in name else (name if os.access(name, os.X_OK) else None)
        tried.append(name)
        if not path:
            continue
        path = str(Path(path).resolve()) if os.sep in name else path
        try:
            out = subprocess.run([path, "-h"], capture_output=True, text=True, timeout=60,
                                 stdin=subprocess.DEVNULL, env=run_env())
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise InputError("LAMMPS executable", path, f"could not be started ({exc})", INSTALL_HINT) from None
        version, date, packages, mpi = parse_help(out.stdout + out.stderr)
        info = LammpsInfo(path=path, version=version, date=date, packages=packages, mpi=mpi,
                          rules=LammpsRules.for_date(date), measured=date in MEASURED_VERSIONS)
        if need_granular:
            info.require("GRANULAR", "pair granular and granular walls")
        return info
    raise InputError("LAMMPS executable", ", ".join(tried), "not found", INSTALL_HINT)


def run_env() -> dict:
    """Environment for LAMMPS/mpirun: OpenMPI refuses root without these two variables."""
    env = dict(os.environ)
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def find_all_lammps(env_var: str = "PBFWINDOW_LAMMPS_TEST") -> list[LammpsInfo]:
    """Every usable LAMMPS: the one find_lammps() picks, then each path listed in
    $env_var (os.pathsep-separated), without repeats; the ones that fail are left out
    (tests and benchmarks run against all builds a machine has)."""
    found, seen = [], set()
    for name in [None] + [p for p in os.environ.get(env_var, "").split(os.pathsep) if p]:
        try:
            info = find_lammps(name)
        except InputError:
            continue
        if info.path not in seen:
            seen.add(info.path)
            found.append(info)
    return found
