"""The tour reads its stages for the learner: what a toy run's figure means, and what the shipped
checkpoints score on the same stage (`steerlab.report.shipped_scores`, from the results files)."""

import json

import pytest

from steerlab import cli
from steerlab.io import data_samples
from steerlab.report import shipped_scores

RESULTS = data_samples() / "results"

#: one stage result each, shaped as the tour's stages return them
RESULTS_OF = {
    "collect": {"episodes": 16, "steps": 700, "success_rate": {"put": 1.0}},
    "label": {
        "episodes": 16,
        "subtasks": 80,
        "detours": 8,
        "commands": 1000,
        "unique_commands": 800,
        "per_style": {"task": 160, "point": 150},
    },
    "train": {"steps": 200, "val": {"loss": 3.1, "xyz_error_mm": 6.0, "gripper_accuracy": 0.8}},
    "eval_policy": {
        "task_success": [0.0, 0.0],
        "motion_agreement": [0.5, 0.2],
        "point_reaching": [0.0, 0.0],
    },
    "oracle": {
        "metric": "success %",
        "episodes": 4,
        "scores": {"task": {"spatial": [0.0, 0.0]}, "all styles": {"spatial": [50.0, 50.0]}},
    },
    "reasoner": {
        "metric": "success %",
        "episodes": 8,
        "scores": {n: {"in_distribution": [0.0, 0.0], "aggregate": [0.0, 0.0]} for n in "abcd"},
    },
    "incontext": {
        "metric": "progress %",
        "episodes": 8,
        "scores": {"full": {"spatial": [50.0, 0.0], "aggregate": [50.0, 0.0]}},
    },
}


def shipped() -> dict:
    out = {s: shipped_scores(f, c, RESULTS) for s, (f, c) in cli.TOUR_COLUMNS.items()}
    out["reasoner_paper"] = shipped_scores("reasoner", "aggregate", RESULTS)["paper"]
    return out


def test_shipped_scores_read_the_committed_results_files():
    oracle = shipped_scores("oracle", "spatial", RESULTS)
    doc = json.loads((RESULTS / "oracle.json").read_text())
    mean = doc["methods"]["all styles"]["splits"]["spatial"]["success"][0]
    assert oracle["scores"]["all styles"][0] == round(100 * mean, 1)
    assert oracle["file"] == "data_samples/results/oracle.json" and oracle["episodes_per_task"]
    table2 = shipped_scores("incontext", "spatial", RESULTS)
    assert set(table2["scores"]) == set(table2["paper"]) and table2["metric"] == "progress %"
    assert shipped_scores("reasoner", "aggregate", RESULTS)["paper"]["reasoner"] == 84.6
    assert shipped_scores("oracle", "moon", RESULTS) is None


def test_shipped_scores_without_a_file_or_for_an_unknown_experiment(tmp_path):
    assert shipped_scores("oracle", "spatial", tmp_path) is None
    with pytest.raises(ValueError, match="oracle, reasoner or incontext"):
        shipped_scores("affordance", "spatial", tmp_path)


def test_every_stage_says_what_its_figure_means_once():
    size = {k: v[0] for k, v in cli.TOUR_SIZES.items()}
    figures = shipped()
    lines = []
    for name, result in RESULTS_OF.items():
        lines.append(cli._tour_line(name, result))
        notes = cli._tour_notes(name, result, size, figures)
        assert notes, f"{name}: no note"
        lines += notes
    assert len(lines) == len(set(lines)), "a line repeats"
    text = "\n".join(lines)
    for file in ("oracle.json", "reasoner.json", "incontext.json"):
        assert f"data_samples/results/{file}" in text
    assert "near 0 % is expected" in text and "the paper (Table II, the same task)" in text


def test_the_notes_go_on_without_shipped_figures():
    size = {k: v[0] for k, v in cli.TOUR_SIZES.items()}
    for name, result in RESULTS_OF.items():
        assert all(isinstance(x, str) for x in cli._tour_notes(name, result, size, {}))
