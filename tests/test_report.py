"""docs/results.md is what the results files say: a tiny file gives its table, and the committed
page is exactly the one the committed results give."""

import json
from pathlib import Path

import pytest

from steerlab.report import render_results, write_results_doc

ROOT = Path(__file__).parents[1]

#: a Table-I results file cut to two controllers and one split
TINY_REASONER = {
    "checkpoints": {"reasoner": {"digest": "0123456789ab", "path": "/x/data_samples/r.pt"}},
    "controllers": {
        "reasoner": {"code_version": "abc1234", "episodes": 4, "seconds": 1.5, "styles": {}},
        "standard": {
            "code_version": "abc1234",
            "episodes": 4,
            "seconds": 2.0,
            "styles": {"subtask": 3, "task": 5},
        },
    },
    "episodes_per_task": 4,
    "missing_splits": [],
    "paper": {"reasoner": [84.6, 3.4], "standard": [50.5, 4.7]},
    "query_every": 5,
    "table": [
        {"split": "in_distribution", "reasoner": [50.0, 28.9], "standard": [75.0, 25.0]},
        {"split": "aggregate", "reasoner": [50.0, 28.9], "standard": [75.0, 25.0]},
    ],
}


def tiny_dir(tmp_path) -> Path:
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "reasoner.json").write_text(json.dumps(TINY_REASONER))
    return folder


def test_a_tiny_file_gives_its_table_and_provenance(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tiny_dir(tmp_path)
    text = render_results("results")
    assert "| controller | in_distribution | aggregate | paper, aggregate |" in text
    assert "| steerable + reasoner | 50.0 ± 28.9 | 50.0 ± 28.9 | 84.6 ± 3.4 |" in text
    assert "| task-only policy | 75.0 ± 25.0 | 75.0 ± 25.0 | 50.5 ± 4.7 |" in text
    assert "| task-only policy | task 5, subtask 3 |" in text
    assert "- file: `results/reasoner.json`" in text
    assert "&& cp runs/reasoner/reasoner.json results/reasoner.json`" in text
    assert "- code version: `abc1234`" in text
    assert "reasoner `data_samples/r.pt` (`0123456789ab`)" in text
    assert "- date: not recorded in the file" in text
    assert "- run: 8 episodes, 3.5 s" in text
    assert "## Oracle steering" not in text  # no file, no section


def test_the_page_is_written_atomically_and_deterministically(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tiny_dir(tmp_path)
    out = write_results_doc("results", "docs/results.md")
    first = out.read_bytes()
    assert out == Path("docs/results.md") and first == render_results("results").encode()
    assert write_results_doc("results", "docs/results.md").read_bytes() == first
    assert sorted(p.name for p in out.parent.iterdir()) == ["results.md"]  # no temp file left


def test_no_results_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="oracle.json"):
        render_results(tmp_path)


def test_the_committed_page_is_the_one_the_committed_results_give(monkeypatch):
    monkeypatch.chdir(ROOT)
    assert (ROOT / "docs/results.md").read_bytes() == render_results().encode("utf-8"), (
        "docs/results.md is stale: regenerate it with `steerlab report`"
    )
