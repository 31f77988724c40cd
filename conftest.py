"""Test-wide setup, before anything imports mujoco: headless EGL, the FAST switch, Agg plots.

Notebook kernels started by nbval inherit this environment, so they run FAST too.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("STEERLAB_FAST", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest  # noqa: E402


def pytest_collection_modifyitems(items):
    for item in items:
        if str(item.fspath).endswith(".ipynb"):
            item.add_marker(pytest.mark.notebook)
