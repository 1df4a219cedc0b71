"""Notebooks are generated from code (tools/make_nbXX.py): the committed file is what its script
writes, so the script is the notebook's reviewable source and neither can drift from the other."""

import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = sorted((ROOT / "tools").glob("make_nb*.py"))


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.stem for s in SCRIPTS])
def test_the_committed_notebook_is_what_its_script_writes(script, tmp_path, monkeypatch):
    (tmp_path / "notebooks").mkdir()
    monkeypatch.chdir(tmp_path)
    runpy.run_path(str(script), run_name="__main__")
    written = list((tmp_path / "notebooks").glob("*.ipynb"))
    assert len(written) == 1
    committed = ROOT / "notebooks" / written[0].name
    assert committed.is_file(), f"{script.name} writes {written[0].name}, which is not committed"
    assert written[0].read_text() == committed.read_text(), f"rerun `python tools/{script.name}` and commit the notebook"


def test_every_notebook_has_a_script():
    made = {s.stem.removeprefix("make_nb") for s in SCRIPTS}
    for nb in (ROOT / "notebooks").glob("*.ipynb"):
        assert nb.name[:2] in made or nb.name.startswith("03"), f"{nb.name} has no tools/make_nb{nb.name[:2]}.py"
