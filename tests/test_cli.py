import subprocess
import sys

from pdlib import cli


def test_info(capsys):
    assert cli.main(["info"]) == 0
    out = capsys.readouterr().out
    assert "mujoco" in out and "OpenGL backend" in out and "motion clips (15)" in out


def test_python_dash_m():
    r = subprocess.run([sys.executable, "-m", "pdlib", "--version"], capture_output=True, text=True, check=True)
    assert r.stdout.startswith("pdlib ")


def test_reproduce_quick_writes_figures(figdir):
    assert cli.main(["reproduce", "--profile", "quick", "--only", "fig09"]) == 0
    assert (figdir / "fig09_morphologies.png").stat().st_size > 10_000


def test_reproduce_unknown_figure(capsys):
    assert cli.main(["reproduce", "--only", "fig99"]) == 2
    assert "unknown figure" in capsys.readouterr().err
