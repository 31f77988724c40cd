"""Notebooks are committed without outputs and follow the course layout."""

import json
import re
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert NOTEBOOKS, "notebooks/ holds no .ipynb"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_no_stored_outputs(path):
    nb = json.loads(path.read_text())
    dirty = [
        i
        for i, c in enumerate(nb["cells"])
        if c["cell_type"] == "code" and (c.get("outputs") or c.get("execution_count"))
    ]
    assert not dirty, (
        f"{path.name}: cells {dirty} have stored outputs; strip them before committing"
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_course_layout(path):
    nb = json.loads(path.read_text())
    cells = nb["cells"]
    title = "".join(cells[0]["source"])
    assert title.startswith("# "), f"{path.name}: first cell must be the title"
    assert "you will learn" in title.lower() and "minute" in title.lower(), (
        f"{path.name}: say what you will learn and how long it takes"
    )
    code = ["".join(c["source"]) for c in cells if c["cell_type"] == "code"]
    assert sum("# Configuration" in c for c in code) == 1, (
        f"{path.name}: exactly one Configuration cell"
    )
    for src in code:
        for line in src.splitlines():
            if line.startswith(("import ", "from ")) and "steerlab" not in line:
                continue
            if line.startswith("from steerlab.") or line.startswith("import steerlab."):
                pytest.fail(f"{path.name}: import only steerlab's public API, not {line!r}")


EXERCISE = re.compile(r"^\*\*(\d+) · ", re.MULTILINE)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_ends_with_what_you_saw_and_checked_exercises(path):
    cells = json.loads(path.read_text())["cells"]
    text = ["".join(c["source"]) for c in cells]
    heads = [i for i, t in enumerate(text) if t.startswith("## What you saw")]
    exercises = [i for i, t in enumerate(text) if t.startswith("## Exercises")]
    assert heads and exercises and heads[0] < exercises[0], (
        f"{path.name}: end with a '## What you saw' section, then '## Exercises'"
    )
    numbered = [
        (int(n), i)
        for i in range(exercises[0], len(cells))
        if cells[i]["cell_type"] == "markdown"
        for n in EXERCISE.findall(text[i])
    ]
    assert 2 <= len(numbered) <= 4 and [n for n, _ in numbered] == list(
        range(1, len(numbered) + 1)
    ), f"{path.name}: 2-4 exercises, numbered '**1 · ', '**2 · ', ..."
    for n, i in numbered:
        answer = cells[i + 1] if i + 1 < len(cells) else None
        assert answer and answer["cell_type"] == "code" and "assert" in text[i + 1], (
            f"{path.name}: exercise {n} needs an answer cell right after it that asserts its result"
        )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_the_configuration_cell_checks_its_knobs(path):
    code = ["".join(c["source"]) for c in json.loads(path.read_text())["cells"]]
    config = next(c for c in code if "# Configuration" in c)
    assert "knobs.check(" in config, (
        f"{path.name}: the Configuration cell ends with knobs.check(...) of its knobs' ranges"
    )


#: a stated time: "about 6 minutes", "4–6 minutes", "under 1 minute" (the first one in the text)
TIME = re.compile(r"(under\s+)?(\d+(?:\.\d+)?)(?:\s*[–-]\s*(\d+(?:\.\d+)?))?\s*min")


def stated_minutes(text: str) -> tuple:
    under, low, high = TIME.search(text).groups()
    return (0.0, float(low)) if under else (float(low), float(high or low))


def test_the_readme_course_table_states_the_notebooks_own_times():
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    rows = dict(re.findall(r"^\| `(\d\d_\w+)` \|.*\| ([^|]*min[^|]*) \|$", readme, re.MULTILINE))
    for path in NOTEBOOKS:
        title = "".join(json.loads(path.read_text())["cells"][0]["source"])
        claim = stated_minutes(title.split("**Time:**")[1])
        assert path.stem in rows, f"README's course table gives no time for {path.stem}"
        assert stated_minutes(rows[path.stem]) == claim, (
            f"README says {rows[path.stem]!r} for {path.stem}; its title cell says {claim}"
        )
