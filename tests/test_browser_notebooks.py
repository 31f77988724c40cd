"""The course as a learner opens it: notebooks 00, 01 and 04 (under ``STEERLAB_FAST=1``) run in a
real JupyterLab in headless Chromium, every cell through the Run menu.

A notebook fails on a traceback, a widget that cannot be drawn ("Error displaying widget",
ipywidgets 8's "Click to show javascript error."), or a cell left unexecuted; and every meshcat
page it saves, and the 3-D view it shows in the lab, must draw a scene in Chromium
(`browser.wait_for_scene`). A notebook broken on purpose shows the check failing. The notebooks
run on copies in a temporary folder, so the lab's autosave never touches the repository's files.
"""

import json
import shutil
import time
import urllib.request
from pathlib import Path

import pytest
from browser import (
    chromium,
    jupyter_lab,
    meshcat_canvas,
    needs_chromium,
    open_notebook,
    run_all_cells,
    wait_for_scene,
)

ROOT = Path(__file__).parents[1]
#: notebook -> the static meshcat pages it saves beside itself
NOTEBOOKS = {
    "00_the_widowx_sim": ["widowx_viewer.html"],
    "01_scripted_demonstrations": ["demo_replay.html"],
    "04_steering_by_hand": [],
}
#: the most seconds one notebook may take from "Run All Cells" to its last cell's output
NOTEBOOK_TIMEOUT_S = 900
#: text on the page that means a cell or a widget failed
FAILURES = ("Traceback", "Error displaying widget", "Click to show javascript error")
#: a notebook that must fail the check: a widget whose front end does not exist, then an error
BROKEN_CELLS = [
    "import ipywidgets, traitlets\n"
    "class Missing(ipywidgets.DOMWidget):\n"
    "    _model_module = _view_module = traitlets.Unicode('no-such-module').tag(sync=True)\n"
    "    _model_name = _view_name = traitlets.Unicode('Missing').tag(sync=True)\n"
    "Missing()",
    "raise ValueError('on purpose')",
    "print('never run')",
]

pytestmark = [pytest.mark.slow, pytest.mark.notebook, needs_chromium]

#: in the page: "running" while a cell is queued or running ([*]), else "done" once every
#: code cell has an execution count, else "stopped" (a cell failed and the rest were skipped)
PROGRESS_JS = """() => {
  const prompts = [...document.querySelectorAll('.jp-NotebookPanel:not(.lm-mod-hidden) '
                                                + '.jp-CodeCell .jp-InputPrompt')]
    .map(p => p.textContent);
  const idle = document.querySelector(
    ".jp-NotebookPanel:not(.lm-mod-hidden) .jp-Notebook-ExecutionIndicator[data-status='idle']");
  if (!prompts.length || !idle || prompts.some(t => t.includes('*'))) return 'running';
  return prompts.every(t => /\\[\\d+\\]/.test(t)) ? 'done' : 'stopped';
}"""


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    """A copy of the notebooks beside the shipped ``data_samples`` (read through a link), and the
    broken one."""
    root = tmp_path_factory.mktemp("course")
    (root / "notebooks").mkdir()
    for name in NOTEBOOKS:
        shutil.copy(ROOT / "notebooks" / f"{name}.ipynb", root / "notebooks")
    (root / "data_samples").symlink_to(ROOT / "data_samples", target_is_directory=True)
    cells = [
        {"cell_type": "code", "metadata": {}, "source": src, "outputs": [], "execution_count": None}
        for src in BROKEN_CELLS
    ]
    kernel = {"name": "python3", "display_name": "Python 3", "language": "python"}
    notebook = {"cells": cells, "metadata": {"kernelspec": kernel}, "nbformat": 4}
    (root / "notebooks" / "broken.ipynb").write_text(json.dumps({**notebook, "nbformat_minor": 5}))
    return root


@pytest.fixture(scope="module")
def lab(course):
    """(lab URL, token, browser): one JupyterLab on the course and one Chromium for the module."""
    with jupyter_lab(course) as (url, token), chromium() as browser:
        yield url, token, browser


def shut_down_kernels(lab: str, token: str) -> None:
    """End every kernel of the lab (each notebook's meshcat server and workers with it)."""
    headers = {"Authorization": f"token {token}"}
    with urllib.request.urlopen(urllib.request.Request(f"{lab}/api/kernels", headers=headers)) as r:
        kernels = json.load(r)
    for kernel in kernels:
        request = urllib.request.Request(
            f"{lab}/api/kernels/{kernel['id']}", headers=headers, method="DELETE"
        )
        urllib.request.urlopen(request).close()


def run_in_lab(page, lab: str, token: str, name: str, shots: Path) -> str:
    """Open notebook ``name``, run all its cells, wait for them; returns the notebook's text."""
    open_notebook(page, lab, token, f"notebooks/{name}.ipynb")
    run_all_cells(page)
    deadline = time.monotonic() + NOTEBOOK_TIMEOUT_S
    state = "running"
    while state == "running" and time.monotonic() < deadline:
        time.sleep(2.0)
        state = page.evaluate(PROGRESS_JS)
    text = page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .jp-Notebook").inner_text()
    page.screenshot(path=shots / f"{name}.png", full_page=True)
    failed = [f for f in FAILURES if f in text]
    assert not failed, f"{name}: {failed} on the page:\n{excerpt(text, failed[0])}"
    assert state == "done", f"{name}: cells left {state} after {NOTEBOOK_TIMEOUT_S} s"
    return text


def excerpt(text: str, word: str, around: int = 1500) -> str:
    at = text.index(word)
    return text[max(0, at - around) : at + around]


def test_the_check_fails_on_a_broken_widget_and_a_traceback(lab, tmp_path):
    url, token, browser = lab
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    try:
        with pytest.raises(AssertionError) as failed:
            run_in_lab(page, url, token, "broken", tmp_path)
    finally:
        shut_down_kernels(url, token)
        page.close()
    found = str(failed.value)
    assert "'Traceback'" in found and "'Click to show javascript error'" in found, found


def test_notebooks_run_in_jupyterlab_and_draw_their_pictures(course, lab, tmp_path):
    url, token, browser = lab
    for name, pages in NOTEBOOKS.items():
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        try:
            run_in_lab(page, url, token, name, tmp_path)
            for i, iframe in enumerate(page.locator(".jp-OutputArea-output iframe").all()):
                meshcat_canvas(iframe.element_handle().content_frame())  # hides its controls
                shot = tmp_path / f"{name}_view{i}.png"
                wait_for_scene(page, iframe, f"{name}: the 3-D view in the lab", save=shot)
        finally:
            shut_down_kernels(url, token)
            page.close()
        for html in pages:  # one page at a time: a meshcat page redraws without end
            saved = course / "notebooks" / html
            assert saved.is_file(), f"{name} did not write {html}"
            page = browser.new_page(viewport={"width": 640, "height": 480})
            try:
                canvas = meshcat_canvas(page, saved.as_uri())
                wait_for_scene(page, canvas, f"{name}: {html}", save=tmp_path / f"{html}.png")
            finally:
                page.close()
