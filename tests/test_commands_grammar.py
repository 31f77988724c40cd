"""Grammar: rendering, strict parsing, round trips, paraphrase meaning and errors with columns."""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from steerlab.commands import (
    Combination,
    CommandSyntaxError,
    Motion,
    Point,
    Subtask,
    Task,
    Trace,
    meaning,
    parse,
    render,
    style_of,
    surface_variants,
)
from steerlab.commands import grammar as g

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

words = st.text(alphabet="abcdefghijklmnopqrstuvwxyz", min_size=2, max_size=8).filter(
    lambda w: w not in g.RESERVED
)
phrases = st.one_of(
    st.sampled_from(
        [
            "carrot",
            "green block",
            "drawer's handle",
            "object",
            "yellow-ish cube",
            "left plate",
            "right green bowl",
        ]
    ),
    st.lists(words, min_size=1, max_size=4).map(" ".join),
)
pixels = st.tuples(st.integers(0, 255), st.integers(0, 255))
grippers = st.sampled_from([None, "open", "close"])


def _unique(values, opposite=g.OPPOSITE):
    out = []
    for v in values:
        if v not in out and opposite.get(v) not in out:
            out.append(v)
    return tuple(out)


directions = st.lists(st.sampled_from(g.DIRECTIONS), min_size=1, max_size=3).map(_unique)


@st.composite
def subtasks(draw):
    skill = draw(st.sampled_from(g.SKILLS))
    form = draw(st.integers(0, len(g.SUBTASK_FORMS[skill]) - 1))
    template = g.SUBTASK_FORMS[skill][form]
    return Subtask(
        skill,
        obj=draw(phrases) if "{obj}" in template else None,
        target=draw(phrases) if "{target}" in template else None,
        form=form,
        side=draw(st.sampled_from(g.SIDES)) if "{side}" in template else None,
    )


@st.composite
def motions(draw):
    dirs = draw(st.lists(st.sampled_from(g.DIRECTIONS), max_size=3).map(_unique))
    rots = draw(st.lists(st.sampled_from(g.ROTATIONS), max_size=2).map(_unique))
    grip = draw(grippers)
    n = len(g.MOTION_VERBS) if dirs else len(g.STOP_PHRASES) if not (rots or grip) else 1
    return Motion(
        dirs, rots, grip, form=draw(st.integers(0, n - 1)), terse=bool(grip) and draw(st.booleans())
    )


@st.composite
def templated(draw, cls, table):
    form = draw(st.integers(0, len(table) - 1))
    slots = set(g._SLOT_RE.findall(table[form]))
    make = {
        "obj": phrases,
        "target": phrases,
        "goal": phrases,
        "point": pixels,
        "start": pixels,
        "points": st.lists(pixels, min_size=2, max_size=6).map(tuple),
        "directions": directions,
        "verb": st.sampled_from(g.POINT_VERBS),
    }
    fields = {name: draw(make[name]) for name in slots}
    return cls(**fields, gripper=draw(grippers), form=form)


tasks = st.builds(
    lambda verb, rest: Task(f"{verb} {rest}"),
    st.sampled_from(["stack", "sort", "wipe", "fold"]),
    st.lists(words, min_size=1, max_size=6).map(" ".join),
)
commands = st.one_of(
    subtasks(),
    motions(),
    templated(Trace, g.TRACE_FORMS),
    templated(Point, g.POINT_FORMS),
    templated(Combination, g.COMBINATION_FORMS),
    tasks,
)


@FAST
@given(commands)
def test_parse_inverts_render(cmd):
    assert parse(render(cmd)) == cmd


@FAST
@given(commands, st.sampled_from(["upper", "title", "space", "period", "periods"]))
def test_parse_accepts_what_people_type(cmd, variant):
    text = render(cmd)
    typed = {
        "upper": text.upper(),
        "title": text.title(),
        "space": "  " + text.replace(" ", "   ") + " ",
        "period": text + ".",
        "periods": text + " ..",
    }[variant]
    assert parse(typed) == cmd


@FAST
@given(st.text(max_size=80))
def test_parse_only_raises_syntax_errors(text):
    try:
        cmd = parse(text)
    except CommandSyntaxError as exc:
        assert str(exc)
    else:
        assert parse(render(cmd)) == cmd


@FAST
@given(
    st.lists(
        st.sampled_from(
            [
                "move",
                "left",
                "the",
                "carrot",
                "at",
                "[1, 2]",
                ",",
                "and",
                "to",
                "grasp",
                "along",
                "[300, 1]",
                "[4, 5",
                "open",
                "gripper",
                ".",
            ]
        ),
        max_size=10,
    ).map(" ".join)
)
def test_parse_of_grammar_like_word_salad_only_raises_syntax_errors(text):
    try:
        parse(text)
    except CommandSyntaxError:
        pass


@FAST
@given(commands)
def test_paraphrases_keep_the_meaning(cmd):
    for other in surface_variants(cmd):
        assert other != cmd and meaning(other) == meaning(cmd)
        assert parse(render(other)) == other


@pytest.mark.parametrize(
    "text, expected",
    [
        ("reach for the carrot", Subtask("reach", obj="carrot")),
        ("Grasp the object at [144, 123].", Point("grasp", "object", (144, 123))),
        (
            "move to the plate at [200, 80] and open the gripper",
            Point("move to", "plate", (200, 80), gripper="open"),
        ),
        (
            "move along [82, 78], [97, 97], [121, 134] toward the carrot",
            Trace(((82, 78), (97, 97), (121, 134)), goal="carrot", form=1),
        ),
        (
            "move left from [10, 20] to the carrot at [30, 40]",
            Combination(("left",), start=(10, 20), obj="carrot", point=(30, 40)),
        ),
        ("move left and close the gripper", Motion(("left",), gripper="close")),
        ("move left down", Motion(("left", "down"))),
        ("move forwards, then open gripper", Motion(("forward",), gripper="open", terse=True)),
        ("rotate counter-clockwise", Motion(rotations=("rotate counterclockwise",))),
        ("stop", Motion()),
        ("grasp carrot", Subtask("grasp", obj="carrot")),
        (
            "stack the green block on the yellow block",
            Task("stack the green block on the yellow block"),
        ),
        (
            "pick up the spoon and put it in the pot",
            Task("pick up the spoon and put it in the pot"),
        ),
        ("put the carrot on the plate", Subtask("place", obj="carrot", target="plate")),
        ("retreat", Subtask("retreat")),
        (
            "move the eggplant to the right of the towel",
            Subtask("move", "eggplant", "towel", form=7, side="right"),
        ),
        ("put the carrot on the left plate", Subtask("place", obj="carrot", target="left plate")),
    ],
)
def test_parse_examples(text, expected):
    assert parse(text) == expected


def test_render_follows_the_paper_conventions():
    assert (
        render(Trace(((82, 78), (97, 97)), goal="drawer's handle", form=1))
        == "move along [82, 78], [97, 97] toward the drawer's handle"
    )
    assert (
        render(Motion(("forward", "left", "down"), ("rotate clockwise",), "close", terse=True))
        == "move forward, left and down, rotate clockwise and close gripper"
    )
    assert (
        render(
            Combination(
                ("right",), start=(1, 2), obj="mushroom", target="plate", point=(3, 4), form=10
            )
        )
        == "move right from [1, 2] to put the mushroom on the plate at [3, 4]"
    )
    assert style_of(Motion()) == "motion" and render(Motion(form=2)) == "hold still"


@pytest.mark.parametrize(
    "text, fragment, column",
    [
        ("grasp the object at [144, 123", "unclosed '['", 21),
        ("grasp the object at [300, 2]", "outside 0..255", 22),
        ("grasp the object at [-1, 2]", "outside 0..255", 22),
        ("move along [12, 34] toward the carrot", "only one point", 12),
        ("move along [12, 34]", "at least 2", 12),
        ("fly to the moon", "unknown verb 'fly'", 1),
        ("move left and right", "contradicts", 15),
        ("grasp the carrot at", "ends too early", 20),
        ("move left 5 cm", "number", 11),
        ("grasp the carrot at [1, 2, 3]", "3 numbers", 21),
        ("grasp the carrot at [1.5, 2]", "not an integer", 22),
        ("grasp the carrot. lift it", "one sentence", 17),
        ("move left and jump", "unexpected 'jump'", 15),
        ("grasp ] the carrot", "no matching '['", 7),
        ("reach for the carrot @ [1, 2]", "unexpected character '@'", 22),
        ("", "empty", 1),
    ],
)
def test_parse_rejects_with_what_and_where(text, fragment, column):
    with pytest.raises(CommandSyntaxError) as info:
        parse(text)
    assert fragment in str(info.value) and f"column {column}" in str(info.value)
    assert info.value.column == column


def test_commands_validate_their_fields():
    with pytest.raises(ValueError, match="outside 0..255"):
        Point("grasp", "carrot", (256, 0))
    with pytest.raises(ValueError, match="at least 2"):
        Trace(((1, 2),))
    with pytest.raises(ValueError, match="grammar word"):
        Subtask("reach", obj="block on left")
    with pytest.raises(ValueError, match="needs field 'obj'"):
        Subtask("reach", form=0)
    with pytest.raises(ValueError, match="contradicts"):
        Motion(("up", "down"))
    with pytest.raises(ValueError, match="TASK_VERBS"):
        Task("fly to the moon")


def test_every_task_family_instruction_parses():
    """The task text of every family and split is a command the grammar (and so the policy)
    accepts."""
    import numpy as np

    from steerlab import sim

    for split, families in sim.SPLIT_FAMILIES.items():
        for family in families:
            for seed in range(3):
                task, _ = sim.sample_task(family, np.random.default_rng(seed), split=split)
                parse(task.instruction)
