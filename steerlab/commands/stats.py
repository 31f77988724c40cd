"""Labelling statistics: episodes -> subtasks -> commands, per style, unique strings, vocabulary.

The paper reports "38k tasks -> 206k subtasks -> nearly 2M commands"; `format_stats` prints
ours the same way, plus what was skipped or dropped on the way.

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import asdict, dataclass, field

from steerlab.commands.grammar import STYLES

_WORD = re.compile(r"[a-z][a-z'-]*")


@dataclass
class LabelStats:
    """Counts over a labelled dataset; ``per_style`` counts pool entries by style."""

    episodes: int = 0
    subtasks: int = 0
    detours: int = 0
    commands: int = 0
    per_style: dict[str, int] = field(default_factory=lambda: {s: 0 for s in STYLES})
    unique_commands: int = 0
    vocabulary: int = 0
    skipped_episodes: int = 0
    skipped_segments: int = 0
    dropped_paraphrases: int = 0
    dropped_held_out: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


def compute_stats(labels: dict[str, list[dict]], **counters: int) -> LabelStats:
    """Statistics of ``{episode: [segment, ...]}`` (labels.json's "episodes"); ``counters`` fill the
    skip/drop fields."""
    styles: Counter = Counter()
    unique: set[str] = set()
    words: set[str] = set()
    subtasks = detours = commands = 0
    for segments in labels.values():
        for seg in segments:
            detours += bool(seg.get("detour"))
            subtasks += not seg.get("detour")
            commands += len(seg["commands"])
            styles.update(seg["styles"])
            for text in seg["commands"]:
                if text not in unique:
                    unique.add(text)
                    words.update(_WORD.findall(text))
    return LabelStats(
        episodes=len(labels),
        subtasks=subtasks,
        detours=detours,
        commands=commands,
        per_style={s: styles.get(s, 0) for s in STYLES},
        unique_commands=len(unique),
        vocabulary=len(words),
        **counters,
    )


def format_stats(stats: LabelStats) -> str:
    """A few lines of text: the headline chain, then the per-style table and what was dropped."""
    lines = [
        f"{stats.episodes:,} episodes -> {stats.subtasks:,} subtasks (+ {stats.detours:,} "
        f"detours) -> {stats.commands:,} commands "
        f"({stats.unique_commands:,} unique strings, vocabulary {stats.vocabulary:,} words)",
    ]
    total = max(stats.commands, 1)
    for style in STYLES:
        n = stats.per_style.get(style, 0)
        lines.append(f"  {style:<12} {n:>9,}  {100 * n / total:5.1f} %")
    skipped = (
        f"skipped: {stats.skipped_episodes} episodes, {stats.skipped_segments} empty segments; "
        f"dropped: {stats.dropped_paraphrases} paraphrases, {stats.dropped_held_out} texts naming "
        "held-out objects"
    )
    lines.append(skipped)
    return "\n".join(lines)
