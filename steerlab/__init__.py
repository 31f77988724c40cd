"""steerlab: steerable vision-language-action policies in miniature, on a laptop CPU.

The public API, the one the notebooks import::

    from steerlab import sim, expert, data, viz        # the modules
    from steerlab import SteerEnv, sample_task, ScriptedExpert, collect, MeshcatViewer, FAST

Submodules and names load on first use, so ``import steerlab`` stays light (torch is
only imported by the parts that need it).
"""

from __future__ import annotations

import importlib

from steerlab import runtime
from steerlab.runtime import FAST

__version__ = "0.1.0"

_MODULES = (
    "sim",
    "expert",
    "data",
    "viz",
    "commands",
    "policy",
    "vlm",
    "control",
    "reasoner",
    "incontext",
    "affordance",
    "cli",
)

#: public name -> module that defines it
_NAMES = {
    "SteerEnv": "steerlab.sim",
    "TaskSpec": "steerlab.sim",
    "sample_task": "steerlab.sim",
    "make_task": "steerlab.sim",
    "FAMILIES": "steerlab.sim",
    "SPLITS": "steerlab.sim",
    "ScriptedExpert": "steerlab.expert",
    "Episode": "steerlab.data",
    "collect": "steerlab.data",
    "record_episode": "steerlab.data",
    "load_episodes": "steerlab.data",
    "MeshcatViewer": "steerlab.viz",
}

__all__ = ["FAST", "runtime", "__version__", *_MODULES, *_NAMES]


def __getattr__(name: str):
    if name in _MODULES:
        return importlib.import_module(f"steerlab.{name}")
    if name in _NAMES:
        return getattr(importlib.import_module(_NAMES[name]), name)
    raise AttributeError(f"module 'steerlab' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
