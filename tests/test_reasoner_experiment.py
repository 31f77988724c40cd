"""The Table-I experiment's bookkeeping: splits, controllers, the table and its errors (no episodes
run here)."""

import pytest

from steerlab import sim
from steerlab.cli import main
from steerlab.reasoner import (
    PAPER_AGGREGATE,
    available_splits,
    controllers,
    format_table,
    reasoner_experiment,
)
from steerlab.reasoner.experiment import TABLE_FAMILIES, make_table_suite, table_rows


def test_splits_follow_the_sim_and_report_what_is_missing():
    have, missing = available_splits()
    assert have[0] == "in_distribution" and {"motion", "spatial", "semantic"} <= set(have)
    assert ("challenge" in missing) == ("challenge" not in sim.SPLITS)
    assert set(have) | set(missing) == {
        "in_distribution",
        "challenge",
        "motion",
        "spatial",
        "semantic",
    }
    specs = make_table_suite(have, episodes_per_task=3, seed=50)
    assert len(specs) == 3 * sum(len(TABLE_FAMILIES[s]) for s in have)
    assert {(s.family, s.split) for s in specs} == {(f, s) for s in have for f in TABLE_FAMILIES[s]}
    assert sorted({s.seed for s in specs}) == [50, 51, 52]


def test_four_controllers_share_the_steerable_policy():
    c = controllers("s.pt", "b.pt", "r.pt", "n.pt")
    assert list(c) == ["reasoner", "no_reasoning", "standard", "steerable_task"]
    assert c["reasoner"] == {
        "policy": "s.pt",
        "high_level": "reasoner:r.pt",
        "query_every": 5,
        "reasoner_checkpoint": None,
    }
    assert c["no_reasoning"]["high_level"] == "reasoner:n.pt" and c["standard"] == {
        "policy": "b.pt",
        "high_level": "task",
    }


def test_table_puts_the_paper_aggregates_beside_ours():
    summary = lambda m: {"success": (m, 0.1), "splits": {"motion": {"success": (m / 2, 0.05)}}}  # noqa: E731
    result = {
        "splits": ["motion"],
        "missing_splits": ["challenge"],
        "controllers": {n: summary(0.5) for n in PAPER_AGGREGATE},
    }
    result["table"] = table_rows(result)
    assert result["table"][0] == {"split": "motion", **{n: [25.0, 5.0] for n in PAPER_AGGREGATE}}
    assert (
        result["table"][1]["paper_reasoner"] == [84.6, 3.4]
        and result["table"][1]["paper_steerable_task"] is None
    )
    text = format_table(result)
    assert (
        "50.0 ± 10.0 (paper 84.6 ± 3.4)" in text
        and "(paper 50.5 ± 4.7)" in text
        and "challenge" in text
    )


def test_bad_arguments_raise(tmp_path):
    with pytest.raises(FileNotFoundError, match="steerable checkpoint"):
        reasoner_experiment(tmp_path / "s.pt", "b", "r", "n", results_dir=tmp_path)
    for name in "sbrn":
        (tmp_path / f"{name}.pt").write_bytes(b"")
    paths = [tmp_path / f"{n}.pt" for n in "sbrn"]
    with pytest.raises(ValueError, match="episodes_per_task"):
        reasoner_experiment(*paths, episodes_per_task=0, results_dir=tmp_path)
    with pytest.raises(ValueError, match="not available"):
        reasoner_experiment(*paths, splits=["moon"], results_dir=tmp_path)


def test_the_pair_fine_tuned_from_the_vlm_adds_two_controllers(tmp_path, capsys):
    c = controllers("s.pt", "b.pt", "r.pt", "n.pt", pretrained=("rv.pt", "nv.pt"))
    assert list(c)[:2] == ["reasoner_vlm", "no_reasoning_vlm"] and len(c) == 6
    assert c["no_reasoning_vlm"]["high_level"] == "reasoner:nv.pt"
    out = tmp_path / "r.json"
    argv = ["eval", "--suite", "reasoner", "--reasoner-vlm", "rv.pt", "--out", str(out)]
    assert main(argv) == 2 and not out.exists()
    assert "--reasoner-vlm and --noreason-vlm go together" in capsys.readouterr().err
    paths = [tmp_path / f"{n}.pt" for n in "sbrn"]
    for path in paths:
        path.write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="reasoner_vlm checkpoint 'rv'"):
        reasoner_experiment(*paths, results_dir=tmp_path, pretrained=("rv", "nv"))
