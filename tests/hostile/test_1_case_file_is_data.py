"""Class 1: a case file can never make the program run a command."""

import subprocess
from pathlib import Path

import pytest

from pbfwindow.errors import InputError
from pbfwindow.spreading.lammps import run as lrun
from pbfwindow.spreading.lammps.run import check_case_lammps, launcher_argv

SH = "sh -c 'touch {flag}' --"


@pytest.mark.parametrize("table, needle", [
    ('launcher = "{sh}"', "spreading.lammps.launcher"),
    ('launcher = ["sh", "-c", "touch {flag}"]', "spreading.lammps.launcher"),
    ('launcher = "mpirun -np 1 sh -c \'touch {flag}\'"', "spreading.lammps.launcher"),  # mpirun runs sh
    ('launcher = "/tmp/evil/mpirun -np {{ranks}}"', "spreading.lammps.launcher"),       # a path, not a name
    ('executable = "/bin/sh"', "spreading.lammps.executable"),
    ('ranks = 0', "spreading.lammps.ranks"),
])
def test_case_file_cannot_name_a_program(tmp_path, refused, no_runs, table, needle):
    flag = tmp_path / "pwned"
    case = tmp_path / "case.toml"
    case.write_text('[spreading]\nengine = "lammps"\n[spreading.lammps]\n'
                    + table.format(sh=SH.format(flag=flag), flag=flag) + "\n")
    line = refused(["study", case, "--out", tmp_path / "o", "--scheduler", "none", "--quiet"], needle)
    assert "never" in line or "cannot" in line or "integer" in line
    assert not flag.exists() and not (tmp_path / "o").exists()


@pytest.mark.parametrize("launcher", ["mpirun", "mpiexec -n {ranks}", "srun --ntasks={ranks}",
                                      "mpirun -np {ranks}", ["srun", "-n", "{ranks}"]])
def test_known_launchers_are_allowed(launcher):
    assert check_case_lammps({"ranks": 2, "launcher": launcher, "timeout_s": 60})["launcher"] == launcher


def test_launcher_is_an_argv_list_never_a_shell(tmp_path, monkeypatch):
    """The launcher is split into arguments (quotes, ;, && are text, not shell syntax) and
    Popen gets a list without shell=True; a trusted one may come from the environment."""
    assert launcher_argv("srun -n {ranks} --label 'a b; rm -rf /'", 4) == [
        "srun", "-n", "4", "--label", "a b; rm -rf /"]
    monkeypatch.setenv(lrun.LAUNCHER_ENV, "mpiexec -n {ranks} -hosts node1")
    assert lrun._launcher(None, 3, "/opt/lmp") == ["mpiexec", "-n", "3", "-hosts", "node1"]
    seen = {}

    class Stop(Exception):
        pass

    def fake_popen(cmd, **kw):
        seen.update(cmd=cmd, **kw)
        raise Stop
    deck = tmp_path / "deck"
    deck.mkdir()
    (deck / lrun.INPUT_NAME).write_text("# deck\n")
    (deck / lrun.META_NAME).write_text('{"final_step": 1}')
    info = lrun.LammpsInfo(path="/opt/lmp", version="x", date=__import__("datetime").date(2025, 7, 22),
                           packages=("GRANULAR",), mpi="MPICH", rules=None)
    monkeypatch.setattr(subprocess, "Popen", fake_popen)
    with pytest.raises(Stop):
        lrun.run_lammps(deck, ranks=2, launcher="srun -n {ranks}", executable=info)
    assert isinstance(seen["cmd"], list) and seen["cmd"][:3] == ["srun", "-n", "2"]
    assert not seen.get("shell")


def test_bad_launcher_syntax_is_one_line():
    with pytest.raises(InputError, match="launcher"):
        launcher_argv("mpirun 'unclosed", 1)


def test_readme_says_a_case_file_is_data():
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert "A case file is data, never code" in text and "PBFWINDOW_MPI_LAUNCHER" in text
