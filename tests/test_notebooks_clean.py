"""Notebooks are committed without outputs and follow the course layout."""

import json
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
    assert "you will learn" in title.lower() and "minutes" in title.lower(), (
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
