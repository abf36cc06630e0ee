"""The notebooks as a user meets them: JupyterLab in a real (headless) Chromium, driven through its UI.

``make test-browser`` runs this file; ``make test`` does not collect it (``norecursedirs`` in
``pyproject.toml``). For each notebook of :data:`NOTEBOOKS` (FAST mode, a temporary copy):

1. open it in JupyterLab and check that every cell is shown;
2. run all cells from the menu (Run > Run All Cells) and wait until the kernel is idle with no cell
   queued: the prompts (``[*]``), the notebook's execution indicator and the REST API's kernel
   ``execution_state`` must all agree; no fixed sleeps;
3. check that every code cell ran, that no output is an error or stderr (JupyterLab renders both as
   ``application/vnd.jupyter.stderr``), and that the figures are shown as images;
4. move each ipywidgets slider by keyboard (focus the handle, ArrowRight) and check that its output
   changed (required in :data:`SLIDER_REQUIRED`);
5. drag each interactive 3-D scene (a ``<canvas>`` in an output, also inside an output's iframe) with
   the mouse and check its pixels changed. A notebook whose scenes are static images has no canvas:
   this step then prints a note and checks nothing else.

Chromium is Debian's (``/usr/bin/chromium``; ``make test-browser`` installs it when missing) driven
by Playwright, which downloads no browser here. It has no GPU: WebGL runs on SwiftShader, Chromium's
software renderer. Screenshots go to a temporary folder; on a failure the test prints their paths,
the browser's console and the end of the server's log.
"""

from __future__ import annotations

import contextlib
import io
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import sync_playwright  # the browser extra; missing, the module fails (no skip)

from tests.helpers.jupyterlab import LabServer

pytestmark = pytest.mark.slow

NOTEBOOKS_DIR = Path(__file__).resolve().parents[2] / "notebooks"
NOTEBOOKS = ("00_tour.ipynb", "03_calibration_concepts.ipynb")
SLIDER_REQUIRED = {"03_calibration_concepts.ipynb"}  # notebooks that must offer a slider
CHROMIUM = Path("/usr/bin/chromium")  # Debian's package `chromium`
CHROMIUM_ARGS = [
    "--no-sandbox",  # the page is the local server's own; as root (CI, containers) the sandbox cannot start
    "--disable-dev-shm-usage",  # containers' /dev/shm is small
    "--enable-webgl",
    "--ignore-gpu-blocklist",
    "--use-angle=swiftshader",  # no GPU: WebGL on SwiftShader, the software renderer
    "--enable-unsafe-swiftshader",
]
OPEN_TIMEOUT_S = 60.0
RUN_ALL_TIMEOUT_S = 180.0
WIDGET_TIMEOUT_S = 60.0

# JavaScript run in the page. A code cell's prompt reads "[ ]:" (not run), "[*]:" (queued or running)
# or "[n]:" (run).
JS_PROMPTS = (
    "() => [...document.querySelectorAll('.jp-CodeCell .jp-InputPrompt')].map(e => e.textContent.trim())"
)
JS_STARTED = f"() => ({JS_PROMPTS})().some(p => p.includes('*') || /\\d/.test(p))"
JS_SETTLED = """() => {
  const indicator = document.querySelector('.jp-NotebookPanel .jp-Notebook-ExecutionIndicator');
  const prompts = [...document.querySelectorAll('.jp-CodeCell .jp-InputPrompt')];
  return indicator?.dataset.status === 'idle' && !prompts.some(e => e.textContent.includes('*'));
}"""
JS_BAD_OUTPUTS = """() => [...document.querySelectorAll('.jp-OutputArea-output')]
  .filter(e => /error|stderr/.test(e.dataset.mimeType || ''))
  .map(e => e.textContent.slice(0, 2000))"""
JS_IMAGES = """() => [...document.querySelectorAll('.jp-OutputArea-output img')]
  .map(img => img.complete && img.naturalWidth > 0)"""
# What a slider's cell shows besides the slider: its Output widgets and every image of its outputs.
JS_CELL_SIGNATURE = """(handle) => {
  const area = handle.closest('.jp-Cell').querySelector('.jp-Cell-outputArea');
  const outs = [...area.querySelectorAll('.widget-output')].map(e => e.innerHTML);
  const imgs = [...area.querySelectorAll('img')].map(e => e.src);
  return JSON.stringify([outs, imgs]);
}"""
# Whether a canvas is on screen in its frame and the topmost element at its centre (so a drag reaches it).
JS_TAKES_MOUSE = """(e) => {
  const r = e.getBoundingClientRect();
  if (r.width < 50 || r.height < 50) return false;
  const top = e.ownerDocument.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);
  return !!top && (top === e || e.contains(top));
}"""


@pytest.fixture(scope="module")
def lab():
    """JupyterLab over copies of :data:`NOTEBOOKS` (see :class:`tests.helpers.jupyterlab.LabServer`)."""
    with LabServer([NOTEBOOKS_DIR / name for name in NOTEBOOKS]) as server:
        yield server


@pytest.fixture(scope="module")
def browser():
    """Debian's Chromium, headless, through Playwright; a missing Chromium fails (never skips)."""
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium)")
    with sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


@pytest.fixture(scope="module")
def shots() -> Path:
    """The folder the screenshots go to (printed, and kept for a look afterwards)."""
    folder = Path(tempfile.mkdtemp(prefix="endolab-browser-shots-"))
    print(f"\nscreenshots: {folder}")
    return folder


class NotebookUI:
    """One notebook open in a JupyterLab tab; each step leaves a screenshot in ``shots``."""

    def __init__(self, page, lab: LabServer, name: str, shots: Path):
        self.page, self.lab, self.name, self.shots = page, lab, name, shots
        self.stem = Path(name).stem

    def shot(self, label: str, element=None) -> Path:
        path = self.shots / f"{self.stem}_{len(list(self.shots.glob(self.stem + '_*'))) + 1:02d}_{label}.png"
        (element or self.page).screenshot(path=path)
        return path

    def open(self) -> None:
        """Open the notebook and wait for all its cells and an idle kernel."""
        n_cells = len(json.loads((self.lab.root / self.name).read_text())["cells"])
        self.page.goto(self.lab.lab_url(self.name))
        self.page.wait_for_function(
            "n => document.querySelectorAll('.jp-NotebookPanel .jp-Cell').length === n",
            arg=n_cells,
            timeout=OPEN_TIMEOUT_S * 1000,
        )
        self.wait_idle(OPEN_TIMEOUT_S)
        self.shot("opened")

    def wait_idle(self, timeout_s: float) -> None:
        """Wait until no cell is queued and the kernel is idle, in the page and in the REST API."""
        deadline = time.monotonic() + timeout_s
        while True:
            left_ms = max(1.0, (deadline - time.monotonic()) * 1000)
            self.page.wait_for_function(JS_SETTLED, timeout=left_ms)
            if self.lab.kernel_state(self.name) == "idle" and self.page.evaluate(JS_SETTLED):
                return
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"{self.name}: the kernel is {self.lab.kernel_state(self.name)!r}, not idle"
                )
            # The REST API lags the page by a message: wait for the next animation frame, then ask again.
            self.page.evaluate("() => new Promise(requestAnimationFrame)")

    def run_all(self) -> float:
        """Run > Run All Cells, wait until the kernel is idle again; the time it took, s."""
        start = time.monotonic()
        self.page.locator(".lm-MenuBar-item").get_by_text("Run", exact=True).click()
        self.page.locator(".lm-Menu-itemLabel").get_by_text("Run All Cells", exact=True).click()
        self.page.wait_for_function(JS_STARTED, timeout=OPEN_TIMEOUT_S * 1000)
        self.wait_idle(RUN_ALL_TIMEOUT_S)
        self.shot("ran")
        return time.monotonic() - start

    def check_outputs(self) -> None:
        """Every code cell ran, no output is an error or stderr, and every image output is shown."""
        bad = self.page.evaluate(JS_BAD_OUTPUTS)
        assert not bad, f"{self.name}: {len(bad)} error or stderr output(s):\n" + "\n---\n".join(bad)
        prompts = self.page.evaluate(JS_PROMPTS)
        not_run = [i for i, p in enumerate(prompts) if not any(c.isdigit() for c in p)]
        assert not not_run, f"{self.name}: code cells {not_run} did not run (prompts {prompts})"
        images = self.page.evaluate(JS_IMAGES)
        assert images and all(images), (
            f"{self.name}: images shown {images} (expected at least one, all loaded)"
        )

    def move_sliders(self) -> int:
        """Move every slider one step right by keyboard; check its cell's output changed. The count moved."""
        handles = self.page.locator(".jp-Cell-outputArea .widget-slider .noUi-handle")
        for i in range(handles.count()):
            handle = handles.nth(i)
            handle.scroll_into_view_if_needed()
            area = handle.locator("xpath=ancestor::div[contains(@class, 'jp-Cell-outputArea')]")
            before = handle.evaluate(JS_CELL_SIGNATURE)
            value = handle.get_attribute("aria-valuenow")
            self.shot(f"slider{i}_before", area)
            handle.focus()
            handle.press("ArrowRight")
            assert handle.get_attribute("aria-valuenow") != value, f"{self.name}: slider {i} did not move"
            self.page.wait_for_function(
                f"([h, before]) => ({JS_CELL_SIGNATURE})(h) !== before",
                arg=[handle.element_handle(), before],
                timeout=WIDGET_TIMEOUT_S * 1000,
            )
            self.wait_idle(WIDGET_TIMEOUT_S)
            self.shot(f"slider{i}_after", area)
            self.check_outputs()
        return handles.count()

    def scene_canvases(self) -> list:
        """The canvases of the outputs (also inside an output's iframe) that take the mouse at their centre.

        Each is scrolled into view first; a canvas kept off-screen or under another element (VTK.js
        keeps a hidden one beside the one drawn) is left out.
        """
        found = list(self.page.locator(".jp-Cell-outputArea canvas").element_handles())
        for frame in self.page.frames[1:]:
            if frame.frame_element().evaluate("e => !!e.closest('.jp-Cell-outputArea')"):
                found += frame.locator("canvas").element_handles()
        shown = []
        for canvas in found:
            with contextlib.suppress(PlaywrightError):
                canvas.scroll_into_view_if_needed(timeout=5000)
            if canvas.evaluate(JS_TAKES_MOUSE):
                shown.append(canvas)
        return shown

    def turn_scenes(self) -> int:
        """Drag each 3-D scene (a canvas) with the mouse; check its pixels changed. The count turned."""
        canvases = self.scene_canvases()
        for i, canvas in enumerate(canvases):
            canvas.scroll_into_view_if_needed()
            assert canvas.evaluate(JS_TAKES_MOUSE), f"{self.name}: scene {i} is hidden, it cannot be turned"
            before = _pixels(canvas.screenshot())
            self.shot(f"scene{i}_before", canvas)
            box = canvas.bounding_box()
            x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            self.page.mouse.move(x, y)
            self.page.mouse.down()
            self.page.mouse.move(x + box["width"] / 4, y + box["height"] / 8, steps=12)
            self.page.mouse.up()
            changed = _wait_pixels_change(canvas, before, WIDGET_TIMEOUT_S)
            self.shot(f"scene{i}_after", canvas)
            assert changed > 0.01, (
                f"{self.name}: scene {i} did not turn ({changed:.2%} of its pixels changed)"
            )
        return len(canvases)


def _pixels(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _wait_pixels_change(element, before: np.ndarray, timeout_s: float) -> float:
    """The fraction of ``element``'s pixels that differ from ``before``, once some do (or at the deadline)."""
    deadline = time.monotonic() + timeout_s
    while True:
        now = _pixels(element.screenshot())  # each screenshot waits for a new frame of the page
        changed = float(np.mean(np.any(now != before, axis=-1))) if now.shape == before.shape else 1.0
        if changed > 0.01 or time.monotonic() > deadline:
            return changed


@contextlib.contextmanager
def _evidence_on_failure(ui: NotebookUI, console: list[str]):
    """On any failure print the screenshots, the browser console and the server log's end."""
    try:
        yield
    except BaseException:
        with contextlib.suppress(Exception):
            ui.shot("failure")
        print(f"\n{ui.name} failed; screenshots:", *sorted(ui.shots.glob(ui.stem + "_*")), sep="\n  ")
        print("browser console:", *(console or ["(empty)"]), sep="\n  ")
        print("JupyterLab log (end):\n" + ui.lab.log()[-4000:])
        raise


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs_in_jupyterlab(name, lab, browser, shots):
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = context.new_page()
    page.set_default_timeout(OPEN_TIMEOUT_S * 1000)
    console: list[str] = []
    page.on("console", lambda m: console.append(f"{m.type}: {m.text}"))
    page.on("pageerror", lambda e: console.append(f"page error: {e}"))
    ui = NotebookUI(page, lab, name, shots)
    try:
        with _evidence_on_failure(ui, console):
            ui.open()
            seconds = ui.run_all()
            ui.check_outputs()
            print(f"\n{name}: Run All Cells in {seconds:.1f} s, no error or stderr output")
            moved = ui.move_sliders()
            assert moved or name not in SLIDER_REQUIRED, (
                f"{name}: no slider found (ipywidgets, .widget-slider)"
            )
            print(f"{name}: {moved} slider(s) moved, each redrew its output")
            turned = ui.turn_scenes()
            if turned:
                print(f"{name}: {turned} 3-D scene(s) turned by a mouse drag, their pixels changed")
            else:
                print(
                    f"{name}: NOTE no interactive 3-D scene (no canvas in the outputs): turning not checked"
                )
    finally:
        context.close()
