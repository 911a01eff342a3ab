"""Notebook 05's scaling-factor sliders, tested where people use them: in JupyterLab in a browser.

JupyterLab is started on the loopback interface (random free port, a token, its own config, data,
runtime and IPython directories in a temporary folder, ``ROVLIB_QUICK=1``) on a copy of the notebook,
so no output reaches the repository; the copy ends at the slider panel (nbval runs the whole notebook).
Debian's headless Chromium, driven by Selenium through Debian's chromedriver (same source package, same
version), opens the notebook and runs all its cells. On the
paper preset's slider panel ("Tuning, interactively") the heading controller's error factor ke is
moved one step up with the keyboard, as a person would; the printed IAE and the plotted response must
change, the IAE must fall (a larger error factor turns faster: the notebook's tuning study has the
paper's (0.02, 0.01) on a ridge that a smaller ke leaves uphill and (0.04, 0.01) is among the best),
and both IAEs shown in the browser must equal ``tuning.step_response`` called here, in the test's
own process, to the printed precision.

Needs /usr/bin/chromium, /usr/bin/chromedriver (``make browser``, which ``make test`` runs, installs
them as root) and selenium (the ``test`` extra); skips, saying which is missing, without them.
Every wait is bounded by one deadline (``BUDGET_S``; Selenium's and chromedriver's own timeouts
bound starting the browser), and JupyterLab, its kernel and Chromium are stopped in teardown even
when the test fails. JupyterLab's and chromedriver's logs stay in the test's ``tmp_path``.
"""

from __future__ import annotations

import base64
import io
import json
import math
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # each test here takes over 3 s under make test

TOP = Path(__file__).resolve().parents[1]
NOTEBOOK = TOP / "notebooks" / "05_controller_tuning.ipynb"
CHROMIUM = Path(os.environ.get("ROVLIB_CHROMIUM", "/usr/bin/chromium"))
CHROMEDRIVER = Path(os.environ.get("ROVLIB_CHROMEDRIVER", "/usr/bin/chromedriver"))
# JupyterLab answering to the slider's redraw. The whole test took 55-81 s here (2 cores busy with
# other work, load 4-14, the test at nice 19), 35-57 s of it the notebook's own cells under
# ROVLIB_QUICK; about twice that before it fails.
BUDGET_S = 180.0

# The notebook's paper-preset slider panel and what its printed line says (cell "Tuning, interactively")
PANEL_SOURCE = "widgets.interactive(show_step"
LINE = re.compile(r"heading step, factors \((?P<ke>[-+.\deE]+), (?P<kd>[-+.\deE]+), (?P<ku>[-+.\deE]+)\): "
                  r"IAE (?P<iae>\d+\.\d{3}) deg s")
PAPER_HEADING = (0.02, 0.01, 1.0)
STEP_DURATION_S = 25.0                     # show_step's duration
LOG_MIN, LOG_STEP = -3.0, 0.05             # the ke slider: FloatLogSlider(base=10, min=-3, step=0.05)

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                  "--disable-quic", "--no-first-run", "--no-default-browser-check",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-extensions", "--disable-default-apps", "--window-size=1400,1000")

# Page-side helpers, evaluated in JupyterLab's page (LabApp.expose_app_in_browser gives
# window.jupyterapp). `panel` is the notebook's panel, `cell` the slider panel's cell.
JS_PRELUDE = """
const app = window.jupyterapp;
const panel = app && Array.from(app.shell.widgets('main')).find(
    w => w.context && w.context.path === arguments[0]);
const kernel = panel && panel.sessionContext.session && panel.sessionContext.session.kernel;
const cells = panel ? panel.content.widgets.filter(c => c.model.type === 'code') : [];
const cell = cells.find(c => c.model.sharedModel.getSource().includes(arguments[1]));
"""
JS_STATE = JS_PRELUDE + """
if (!panel) return {ready: false};
const out = cell && cell.node.querySelector('.widget-interact .widget-output');
const image = out && out.querySelector('img');
const slider = cell && Array.from(cell.node.querySelectorAll('.widget-slider')).find(
    s => s.querySelector('.widget-label').textContent.trim() === 'ke');
return {
  ready: true,
  kernel: kernel ? kernel.status : null,
  executed: cells.filter(c => c.model.executionCount !== null).length,
  code_cells: cells.length,
  errors: cells.flatMap(c => c.model.outputs.toJSON().filter(o => o.output_type === 'error')
                                 .map(o => o.ename + ': ' + o.evalue)),
  text: out ? out.innerText : null,
  image: image ? image.getAttribute('src') : null,
  readout: slider ? slider.querySelector('.widget-readout').textContent.trim() : null,
};
"""
JS_RUN_ALL = JS_PRELUDE + """
app.shell.activateById(panel.id);
app.commands.execute('notebook:run-all-cells');
"""
JS_KE_HANDLE = JS_PRELUDE + """
const slider = Array.from(cell.node.querySelectorAll('.widget-slider')).find(
    s => s.querySelector('.widget-label').textContent.trim() === 'ke');
const handle = slider.querySelector('.noUi-handle');
handle.scrollIntoView({block: 'center'});
handle.focus();
return handle;
"""


class Deadline:
    def __init__(self, seconds):
        self.start = time.monotonic()
        self.end = self.start + seconds

    def left(self):
        return self.end - time.monotonic()

    def wait(self, what, probe, done, interval=0.25, limit=None):
        """Poll ``probe()`` until ``done`` of what it returns; fail naming ``what`` and the last
        thing seen at the deadline (or after ``limit`` seconds, if sooner)."""
        end = min(self.end, time.monotonic() + limit) if limit else self.end
        seen = None
        while time.monotonic() < end:
            seen = probe()
            if done(seen):
                return seen
            time.sleep(interval)
        if isinstance(seen, dict) and seen.get("image"):
            seen = {**seen, "image": f"<{len(seen['image'])} characters>"}
        pytest.fail(f"timed out at {time.monotonic() - self.start:.0f} s waiting for "
                    f"{what}; last seen: {seen!r}")


def descendants(pid: int) -> set[tuple[int, str]]:
    """Every live process below ``pid`` as (pid, start time), from /proc (kernels run in a session
    of their own, so a process group would not reach them)."""
    children = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append((int(stat.parent.name), fields[19]))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child[0])
    return found


def kill_leftovers(recorded: set[tuple[int, str]]):
    """SIGKILL those of ``recorded`` still alive (the same process: same pid and start time)."""
    for pid, start in recorded:
        try:
            if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19] == start:
                os.kill(pid, signal.SIGKILL)
        except (OSError, IndexError):
            pass


def stop(process: subprocess.Popen, recorded: set[tuple[int, str]], grace: float = 15.0):
    """SIGTERM ``process`` (JupyterLab shuts its kernels down on it), wait, then SIGKILL it and
    those of its descendants, ``recorded`` before, still alive."""
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(grace)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5)
    kill_leftovers(recorded)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def png_pixels(src: str) -> np.ndarray:
    from PIL import Image

    assert src.startswith("data:image/png;base64,"), src[:40]
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1]))).convert("RGB"))


def shown(text: str) -> re.Match:
    match = LINE.search(text or "")
    assert match, f"the slider panel's output does not show the step's IAE line: {text!r}"
    return match


@pytest.fixture
def lab(tmp_path):
    """JupyterLab on 127.0.0.1 serving a copy of notebook 05: yields its process, base URL, token,
    the notebook's name and a set to which the test adds the processes it sees below JupyterLab
    (stopped with it)."""
    if not (CHROMIUM.is_file() and CHROMEDRIVER.is_file()):
        pytest.skip(f"needs {CHROMIUM} and {CHROMEDRIVER} (Debian's chromium and chromium-driver; "
                    f"as root: make browser)")
    pytest.importorskip("selenium", reason="needs selenium (the test extra: make test installs it)")
    pytest.importorskip("jupyterlab", reason="needs jupyterlab (the notebooks extra)")
    root, home = tmp_path / "root", tmp_path / "jupyter"
    root.mkdir()
    # the notebook up to and including the slider panel: what follows it does not touch the
    # panel, and nbval runs the whole notebook anyway (this saves ~40 s of make test)
    import nbformat

    notebook = nbformat.read(NOTEBOOK, as_version=4)
    panel = next(i for i, c in enumerate(notebook.cells) if PANEL_SOURCE in c.source)
    notebook.cells = notebook.cells[:panel + 1]
    nbformat.write(notebook, root / NOTEBOOK.name)
    # JupyterLab's own settings for this run: every cell in the DOM, no news or update checks
    settings = home / "config" / "lab" / "user-settings" / "@jupyterlab"
    for plugin, values in {"notebook-extension/tracker": {"windowingMode": "none"},
                           "apputils-extension/notification": {"fetchNews": "false",
                                                               "checkForUpdates": False}}.items():
        path = settings / f"{plugin}.jupyterlab-settings"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(values))
    port, token = free_port(), secrets.token_hex(16)
    env = {**os.environ, "ROVLIB_QUICK": "1", "TQDM_DISABLE": "1",
           "ROVLIB_FIGURES": str(tmp_path / "figures"),
           "JUPYTER_CONFIG_DIR": str(home / "config"), "JUPYTER_DATA_DIR": str(home / "data"),
           "JUPYTER_RUNTIME_DIR": str(home / "runtime"), "IPYTHONDIR": str(home / "ipython"),
           "MPLBACKEND": "module://matplotlib_inline.backend_inline"}
    log = (tmp_path / "jupyterlab.log").open("w")
    process = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1",
         f"--ServerApp.port={port}", "--ServerApp.port_retries=0",
         f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={root}",
         "--LabApp.expose_app_in_browser=True", "--LabApp.news_url=None",
         "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
         "--LabApp.extension_manager=readonly", "--ServerApp.terminals_enabled=False",
         "--allow-root"],  # the test machine's make test runs as root
        cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    leftovers = set()  # JupyterLab's kernel and the kernel's joblib workers, as the test sees them
    try:
        yield process, f"http://127.0.0.1:{port}", token, NOTEBOOK.name, leftovers
    finally:
        stop(process, leftovers | descendants(process.pid))
        log.close()


def test_moving_a_scaling_factor_slider_changes_the_plotted_step_and_its_iae(lab, tmp_path):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    from rovlib.studies import tuning

    process, base, token, name, leftovers = lab
    deadline = Deadline(BUDGET_S)

    def server_up():
        if process.poll() is not None:
            pytest.fail(f"JupyterLab exited with {process.returncode} "
                        f"(see {tmp_path / 'jupyterlab.log'})")
        try:
            with urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2) as reply:
                return reply.status == 200
        except OSError as error:
            return error
    deadline.wait("JupyterLab to answer on the loopback interface", server_up,
                  lambda up: up is True, limit=90)

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in CHROMIUM_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={tmp_path / 'chromium-profile'}")
    service = Service(str(CHROMEDRIVER), log_output=str(tmp_path / "chromedriver.log"))
    driver = webdriver.Chrome(service=service, options=options)
    try:
        driver.set_script_timeout(20)
        driver.set_page_load_timeout(max(5.0, min(60.0, deadline.left())))
        driver.get(f"{base}/lab/tree/{name}?token={token}")

        def state():
            try:
                return driver.execute_script(JS_STATE, name, PANEL_SOURCE)
            except Exception as error:  # the page still loading
                return {"ready": False, "error": str(error)[:200]}

        deadline.wait("the notebook to open with an idle kernel", state,
                      lambda s: s["ready"] and s["kernel"] == "idle", limit=90)
        leftovers |= descendants(process.pid)  # the kernel, from now on
        started = time.monotonic()
        driver.execute_script(JS_RUN_ALL, name, PANEL_SOURCE)

        def all_run(s):
            if s["ready"] and s["errors"]:
                pytest.fail(f"a notebook cell raised: {s['errors']}")
            return s["ready"] and s["kernel"] == "idle" and s["executed"] == s["code_cells"] \
                and bool(s["image"])
        before = deadline.wait("all cells to run and the slider panel to show its plot", state, all_run)
        run_all_s = time.monotonic() - started
        first = shown(before["text"])
        assert (float(first["ke"]), float(first["kd"]), float(first["ku"])) == PAPER_HEADING
        leftovers |= descendants(process.pid)  # joblib's workers too

        # one step up of the ke slider with the keyboard, as a person would
        # (focused, not clicked: a click on a noUiSlider handle is a drag of zero length, which
        # snaps the value to the step grid and reruns the step once more)
        handle = driver.execute_script(JS_KE_HANDLE, name, PANEL_SOURCE)
        assert driver.switch_to.active_element == handle, "the ke slider's handle did not take focus"
        ActionChains(driver).send_keys(Keys.ARROW_RIGHT).perform()
        moved = time.monotonic()

        def updated(s):
            return s["kernel"] == "idle" and bool(s["image"]) and s["image"] != before["image"] \
                and bool(LINE.search(s["text"] or "")) and shown(s["text"])["ke"] != first["ke"]
        after = deadline.wait("the slider panel to redraw after the slider moved", state, updated,
                              limit=60)
        update_s = time.monotonic() - moved
    finally:
        chromium = descendants(service.process.pid) if service.process else set()
        try:
            driver.quit()  # closes Chromium and stops chromedriver
        finally:
            kill_leftovers(chromium)

    second = shown(after["text"])
    assert after["readout"] != before["readout"], "the slider's readout did not move"
    # one step of the log slider from the paper's 0.02 (noUiSlider snaps to the step grid first)
    k = round((math.log10(PAPER_HEADING[0]) - LOG_MIN) / LOG_STEP)
    ke = 10 ** (LOG_MIN + (k + 1) * LOG_STEP)
    assert second["ke"] == f"{ke:g}" and (second["kd"], second["ku"]) == (first["kd"], first["ku"])

    # the plot changed: same size of figure, different pixels
    old, new = png_pixels(before["image"]), png_pixels(after["image"])
    assert old.shape == new.shape
    assert (old != new).any(axis=-1).mean() > 0.001, "the plotted response did not change"

    # the IAE changed, fell, and both equal rovlib's own step response at the printed precision
    old_iae, new_iae = float(first["iae"]), float(second["iae"])
    assert new_iae < old_iae, f"raising ke {first['ke']} -> {second['ke']} raised the IAE {old_iae} -> {new_iae}"
    for match, factors in ((first, PAPER_HEADING), (second, (ke, *PAPER_HEADING[1:]))):
        _, expected = tuning.step_response("heading", factors, duration=STEP_DURATION_S)
        assert match["iae"] == f"{expected:.3f}", (factors, match["iae"], expected)
    print(f"\nrun all cells {run_all_s:.1f} s, slider update {update_s:.1f} s; IAE {old_iae} -> "
          f"{new_iae} deg s for ke {first['ke']} -> {second['ke']}; {deadline.left():.0f} s of "
          f"{BUDGET_S:.0f} s left")
