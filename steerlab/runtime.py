"""Process-wide switches: the FAST test mode and headless rendering setup.

`FAST` is true when the environment variable ``STEERLAB_FAST`` is ``1`` (the test
suite sets it) or when running under CI; notebooks read it in their Configuration
cell to shrink their work.
"""

import os

FAST: bool = os.environ.get("STEERLAB_FAST", "") == "1" or os.environ.get("CI", "") == "true"

# MuJoCo reads MUJOCO_GL when it is imported; default to EGL (headless, Mesa) unless
# the user chose otherwise. This module is imported before mujoco by steerlab/__init__.
os.environ.setdefault("MUJOCO_GL", "egl")
