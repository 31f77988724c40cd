"""High-level control: who steers the policy, and how: the hierarchical loop, high levels, prompts and the VLM client."""

from steerlab.commands.placeholders import fill_placeholders, find_placeholders
from steerlab.control.console_logic import ConsoleSession, click_to_pixel, fill_next
from steerlab.control.factory import make_high_level, register
from steerlab.control.loop import FixedCommand, HighLevel, Query, Rollout, run_hierarchical
from steerlab.control.oracle import ORACLE_STYLES, Oracle, Phase
from steerlab.incontext.planner import PLANNER_MODES, Decision, Goal, InContextPlanner
from steerlab.incontext.prompts import (
    HISTORY_LIMIT,
    MODES,
    PROMPT_NAMES,
    HistoryItem,
    VLMAnswerError,
    build_pointing_prompt,
    build_prompt,
    load_prompt,
    parse_final_command,
    parse_point,
)
from steerlab.incontext.scene_parse import (
    Scene,
    SceneObject,
    parse_scene,
    resolve_placeholders,
    resolve_point,
    scene_from_env,
)
from steerlab.incontext.vlm import (
    AskResult,
    VLMClient,
    VLMError,
    VLMResponseError,
    VLMStats,
    VLMTransportError,
)
from steerlab.incontext.vlm_planner import VLMPlanner, VLMTurn


def __getattr__(name: str):
    """`SteeringConsole` is imported on first use: it pulls in ipywidgets and ipyevents."""
    if name == "SteeringConsole":
        from steerlab.control.console import SteeringConsole

        return SteeringConsole
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
