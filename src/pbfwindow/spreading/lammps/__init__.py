"""LAMMPS backend: the built-in spreading case as a LAMMPS deck, run and read back.

find_lammps -> LammpsInfo; write_deck -> input deck; run_lammps -> LammpsRun;
read_dump -> ParticleState; run_spreading chains them (docs/lammps.md).
"""

from .contact import LammpsCoeffs, PairLaw, headon_restitution, lammps_coeffs
from .deck import pair_law, write_deck
from .detect import LammpsInfo, LammpsRules, find_lammps
from .run import (
           LammpsResult,
           LammpsRun,
           LammpsRunError,
           read_dump,
           run_lammps,
           run_spreading,
)
from .testcase import simple_bed

__all__ = [
           "LammpsCoeffs",
           "LammpsInfo",
           "LammpsResult",
           "LammpsRules",
           "LammpsRun",
           "LammpsRunError",
           "PairLaw",
           "find_lammps",
           "headon_restitution",
           "lammps_coeffs",
           "pair_law",
           "read_dump",
           "run_lammps",
           "run_spreading",
           "simple_bed",
           "write_deck",
]
