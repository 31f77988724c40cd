"""High-level control: the hierarchical loop, every high level by name, the scripted oracle, the
human console, the shared episode runner and the oracle experiment (notebook 04)."""

from steerlab.commands.placeholders import fill_placeholders, find_placeholders
from steerlab.control.console_logic import ConsoleSession, click_to_pixel, fill_next
from steerlab.control.experiment import (
    LEARNED_METHOD,
    ORACLE_METHODS,
    bar_data,
    format_failures,
    load_results,
    oracle_experiment,
    oracle_trend,
    plot_experiment,
)
from steerlab.control.high_levels import HIGH_LEVELS, make_high_level
from steerlab.control.loop import FixedCommand, HighLevel, Query, Rollout, run_hierarchical
from steerlab.control.oracle import ORACLE_STYLES, Oracle, Phase
from steerlab.control.runner import (
    BACKENDS,
    FAILURE_PHASES,
    cached_policy,
    controller_key,
    failure_counts,
    pin_checkpoint,
    read_results,
    run_episode,
    run_jobs,
    run_suite,
    select,
    styles_of,
    summarize,
)
from steerlab.control.steerability import (
    PHASES,
    STYLE_CHECKS,
    format_style_table,
    motion_agreement,
    plot_style_table,
    point_reaching,
    reach_phase,
    style_steerability,
)
from steerlab.control.suites import SPLIT_NAMES, SUITE_FAMILIES, EpisodeSpec, make_suite


def __getattr__(name: str):
    """`SteeringConsole` is imported on first use: it pulls in ipywidgets and ipyevents."""
    if name == "SteeringConsole":
        from steerlab.control.console import SteeringConsole

        return SteeringConsole
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
