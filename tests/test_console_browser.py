"""End to end in a real browser: JupyterLab in headless Chromium, click the console's image,
read the command box.

Needs Debian's ``chromium`` (no browser download) and the Python ``playwright`` package, which
``pip install -e ".[test]"`` brings; skipped, with the reason printed, only where chromium is
missing.
"""

import json

import pytest
from browser import chromium, jupyter_lab, needs_chromium, open_notebook, run_all_cells

pytestmark = [pytest.mark.slow, needs_chromium]

SIZE = 320  # shown image side (px)
CELLS = [
    "import numpy as np\nfrom steerlab import sim, control",
    "class Still:\n    def act(self, image, command, state):\n"
    "        return np.array([0.0, 0.01, 0, 0, 0, 0, 1.0])\n"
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


def test_clicking_the_image_fills_the_command_and_run_steps(tmp_path):
    _notebook(tmp_path / "console.ipynb")
    with jupyter_lab(tmp_path) as (lab, token), chromium() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        open_notebook(page, lab, token, "console.ipynb")
        run_all_cells(page)
        image = page.locator("img.steerlab-camera")
        image.wait_for(timeout=120_000)
        box = image.bounding_box()
        assert box and abs(box["width"] - SIZE) < 2
        # a click a quarter across and three quarters down: command pixel [64, 192]
        page.mouse.click(box["x"] + box["width"] / 4 + 0.5, box["y"] + box["height"] * 3 / 4 + 0.5)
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
