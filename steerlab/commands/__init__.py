"""The steering-command language and the synthetic labelling pipeline (notebook 02).

Grammar: six typed styles (`Task`, `Subtask`, `Motion`, `Trace`, `Point`,
`Combination`), `render` to text and a strict `parse` back. Features: object points and
boxes, gripper traces, ECoT-style atomic motions, subtask segments. Pools, rationales and
statistics per segment; `label_dataset` writes ``labels.json``; `export_lerobot` writes a
LeRobot v3.0 dataset, its commands in LeRobot's language columns, and `read_lerobot_commands`
reads them back.
"""

from steerlab.commands.features import (
    EpisodeFeatures,
    MotionThresholds,
    Segment,
    diff_distribution,
    extract_features,
    motion_labels,
    net_motion,
    segment_subtasks,
    window_diffs,
)
from steerlab.commands.generate import detour_pool, segment_pool
from steerlab.commands.grammar import (
    AXES,
    DIRECTIONS,
    POINT_VERBS,
    SKILLS,
    STYLES,
    TASK_VERBS,
    Combination,
    Command,
    Motion,
    Point,
    Subtask,
    Task,
    Trace,
    meaning,
    render,
    style_of,
)
from steerlab.commands.labels import (
    LABELS_FILE,
    HeldOutFilter,
    LabelsError,
    episode_digests,
    frame_commands,
    label_dataset,
    label_episode,
    label_episodes,
    read_labels,
)
from steerlab.commands.lexer import CommandSyntaxError
from steerlab.commands.paraphrase import (
    Paraphraser,
    TemplateParaphraser,
    paraphrase_pool,
    surface_variants,
)
from steerlab.commands.parser import parse
from steerlab.commands.placeholders import fill_placeholders, find_placeholders
from steerlab.commands.rationales import rationale
from steerlab.commands.stats import LabelStats, compute_stats, format_stats


def __getattr__(name: str):
    """The LeRobot export's names are imported on first use: they pull in pandas and pyarrow."""
    if name in ("export_lerobot", "read_lerobot_commands"):
        from steerlab.commands import lerobot_export

        return getattr(lerobot_export, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "AXES",
    "Combination",
    "Command",
    "CommandSyntaxError",
    "DIRECTIONS",
    "EpisodeFeatures",
    "HeldOutFilter",
    "LABELS_FILE",
    "LabelStats",
    "LabelsError",
    "Motion",
    "MotionThresholds",
    "POINT_VERBS",
    "Paraphraser",
    "Point",
    "SKILLS",
    "STYLES",
    "Segment",
    "Subtask",
    "TASK_VERBS",
    "Task",
    "TemplateParaphraser",
    "Trace",
    "compute_stats",
    "detour_pool",
    "diff_distribution",
    "episode_digests",
    "export_lerobot",
    "extract_features",
    "format_stats",
    "frame_commands",
    "label_dataset",
    "label_episode",
    "label_episodes",
    "meaning",
    "motion_labels",
    "net_motion",
    "paraphrase_pool",
    "parse",
    "rationale",
    "read_labels",
    "read_lerobot_commands",
    "render",
    "segment_pool",
    "segment_subtasks",
    "style_of",
    "surface_variants",
    "window_diffs",
]
