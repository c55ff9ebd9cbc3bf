"""Fixtures for the LAMMPS backend tests: available executables and small cases.

Tests marked `lammps` run against every LAMMPS found: the one on PATH (lmp,
lmp_serial, lmp_mpi or $PBFWINDOW_LAMMPS) and any listed in
$PBFWINDOW_LAMMPS_TEST (os.pathsep-separated), and are skipped when none is.
"""

from __future__ import annotations


import pytest

from pbfwindow.spreading.lammps.detect import find_all_lammps

LAMMPS = find_all_lammps()


def pytest_generate_tests(metafunc):
    if "lmp" in metafunc.fixturenames:
        if LAMMPS:
            metafunc.parametrize("lmp", LAMMPS, ids=[f"lammps-{i.date.isoformat()}" for i in LAMMPS])
        else:
            metafunc.parametrize("lmp", [pytest.param(None, marks=pytest.mark.skip(
                reason="no LAMMPS executable (apt-get install lammps, or pip install 'pbfwindow[lammps]')"))])
