"""The JupyterLab walkthrough driver used by tests/test_walkthrough.py.

It does what a person would: starts JupyterLab on localhost with a token (serving a temporary copy
of notebooks/, so no outputs ever land in the repository), opens each notebook in Debian's Chromium
through Playwright (its ``executable_path``: nothing is downloaded at run time), runs all cells from
the Run menu, reads the page for error outputs, moves the first and the last slider and waits for the slider's view to
show a new image or video, takes a screenshot, saves the notebook (Ctrl+S) and hands the saved
``.ipynb`` back for an nbformat check.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

# Chromium, headless, in this sandbox: without the background-networking flags it tries to reach
# Google's services, its connections are refused and it stalls.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
]

# JupyterLab settings for the walkthrough (a temporary settings folder, never the user's):
# no news or update checks (no network here), and every cell kept in the page (the default
# windowing may detach off-screen cells, which would hide their outputs from the checks).
LAB_SETTINGS = {
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings": {"fetchNews": "false", "checkForUpdates": False},
    "@jupyterlab/notebook-extension/tracker.jupyterlab-settings": {"windowingMode": "none"},
}


def find_chromium() -> str | None:
    for cand in (os.environ.get("PDLIB_CHROMIUM"), shutil.which("chromium"), "/usr/bin/chromium"):
        if cand and os.path.isfile(cand) and os.access(cand, os.X_OK):
            return cand
    return None


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Lab:
    url: str  # http://127.0.0.1:PORT
    token: str
    root: Path  # the folder the server serves (a temporary copy)
    log: Path

    def api(self, method: str, path: str, body: dict | None = None, timeout: float = 10.0):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(
            f"{self.url}{path}", data=data, method=method,
            headers={"Authorization": f"token {self.token}", "Content-Type": "application/json"},
        )
        with urllib.request.urlopen(req, timeout=timeout) as r:
            raw = r.read()
        return json.loads(raw) if raw else None

    def log_tail(self, n: int = 40) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""

    def shutdown_kernels(self) -> None:
        for s in self.api("GET", "/api/sessions"):
            try:
                self.api("DELETE", f"/api/sessions/{s['id']}")
            except Exception:  # noqa: BLE001 - best effort between notebooks
                pass


@contextmanager
def jupyter_lab(root: Path, env: dict[str, str], start_timeout: float = 120.0):
    """JupyterLab serving ``root`` on 127.0.0.1 with a random token; stopped on exit, failure or not."""
    token = secrets.token_hex(16)
    port = free_port()
    home = root.parent / "jupyter-home"
    settings = home / "lab-user-settings"
    for rel, value in LAB_SETTINGS.items():
        p = settings / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(value))
    env = {
        **env,
        "JUPYTER_CONFIG_DIR": str(home / "config"),
        "JUPYTER_RUNTIME_DIR": str(home / "runtime"),
        "JUPYTER_DATA_DIR": str(home / "data"),  # the notebook-signing key, not in ~/.local
        "JUPYTERLAB_SETTINGS_DIR": str(settings),
        "JUPYTERLAB_WORKSPACES_DIR": str(home / "workspaces"),
        "IPYTHONDIR": str(home / "ipython"),
    }
    log = root.parent / "jupyter-lab.log"
    cmd = [
        sys.executable, "-m", "jupyter", "lab", "--no-browser",
        "--ip=127.0.0.1", f"--port={port}", "--port-retries=0",
        f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={root}",
        "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
        "--LabApp.extension_manager=readonly",  # no PyPI look-ups for the extension manager
    ]
    if hasattr(os, "geteuid") and os.geteuid() == 0:  # CI and these machines run as root
        cmd.append("--allow-root")
    with open(log, "wb") as logf:
        proc = subprocess.Popen(cmd, env=env, cwd=root, stdout=logf, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    lab = Lab(url=f"http://127.0.0.1:{port}", token=token, root=root, log=log)
    try:
        deadline = time.monotonic() + start_timeout
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"JupyterLab exited ({proc.returncode}) before answering:\n{lab.log_tail()}")
            try:
                lab.api("GET", "/api/status", timeout=2)
                break
            except Exception:  # noqa: BLE001 - not up yet
                if time.monotonic() > deadline:
                    raise RuntimeError(f"JupyterLab did not answer /api/status in {start_timeout:.0f} s:\n{lab.log_tail()}")
                time.sleep(0.5)
        yield lab
    finally:
        _stop(proc)


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM to the server's own process group (its kernels included), SIGKILL if it lingers."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pass
    try:  # kernels the server started sit in the same process group
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait(timeout=10)


@dataclass
class NotebookRun:
    name: str
    code_cells: int = 0
    cells_run: int = 0
    dom_errors: list[str] = field(default_factory=list)
    sliders_moved: list[str] = field(default_factory=list)  # "name: a -> b (img|video)"
    screenshot: Path | None = None
    saved: Path | None = None
    seconds: dict[str, float] = field(default_factory=dict)


# --- the page -----------------------------------------------------------------------------

_PROMPTS_JS = """() => Array.from(document.querySelectorAll(
    '.jp-NotebookPanel:not(.lm-mod-hidden) .jp-Notebook .jp-CodeCell .jp-InputArea-prompt'))
    .map(e => e.textContent.trim())"""

# Error outputs: JupyterLab renders a traceback with the stderr MIME type, as it does stream
# stderr (warnings, progress bars: allowed), so an error is told by its text: IPython's traceback
# banner or "Traceback (most recent call last)".
_ERRORS_JS = """() => Array.from(document.querySelectorAll(
    '.jp-NotebookPanel:not(.lm-mod-hidden) .jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"]'))
    .map(e => e.textContent)
    .filter(t => /Traceback \\(most recent call last\\)|^-{20,}\\s*\\n?\\s*\\w+(Error|Exception|Interrupt)\\b/m.test(t))
    .map(t => t.slice(0, 2000))"""

# the media of each slider's view: the interact box (a VBox) that holds the slider and an Output
_MEDIA_JS = """(i) => {
    const box = document.querySelectorAll('.jp-NotebookPanel:not(.lm-mod-hidden) .widget-slider')[i]
        .closest('.widget-vbox, .widget-box, .jp-OutputArea-output');
    return Array.from(box.querySelectorAll('img, video, video source')).map(e => ({
        tag: e.tagName.toLowerCase(), src: (e.getAttribute('src') || '').slice(-200),
        len: (e.getAttribute('src') || '').length, old: e.dataset.walkthroughOld === '1'}));
}"""

_MARK_OLD_JS = """(i) => {
    const box = document.querySelectorAll('.jp-NotebookPanel:not(.lm-mod-hidden) .widget-slider')[i]
        .closest('.widget-vbox, .widget-box, .jp-OutputArea-output');
    box.querySelectorAll('img, video, video source').forEach(e => { e.dataset.walkthroughOld = '1'; });
}"""


def _kernel_status(page) -> str:
    """The notebook's kernel state as the page shows it: the toolbar's indicator, but "" until the
    status bar names a kernel (before it connects the indicator already reads "idle")."""
    return page.evaluate("""() => {
        const ind = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden) .jp-Notebook-ExecutionIndicator');
        const bar = Array.from(document.querySelectorAll('.jp-StatusBar-TextItem')).map(e => e.textContent.trim());
        // the kernel item reads "Python 3 (ipykernel) | Idle" ("No Kernel | Initializing" at first)
        if (!ind || !bar.some(t => !t.startsWith('No Kernel') && /\\| (Idle|Busy)$/.test(t))) return '';
        return ind.getAttribute('data-status') || '';
    }""")


def _dialog_text(page) -> str | None:
    d = page.locator(".jp-Dialog")
    return d.first.inner_text() if d.count() else None


def wait_kernel_idle(page, lab: Lab | None = None, rel: str | None = None, timeout: float = 180) -> None:
    """Until the page shows a connected, idle kernel (and, given ``lab``, the server's session for
    ``rel`` has a kernel that is idle)."""
    deadline = time.monotonic() + timeout
    while True:
        ok = _kernel_status(page) == "idle"
        if ok and lab is not None:
            states = [s["kernel"]["execution_state"] for s in lab.api("GET", "/api/sessions")
                      if s.get("path") == rel and s.get("kernel")]
            ok = states == ["idle"]
        if ok:
            return
        dialog = _dialog_text(page)
        if dialog:
            raise RuntimeError(f"a dialog came up while waiting for the kernel: {dialog!r}")
        if time.monotonic() > deadline:
            raise TimeoutError(f"kernel not idle after {timeout:.0f} s (page status {_kernel_status(page)!r})")
        page.wait_for_timeout(250)


def wait_all_run(page, n_code: int, timeout: float, start_timeout: float = 60) -> list[str]:
    """Until every code cell has an execution count ("[12]:"), or the run stopped at an error (Run All
    skips the cells after one), and the kernel is idle again. Fails early if no cell starts within
    ``start_timeout`` s or a dialog (kernel died, ...) comes up. Returns the prompts."""
    t0 = time.monotonic()
    started = False
    stable = 0
    while True:
        prompts = page.evaluate(_PROMPTS_JS)
        started = started or any(p != "[ ]:" for p in prompts)
        numbered = [bool(re.fullmatch(r"\[\d+\]:", p)) for p in prompts]
        done = len(prompts) == n_code and all(numbered)
        if not done and started and "[*]:" not in prompts and any(numbered):
            done = bool(page.evaluate(_ERRORS_JS))  # stopped at an error: the checks will say which
        if done and _kernel_status(page) == "idle":
            stable += 1
            if stable >= 3:  # idle for three polls in a row: not between two cells
                return prompts
        else:
            stable = 0
        dialog = _dialog_text(page)
        if dialog:
            raise RuntimeError(f"a dialog came up while running the cells: {dialog!r}; prompts {prompts}")
        waited = time.monotonic() - t0
        if not started and waited > start_timeout:
            raise TimeoutError(f"Run All Cells started no cell in {start_timeout:.0f} s; prompts {prompts}")
        if waited > timeout:
            raise TimeoutError(f"cells not all run after {timeout:.0f} s; prompts {prompts}, "
                               f"kernel {_kernel_status(page)!r}")
        page.wait_for_timeout(500)


def run_all_from_menu(page) -> None:
    page.locator(".lm-MenuBar-item", has_text=re.compile(r"^Run$")).first.click()
    menu = page.locator(".lm-Menu").last
    menu.locator(".lm-Menu-item", has=page.locator(".lm-Menu-itemLabel", has_text=re.compile(r"^Run All Cells$"))).first.click()


def move_slider(page, i: int, timeout: float) -> str:
    """Keyboard on the i-th slider's handle (a step right, or left at the maximum); waits for its view
    to show a new <img>/<video> whose source differs from the old one. Returns a description."""
    slider = page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .widget-slider").nth(i)
    slider.scroll_into_view_if_needed()
    name = (slider.locator(".widget-label").first.text_content() or f"slider {i}").strip()
    handle = slider.locator(".noUi-handle").first
    before_val = handle.get_attribute("aria-valuenow")
    vmax = handle.get_attribute("aria-valuemax")
    before = page.evaluate(_MEDIA_JS, i)
    if not before:
        raise AssertionError(f"slider {name!r}: its view shows no image or video before the move")
    page.evaluate(_MARK_OLD_JS, i)
    key = "ArrowLeft" if before_val is not None and vmax is not None and float(before_val) >= float(vmax) else "ArrowRight"
    handle.focus()
    after_val, presses = before_val, 0
    while after_val == before_val and presses < 25:  # a fine step (0.005 on a 1.4-2.0 m range) shows in
        handle.press(key)                           # aria-valuenow, which has fewer digits, after a few
        presses += 1
        after_val = handle.get_attribute("aria-valuenow")
    if after_val == before_val:
        raise AssertionError(f"slider {name!r}: {presses} x {key} did not change its value ({before_val})")
    old_srcs = {(m["src"], m["len"]) for m in before}
    deadline = time.monotonic() + timeout
    while True:
        now = page.evaluate(_MEDIA_JS, i)
        fresh = [m for m in now if not m["old"] and m["len"] > 0 and (m["src"], m["len"]) not in old_srcs]
        if fresh:
            break
        if time.monotonic() > deadline:
            raise AssertionError(f"slider {name!r} moved {before_val} -> {after_val}, but no new image or video "
                                 f"appeared in {timeout:.0f} s (media now: {[(m['tag'], m['old']) for m in now]})")
        page.wait_for_timeout(250)
    tags = sorted({"video" if m["tag"] == "source" else m["tag"] for m in fresh})
    return f"{name}: {before_val} -> {after_val} (new {'/'.join(tags)})"


def save_notebook(page, path: Path, n_run: int, timeout: float = 60.0) -> None:
    """Ctrl+S in the page; waits for the file on disk to hold the execution counts of the cells run."""
    mtime0 = path.stat().st_mtime_ns
    page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .jp-Notebook").first.click(position={"x": 5, "y": 5})
    page.keyboard.press("Control+s")
    deadline = time.monotonic() + timeout
    while True:
        if path.stat().st_mtime_ns != mtime0:
            try:
                nb = json.loads(path.read_text())
                counts = [c.get("execution_count") for c in nb["cells"] if c["cell_type"] == "code"]
                if sum(bool(c) for c in counts) == n_run:
                    return
            except (ValueError, KeyError):
                pass  # being written
        if time.monotonic() > deadline:
            raise TimeoutError(f"{path.name} not saved with its outputs in {timeout:.0f} s")
        page.wait_for_timeout(250)


def walk_notebook(browser, lab: Lab, rel: str, fig_dir: Path, run_timeout: float = 900.0,
                  slider_timeout: float = 180.0) -> NotebookRun:
    """Open ``rel`` (relative to the served root) in a fresh page, run all, check, move sliders, screenshot."""
    import nbformat

    path = lab.root / rel
    src_nb = nbformat.read(path, as_version=4)
    res = NotebookRun(name=Path(rel).stem, code_cells=sum(c.cell_type == "code" for c in src_nb.cells))
    ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = ctx.new_page()
    page_errors: list[str] = []
    page.on("pageerror", lambda e: page_errors.append(str(e)))
    t0 = time.monotonic()
    try:
        # a workspace of its own: JupyterLab would otherwise reopen the previous notebook's tab (and its kernel)
        page.goto(f"{lab.url}/lab/workspaces/walkthrough-{res.name}/tree/{rel}?reset&token={lab.token}",
                  wait_until="domcontentloaded", timeout=120_000)
        page.locator(".jp-NotebookPanel .jp-Notebook .jp-Cell").first.wait_for(timeout=120_000)
        wait_kernel_idle(page, lab, rel, timeout=180)
        res.seconds["open"] = time.monotonic() - t0

        t1 = time.monotonic()
        run_all_from_menu(page)
        prompts = wait_all_run(page, res.code_cells, timeout=run_timeout)
        res.cells_run = sum(bool(re.fullmatch(r"\[\d+\]:", p)) for p in prompts)
        res.seconds["run_all"] = time.monotonic() - t1
        res.dom_errors = page.evaluate(_ERRORS_JS)
        others = [s["path"] for s in lab.api("GET", "/api/sessions") if s.get("path") != rel]
        if others:
            raise AssertionError(f"other kernels ran beside {rel}: {others}")

        t2 = time.monotonic()
        n_sliders = page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .widget-slider").count()
        for i in sorted({0, n_sliders - 1}) if n_sliders else []:  # the first and the last slider of the notebook
            res.sliders_moved.append(move_slider(page, i, timeout=slider_timeout))
            wait_kernel_idle(page, timeout=slider_timeout)
        res.seconds["sliders"] = time.monotonic() - t2
        res.dom_errors += [e for e in page.evaluate(_ERRORS_JS) if e not in res.dom_errors]  # in the new views

        res.screenshot = screenshot(page, fig_dir / f"walkthrough_{res.name}.png")
        save_notebook(page, path, res.cells_run)
        res.saved = path
    except Exception as e:
        try:  # what the page showed when it failed
            screenshot(page, fig_dir / f"walkthrough_{res.name}_FAILED.png")
        except Exception:  # noqa: BLE001
            pass
        raise type(e)(f"{e}\n-- page errors: {page_errors[-5:]}\n-- JupyterLab log:\n{lab.log_tail()}") from e
    finally:
        res.seconds["total"] = time.monotonic() - t0
        ctx.close()
        lab.shutdown_kernels()
    return res


def screenshot(page, out: Path) -> Path:
    """The whole notebook in one picture: the viewport is made as tall as the notebook (capped), since
    JupyterLab scrolls inside its panel and a plain full-page shot would show one screen of it."""
    out.parent.mkdir(parents=True, exist_ok=True)
    h = page.evaluate("""() => {
        const nb = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden) .jp-WindowedPanel-outer')
              || document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden) .jp-Notebook');
        return nb ? nb.scrollHeight : 0; }""")
    vp = page.viewport_size or {"width": 1400, "height": 1000}
    page.set_viewport_size({"width": vp["width"], "height": int(min(max(h + 200, vp["height"]), 14000))})
    page.wait_for_timeout(1000)  # relayout
    page.evaluate("""() => document.querySelectorAll('.jp-NotebookPanel:not(.lm-mod-hidden) .jp-WindowedPanel-outer')
        .forEach(e => { e.scrollTop = 0; })""")  # from the top: the run and the sliders scrolled it down
    page.wait_for_timeout(1000)
    page.screenshot(path=str(out), full_page=True)
    page.set_viewport_size(vp)
    return out
