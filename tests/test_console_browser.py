"""End to end in a real browser: JupyterLab in headless Chromium, click the console's image, read the command box.

Needs Debian's ``chromium`` and the Python ``playwright`` package (no browser download);
skipped with the reason when either is missing.
"""

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

CHROMIUM = shutil.which("chromium")
sync_api = pytest.importorskip(
    "playwright.sync_api", reason="pip install playwright (uses Debian's chromium)"
)
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium)"
    ),
]

SIZE = 320  # shown image side (px)
CELLS = [
    "import numpy as np\nfrom steerlab import sim, control",
    "class Still:\n    def act(self, image, command, state):\n        return np.array([0.0, 0.01, 0, 0, 0, 0, 1.0])\n"
    "task, layout = sim.sample_task('reach', np.random.default_rng(0))\n"
    "env = sim.SteerEnv(task, image_size=64)\n"
    f"console = control.SteeringConsole(env, Still(), seed=0, layout=layout, size={SIZE})\n"
    "console.text.value = 'go to the carrot at <p>'\nconsole.widget",
]


def _notebook(path):
    cells = [
        {"cell_type": "code", "metadata": {}, "source": src, "outputs": [], "execution_count": None}
        for src in CELLS
    ]
    nb = {
        "cells": cells,
        "nbformat": 4,
        "nbformat_minor": 5,
        "metadata": {
            "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}
        },
    }
    path.write_text(json.dumps(nb))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def lab(tmp_path):
    """A JupyterLab server serving ``tmp_path``, no token; killed by its PID afterwards."""
    _notebook(tmp_path / "console.ipynb")
    port = _free_port()
    env = {
        **os.environ,
        "MUJOCO_GL": "egl",
        "STEERLAB_FAST": "1",
        "JUPYTER_CONFIG_DIR": str(tmp_path / "cfg"),
        "JUPYTER_RUNTIME_DIR": str(tmp_path / "rt"),
        "JUPYTERLAB_WORKSPACES_DIR": str(tmp_path / "ws"),
    }
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "jupyterlab",
            "--no-browser",
            "--ServerApp.ip=127.0.0.1",
            f"--port={port}",
            "--ServerApp.token=",
            "--ServerApp.password=",
            "--allow-root",
            f"--ServerApp.root_dir={tmp_path}",
            "--LabApp.news_url=",
            "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(120):
            try:
                urllib.request.urlopen(f"{url}/api/status", timeout=1)
                break
            except OSError:
                time.sleep(0.5)
        else:
            pytest.fail("JupyterLab did not start within 60 s")
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_clicking_the_image_fills_the_command_and_run_steps(lab):
    args = [
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
    ]
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=args)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(f"{lab}/lab/tree/console.ipynb", timeout=90_000)
            accept = page.locator(
                ".jp-Dialog .jp-mod-accept"
            )  # "Select Kernel", shown on a fresh profile
            try:
                accept.wait_for(timeout=15_000)
                accept.click()
            except sync_api.TimeoutError:
                pass
            page.wait_for_selector(
                ".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=90_000
            )
            page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
            page.locator(".lm-Menu-itemLabel", has_text="Run All Cells").first.click()
            image = page.locator("img.steerlab-camera")
            image.wait_for(timeout=120_000)
            box = image.bounding_box()
            assert box and abs(box["width"] - SIZE) < 2
            # a click a quarter across and three quarters down: command pixel [64, 192]
            page.mouse.click(
                box["x"] + box["width"] / 4 + 0.5, box["y"] + box["height"] * 3 / 4 + 0.5
            )
            command = page.locator(".steerlab-command input")
            page.wait_for_function(
                "el => el.value.includes('[')", arg=command.element_handle(), timeout=30_000
            )
            assert command.input_value() == "go to the carrot at [64, 192]"
            button = lambda name: page.get_by_role("button", name=name, exact=True)  # noqa: E731
            button("send").click()
            status = page.locator(".steerlab-status")
            page.wait_for_function(
                "el => el.textContent.includes('[64, 192]')",
                arg=status.element_handle(),
                timeout=30_000,
            )
            button("run").click()  # the Play timer drives bursts in the kernel
            page.wait_for_function(
                "el => /step ([3-9]|[1-9][0-9])\\//.test(el.textContent)",
                arg=status.element_handle(),
                timeout=60_000,
            )
            button("pause").click()
        finally:
            browser.close()
