"""Real-browser helpers for the tests: Debian's chromium driven by playwright (never a playwright
browser download), a JupyterLab server, and the check that a 3-D view is not blank.

Tests that need the browser use `needs_chromium`: where no ``chromium`` executable exists (not
Debian, no ``apt-get install chromium``) they are skipped, and the reason is printed as a
warning. playwright itself comes with ``pip install -e ".[test]"``.
"""

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
import warnings
from contextlib import contextmanager
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from playwright import sync_api

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
NO_CHROMIUM = "no chromium executable on PATH (Debian: apt-get install chromium)"
if CHROMIUM is None:
    warnings.warn(f"browser tests skipped: {NO_CHROMIUM}", stacklevel=1)
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason=NO_CHROMIUM)

#: chromium flags: root needs --no-sandbox; WebGL runs on SwiftShader (no GPU here)
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
#: a pixel belongs to the scene when a channel differs from its row's median by more than this
BACKGROUND_TOLERANCE = 12
#: the least share of scene pixels for a 3-D view to count as drawn (an empty one has 0)
MIN_SCENE_SHARE = 0.02
#: hides meshcat's "Open Controls" bar, which is drawn over the canvas
HIDE_CONTROLS = ".dg.main { display: none !important; }"


@contextmanager
def chromium():
    """A headless chromium (playwright ``Browser``), closed afterwards."""
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


def scene_share(png: bytes) -> float:
    """Share (0..1) of a screenshot's pixels that are not background.

    meshcat's background is a vertical gradient, the same colour along each row, so a pixel
    counts as scene when it differs from its row's median colour by more than
    `BACKGROUND_TOLERANCE` in some channel: an empty view gives 0.
    """
    rgb = np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(np.int16)
    median = np.median(rgb, axis=1, keepdims=True)
    return float((np.abs(rgb - median).max(axis=-1) > BACKGROUND_TOLERANCE).mean())


def wait_for_scene(
    page, target, what: str, save: Path | None = None, timeout_s: float = 60.0
) -> float:
    """Screenshot the part of ``page`` that ``target`` (a locator in it or in one of its frames)
    covers until `scene_share` reaches `MIN_SCENE_SHARE`; returns the share, or fails naming
    ``what`` (the last screenshot is written to ``save``, when given, either way).

    A page screenshot clipped to the target, not an element screenshot: that one waits for two
    animation frames alike, which a meshcat page on a busy CPU may not draw in time.
    """
    target.evaluate("e => e.scrollIntoView({block: 'center'})")
    deadline = time.monotonic() + timeout_s
    png, share = None, 0.0
    while True:
        try:
            png = page.screenshot(clip=target.bounding_box(), timeout=30_000)
            share = scene_share(png)
        except sync_api.TimeoutError:  # a page still loading on a busy machine: try again
            pass
        if share >= MIN_SCENE_SHARE or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    if save is not None and png is not None:
        save.write_bytes(png)
    assert png is not None, f"{what}: no screenshot within {timeout_s} s"
    assert share >= MIN_SCENE_SHARE, (
        f"{what}: the 3-D view is blank ({share:.4f} of its pixels differ from the background, "
        f"want >= {MIN_SCENE_SHARE})" + (f"; screenshot {save}" if save else "")
    )
    return share


def meshcat_canvas(page, url: str | None = None):
    """The canvas of a meshcat page (a playwright page or frame), after opening ``url`` (the
    live viewer's address or a saved static HTML file) when given; its controls are hidden."""
    if url is not None:
        page.goto(url, timeout=60_000)
    page.add_style_tag(content=HIDE_CONTROLS)
    canvas = page.locator("canvas").first
    canvas.wait_for(timeout=30_000)
    return canvas


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def jupyter_lab(root: Path, env: dict | None = None):
    """A JupyterLab server on 127.0.0.1 serving ``root`` with a random token; yields
    ``(base URL, token)`` and kills the server by its PID afterwards.

    Its config, data, runtime, workspace and settings folders live under ``root/.lab`` (its log
    in ``root/.lab/server.log``); cells stay in the page while off screen (``windowingMode``
    none), so the whole notebook can be read.
    """
    lab = root / ".lab"
    settings = lab / "settings" / "@jupyterlab" / "notebook-extension"
    settings.mkdir(parents=True)
    (settings / "tracker.jupyterlab-settings").write_text(json.dumps({"windowingMode": "none"}))
    token = os.urandom(16).hex()
    port = free_port()
    env = {
        **os.environ,
        "MUJOCO_GL": "egl",
        "STEERLAB_FAST": "1",
        "JUPYTER_CONFIG_DIR": str(lab / "cfg"),
        "JUPYTER_RUNTIME_DIR": str(lab / "rt"),
        "JUPYTER_DATA_DIR": str(lab / "data"),
        "JUPYTERLAB_WORKSPACES_DIR": str(lab / "ws"),
        "JUPYTERLAB_SETTINGS_DIR": str(lab / "settings"),
        **(env or {}),
    }
    log = open(lab / "server.log", "wb")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "jupyterlab",
            "--no-browser",
            "--ServerApp.ip=127.0.0.1",
            f"--port={port}",
            f"--ServerApp.token={token}",
            "--ServerApp.password=",
            "--allow-root",
            f"--ServerApp.root_dir={root}",
            "--LabApp.news_url=",
            "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
        ],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(240):
            if proc.poll() is not None:
                pytest.fail(f"JupyterLab exited with {proc.returncode}: see {lab / 'server.log'}")
            try:
                urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=1)
                break
            except OSError:
                time.sleep(0.5)
        else:
            pytest.fail("JupyterLab did not start within 120 s")
        yield url, token
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def open_notebook(page, lab: str, token: str, path: str) -> None:
    """Open ``path`` (relative to the lab's root) alone in a fresh workspace and wait for its
    kernel to be idle."""
    page.goto(f"{lab}/lab/tree/{path}?reset&token={token}", timeout=90_000)
    accept = page.locator(".jp-Dialog .jp-mod-accept")  # "Select Kernel", on a fresh profile
    try:
        accept.wait_for(timeout=15_000)
        accept.click()
    except sync_api.TimeoutError:
        pass
    page.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=90_000)


def run_all_cells(page) -> None:
    """Run every cell through the menu (Run > Run All Cells)."""
    page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
    page.locator(".lm-Menu-itemLabel", has_text="Run All Cells").first.click()
