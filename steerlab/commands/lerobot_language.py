"""LeRobot's language columns: the row schema, the style registry and its rules, our styles in it.

LeRobot (``lerobot.datasets.language``, after the 0.4 releases) stores language beside the frames
in two columns of the data parquet. ``language_persistent`` holds an episode's state-like rows, the
same list on every frame of the episode; each row carries the ``timestamp`` (s, float32) from
which it is in force, until a row of its style and role with a later timestamp. ``language_events``
holds on each frame the rows emitted at exactly that frame (no timestamp of their own). Row fields,
in order: ``role``, ``content``, ``style``, ``timestamp`` (persistent rows only), ``camera``,
``tool_calls``. Rules (LeRobot's writer and validator): the style decides the column
(`column_for_style`); rows of a view-dependent style name the ``observation.images.*`` key their
text is grounded in, all other rows have ``camera`` None; the role is one of `ROLES`; a row has
content or tool calls.

Our six styles in it: ``task`` -> LeRobot's ``task_aug`` (rephrasings of the task, role user,
timestamp 0: what LeRobot's ``${task}`` binding draws from); ``subtask`` and ``motion`` -> LeRobot's
own persistent styles; ``trace`` -> LeRobot's event style, with the camera; ``point`` and
``combination`` -> project styles (`EXTENDED_STYLES`), events with the camera, since their text
names pixels of that camera. Commands are said by the high level: role assistant.

Placement (`language_rows`): per segment ``[start, end)`` and style, the pool's k-th command of
that style goes to frame ``start + k``, so no two rows of one style, role and camera share a frame
(LeRobot's resolvers refuse such ties) and the commands take turns; a persistent row then holds
to the segment's end, events repeat in the same order over the rest of the segment. Commands
beyond a segment's length in frames are not written (the per-frame task draws still use them).
"""

from __future__ import annotations

from collections import Counter

import pyarrow as pa

LANGUAGE_PERSISTENT = "language_persistent"
LANGUAGE_EVENTS = "language_events"
LANGUAGE_COLUMNS = (LANGUAGE_PERSISTENT, LANGUAGE_EVENTS)
PERSISTENT_ROW_FIELDS = ("role", "content", "style", "timestamp", "camera", "tool_calls")
EVENT_ROW_FIELDS = ("role", "content", "style", "camera", "tool_calls")
ROLES = ("user", "assistant", "system", "tool")

CORE_STYLES = frozenset(
    {"subtask", "plan", "memory", "motion", "interjection", "vqa", "trace", "task_aug"}
)
EXTENDED_STYLES = frozenset({"point", "combination"})  # ours, registered as LeRobot projects do
STYLE_REGISTRY = CORE_STYLES | EXTENDED_STYLES
PERSISTENT_STYLES = frozenset({"subtask", "plan", "memory", "motion", "task_aug"})
EVENT_ONLY_STYLES = frozenset({"interjection", "vqa", "trace"} | EXTENDED_STYLES)
VIEW_DEPENDENT_STYLES = frozenset({"vqa", "trace"} | EXTENDED_STYLES)

#: our style -> its LeRobot style
LEROBOT_STYLE = {
    "task": "task_aug",
    "subtask": "subtask",
    "motion": "motion",
    "trace": "trace",
    "point": "point",
    "combination": "combination",
}
OUR_STYLE = {v: k for k, v in LEROBOT_STYLE.items()}


def persistent_row_type() -> pa.StructType:
    """Arrow struct of one ``language_persistent`` row (tool calls as JSON strings)."""
    return pa.struct(
        [
            pa.field("role", pa.string(), nullable=False),
            pa.field("content", pa.string()),
            pa.field("style", pa.string()),
            pa.field("timestamp", pa.float32(), nullable=False),
            pa.field("camera", pa.string()),
            pa.field("tool_calls", pa.list_(pa.string())),
        ]
    )


def event_row_type() -> pa.StructType:
    """Arrow struct of one ``language_events`` row: a persistent row without the timestamp."""
    return pa.struct([f for f in persistent_row_type() if f.name != "timestamp"])


def language_features(fps: int) -> dict[str, dict]:
    """The info.json ``features`` entries of the two columns."""
    return {
        k: {"dtype": "language", "shape": [1], "names": None, "fps": fps} for k in LANGUAGE_COLUMNS
    }


def column_for_style(style: str | None) -> str:
    """The column rows of ``style`` live in (LeRobot's routing; None is a tool-call event)."""
    if style is None or style in EVENT_ONLY_STYLES:
        return LANGUAGE_EVENTS
    if style in PERSISTENT_STYLES:
        return LANGUAGE_PERSISTENT
    raise ValueError(
        f"unknown language style {style!r}; known: {', '.join(sorted(STYLE_REGISTRY))}"
    )


def check_row(row: dict, column: str, cameras: tuple[str, ...]) -> None:
    """Raise ValueError naming the rule a row of ``column`` breaks; ``cameras``: image keys."""
    fields = PERSISTENT_ROW_FIELDS if column == LANGUAGE_PERSISTENT else EVENT_ROW_FIELDS
    style, camera = row.get("style"), row.get("camera")
    problems = []
    if tuple(row) != fields:
        problems.append(f"fields {tuple(row)}, want {fields}")
    if row.get("role") not in ROLES:
        problems.append(f"role {row.get('role')!r} is not one of {ROLES}")
    if row.get("content") is None and not row.get("tool_calls"):
        problems.append("neither content nor tool_calls")
    if style is None and not row.get("tool_calls"):
        problems.append("style None without tool_calls")
    if style is not None and style not in STYLE_REGISTRY:
        problems.append(f"style {style!r} is not registered")
    elif column_for_style(style) != column:
        problems.append(f"style {style!r} belongs in {column_for_style(style)}")
    if style in VIEW_DEPENDENT_STYLES and camera not in cameras:
        problems.append(f"view-dependent style {style!r} needs camera in {cameras}, got {camera!r}")
    if style not in VIEW_DEPENDENT_STYLES and camera is not None:
        problems.append(f"style {style!r} must have camera None, got {camera!r}")
    if problems:
        raise ValueError(f"{column} row {row!r}: " + "; ".join(problems))


def _row(style: str, text: str, camera: str | None, timestamp: float | None) -> dict:
    out = {"role": "user" if style == "task_aug" else "assistant", "content": text, "style": style}
    if timestamp is not None:
        out["timestamp"] = timestamp
    out["camera"] = camera
    out["tool_calls"] = None
    return out


def language_rows(
    segments: list[dict], instruction: str, timestamps: list[float], camera: str
) -> tuple[list[dict], list[list[dict]]]:
    """An episode's ``(persistent rows, event rows per frame)`` from its labels.json segments.

    ``timestamps``: (T,) frame times (s) as the data parquet holds them; ``camera``: the image key
    view-dependent rows name. Placement as in the module docstring; every row is checked.
    """
    T = len(timestamps)
    tasks = list(
        dict.fromkeys(
            [instruction]
            + [t for seg in segments for t, s in zip(seg["commands"], seg["styles"]) if s == "task"]
        )
    )
    persistent = [_row("task_aug", t, None, 0.0) for t in tasks]
    events: list[list[dict]] = [[] for _ in range(T)]
    for seg in segments:
        start, end = seg["start"], min(seg["end"], T)
        for ours in LEROBOT_STYLE:
            if ours == "task":
                continue
            style = LEROBOT_STYLE[ours]
            texts = [t for t, s in zip(seg["commands"], seg["styles"]) if s == ours][: end - start]
            if not texts:
                continue
            if column_for_style(style) == LANGUAGE_PERSISTENT:
                persistent += [
                    _row(style, t, None, timestamps[start + k]) for k, t in enumerate(texts)
                ]
            else:
                for k, frame in enumerate(range(start, end)):
                    events[frame].append(_row(style, texts[k % len(texts)], camera, None))
    persistent.sort(key=lambda r: (r["timestamp"], r["style"], r["role"]))
    for rows in events:
        rows.sort(key=lambda r: (r["style"], r["role"], r["camera"]))
    for row in persistent:
        check_row(row, LANGUAGE_PERSISTENT, (camera,))
    for row in (r for rows in events for r in rows):
        check_row(row, LANGUAGE_EVENTS, (camera,))
    keys = [(r["style"], r["role"], r["timestamp"]) for r in persistent if r["style"] != "task_aug"]
    keys += [(r["style"], r["role"], timestamps[t]) for t, rows in enumerate(events) for r in rows]
    ties = sorted(k for k, n in Counter(keys).items() if n > 1)
    if ties:  # only overlapping segments can tie; LeRobot's resolvers refuse ties
        raise ValueError(f"segments overlap: two rows of (style, role, time) {ties[0]}")
    return persistent, events


def commands_in_force(
    persistent: list[dict], events: list[dict], t: float
) -> list[tuple[str, str]]:
    """``(text, our style)`` of the rows in force at frame time ``t`` (s): of each persistent
    style the rows with the latest timestamp <= t (every ``task_aug`` row so stamped), and the
    frame's events; rows of styles that are not ours (plan, vqa, ...) are left out."""
    latest: dict[tuple[str, str], float] = {}
    for r in persistent:
        key = (r["style"], r["role"])
        if r["timestamp"] <= t and r["style"] != "task_aug":
            latest[key] = max(latest.get(key, -1.0), r["timestamp"])
    out = [
        (r["content"], OUR_STYLE[r["style"]])
        for r in persistent
        if r["style"] in OUR_STYLE
        and r["content"] is not None
        and r["timestamp"] <= t
        and (r["style"] == "task_aug" or r["timestamp"] == latest[(r["style"], r["role"])])
    ]
    return out + [
        (r["content"], OUR_STYLE[r["style"]])
        for r in events
        if r["style"] in OUR_STYLE and r["content"] is not None
    ]
