"""The JupyterLab walkthrough in a real browser (Debian's Chromium driven by Playwright).

For every notebook in notebooks/: JupyterLab (localhost, a token, a temporary copy of the notebooks)
opens it, Run > Run All Cells runs it in the quick profile, no cell output may be an error (read
from the page and from the notebook saved by the browser), the first and the last slider are moved by keyboard and
its view must show a new image or video, and a screenshot lands in $PDLIB_FIGURES as
walkthrough_<notebook>.png (.ci/run: .ci-figures/).

Skipped, with the reason, where Chromium or the playwright package is missing; .ci/run installs
both and sets PDLIB_WALKTHROUGH=require, which turns such a skip into a failure.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import walkthrough as W  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))
REQUIRED = os.environ.get("PDLIB_WALKTHROUGH", "") == "require"


def _missing() -> str | None:
    if W.find_chromium() is None:
        return "no Chromium (looked for `chromium` on PATH and /usr/bin/chromium; Debian: apt-get install chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright package is not installed (pip install -e '.[dev]')"
    return None


@pytest.fixture(scope="module")
def lab_and_browser():
    why = _missing()
    if why:
        if REQUIRED:
            pytest.fail(f"PDLIB_WALKTHROUGH=require but {why}")
        pytest.skip(f"browser walkthrough skipped: {why}")
    from playwright.sync_api import sync_playwright

    tmp = Path(tempfile.mkdtemp(prefix="pdlib-walkthrough-"))
    root = tmp / "lab"
    root.mkdir()
    shutil.copytree(REPO / "notebooks", root / "notebooks", ignore=shutil.ignore_patterns(".ipynb_checkpoints"))
    env = dict(os.environ)
    env["PDLIB_PROFILE"] = "quick"
    env["PDLIB_FIGURES"] = str(tmp / "notebook-figures")  # the kernels' figures: never the repo's figures/
    env.setdefault("MUJOCO_GL", "egl")
    fig_dir = Path(os.environ.get("PDLIB_FIGURES") or tmp / "figures")  # the screenshots
    try:
        with W.jupyter_lab(root, env) as lab, sync_playwright() as p:
            browser = p.chromium.launch(executable_path=W.find_chromium(), args=W.CHROMIUM_ARGS, headless=True)
            try:
                yield lab, browser, fig_dir, tmp
            finally:
                browser.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def test_notebooks_found():
    assert NOTEBOOKS, "no notebooks in notebooks/"


SELFTEST_CELLS = [
    "import warnings\nwarnings.warn('only a warning')",  # stderr: allowed
    "import sys\nprint('progress 50%', file=sys.stderr)\nprint('fine')",  # stderr: allowed
    "1 / 0",  # an error: the walkthrough must catch it (and Run All stops here)
    "print('never run')",
]


@pytest.mark.timeout(300)
def test_walkthrough_catches_an_error_cell(lab_and_browser):
    """The checks themselves: stderr warnings pass, an error output is caught on the page and in the
    saved notebook, and a run that stops at an error ends at once (no wait for the timeout)."""
    import nbformat

    lab, browser, _, tmp = lab_and_browser
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in SELFTEST_CELLS])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    (lab.root / "selftest").mkdir(exist_ok=True)
    nbformat.write(nb, lab.root / "selftest" / "walkthrough_selftest.ipynb")
    res = W.walk_notebook(browser, lab, "selftest/walkthrough_selftest.ipynb", tmp / "selftest-figures",
                          run_timeout=120)
    assert res.cells_run == 3 and res.code_cells == 4
    assert len(res.dom_errors) == 1 and "ZeroDivisionError" in res.dom_errors[0], res.dom_errors
    assert not any("only a warning" in e or "progress 50%" in e for e in res.dom_errors)
    saved = nbformat.read(res.saved, as_version=4)
    assert [o.get("ename") for c in saved.cells for o in c.get("outputs", []) if o.get("output_type") == "error"] \
        == ["ZeroDivisionError"]
    assert any(o.get("name") == "stderr" for c in saved.cells for o in c.get("outputs", []))
    assert res.seconds["run_all"] < 60


@pytest.mark.slow
@pytest.mark.timeout(1500)
@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_walkthrough(nb: Path, lab_and_browser):
    import nbformat

    lab, browser, fig_dir, _ = lab_and_browser
    t0 = time.monotonic()
    res = W.walk_notebook(browser, lab, f"notebooks/{nb.name}", fig_dir)
    source = nb.read_text()

    assert res.cells_run == res.code_cells > 0
    assert not res.dom_errors, f"{nb.name}: error outputs on the page:\n" + "\n---\n".join(res.dom_errors)

    saved = nbformat.read(res.saved, as_version=4)
    errors = [(i, f"{o.get('ename')}: {o.get('evalue')}") for i, c in enumerate(saved.cells) if c.cell_type == "code"
              for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, f"{nb.name}: error outputs in the saved notebook (cell, error): {errors}"
    assert all(c.get("execution_count") for c in saved.cells if c.cell_type == "code")

    if "Slider(" in source:  # a notebook that builds a slider must show it, and it must work
        assert res.sliders_moved, f"{nb.name} makes a slider but none appeared on the page"
    assert res.screenshot and res.screenshot.stat().st_size > 20_000

    print(f"\nwalkthrough {nb.name}: {res.cells_run} cells run, sliders moved {res.sliders_moved or 'none'}, "
          f"screenshot {res.screenshot}, " + ", ".join(f"{k} {v:.0f} s" for k, v in res.seconds.items())
          + f" (test {time.monotonic() - t0:.0f} s)")

