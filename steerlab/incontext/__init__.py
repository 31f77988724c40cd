"""In-context steering (notebook 06): a planner that reads the scene and its history and picks
the abstraction of the next command, its perception (the tiny VLM's, or the privileged scene
parser's), its prompts, the OpenAI-compatible VLM client and the point conventions of real
VLMs, the rubric suite and the Table-II experiment."""

from steerlab.incontext.experiment import (
    ALL_CONTROLLERS,
    CONTROLLERS,
    PAPER_TABLE2,
    PLANNERS,
    format_table2,
    format_vlm,
    incontext_experiment,
    table2,
)
from steerlab.incontext.perception import (
    PERCEPTIONS,
    PrivilegedPerception,
    VLMPerception,
    make_perception,
)
from steerlab.incontext.planner import PLANNER_MODES, Decision, Goal, InContextPlanner
from steerlab.incontext.points import (
    POINT_CONVENTIONS,
    PointConvention,
    PointError,
    point_convention,
)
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
    scene_text,
)
from steerlab.incontext.rubrics import (
    HIGH_LEVEL_STEPS,
    QUERY_EVERY,
    SUITE_TASKS,
    RubricItem,
    RubricSpec,
    RubricTracker,
    ScoredHighLevel,
    make_rubric_suite,
    run_rubric_episode,
    run_rubric_suite,
    suite_task,
    summarize_rubrics,
    summarize_vlm,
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
    VLMImagesRefused,
    VLMResponseError,
    VLMRunError,
    VLMStats,
    VLMTransportError,
)
from steerlab.incontext.vlm_planner import VLMPlanner, VLMTurn
