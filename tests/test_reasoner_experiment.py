"""The Table-I experiment's bookkeeping: splits, controllers, the table and its errors (no episodes
run here)."""

from pathlib import Path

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


def test_the_task_only_policy_from_the_vlm_adds_one_controller():
    c = controllers("s.pt", "b.pt", "r.pt", "n.pt", baseline_vlm="bv.pt")
    assert list(c) == ["reasoner", "no_reasoning", "standard", "standard_vlm", "steerable_task"]
    assert c["standard_vlm"] == {"policy": "bv.pt", "high_level": "task"}
    assert PAPER_AGGREGATE["standard_vlm"] == PAPER_AGGREGATE["standard"] == (50.5, 4.7)


def _pin(controller):
    """`pin_checkpoint` without loading a policy: the digest is the policy's path."""
    return {
        "arm": "mean",
        **controller,
        "checkpoint": f"#{controller['policy']}",
        "code_version": "v2",
    }


def test_only_runs_the_named_controllers_and_keeps_the_others(tmp_path, monkeypatch):
    """``only``: the other rows come from the file already there, each with its own code version;
    a file of other seeds or other checkpoints keeps none."""
    from steerlab.control import runner
    from steerlab.io import read_json, write_json

    shipped = Path(__file__).resolve().parents[1] / "data_samples" / "checkpoints"
    paths = [
        shipped / f"{n}.pt" for n in ("steerable", "baseline", "reasoner", "reasoner_noreason")
    ]
    have = available_splits()[0]
    ran = []

    def run_suite(specs, controller, path, **kw):
        ran.append(path.stem)
        splits = {s: {"success": (0.25, 0.1)} for s in have}
        return {"success": (0.25, 0.1), "splits": splits, "controller": _pin(controller)}

    monkeypatch.setattr(runner, "pin_checkpoint", _pin)
    monkeypatch.setattr(runner, "run_suite", run_suite)
    out = tmp_path / "reasoner.json"
    first = reasoner_experiment(*paths, results_dir=tmp_path, out=out, progress=False)
    assert ran == ["reasoner", "no_reasoning", "standard", "steerable_task"]
    old = read_json(out, "results file")
    old["controllers"]["standard"]["code_version"] = "v1"
    write_json(out, old)
    ran.clear()
    again = reasoner_experiment(
        *paths, results_dir=tmp_path, out=out, baseline_vlm=paths[1], only=["standard_vlm"]
    )
    assert ran == ["standard_vlm"] and again["seed"] == first["seed"] == 15_000
    assert again["controllers"]["standard"]["code_version"] == "v1"
    assert [r["standard_vlm"] for r in again["table"]][-1] == [25.0, 10.0]
    with pytest.raises(ValueError, match="has seed 15000, this run 15024"):
        reasoner_experiment(*paths, results_dir=tmp_path, out=out, seed=15_024, only=["standard"])
    other = [paths[0], paths[0], *paths[2:]]  # another baseline: its row cannot be kept
    with pytest.raises(ValueError, match="its standard row was run with other checkpoint, policy"):
        reasoner_experiment(*other, results_dir=tmp_path, out=out, only=["reasoner"])
    with pytest.raises(ValueError, match="no controllers \\['moon'\\]"):
        reasoner_experiment(*paths, results_dir=tmp_path, out=out, only=["moon"])
    with pytest.raises(ValueError, match="which does not exist"):
        reasoner_experiment(
            *paths, results_dir=tmp_path, out=tmp_path / "x.json", only=["standard"]
        )


def test_only_and_baseline_vlm_are_flags_of_the_reasoner_suite(tmp_path, capsys):
    out = tmp_path / "o.json"
    assert main(["eval", "--suite", "oracle", "--only", "standard", "--out", str(out)]) == 2
    assert "--only is for --suite reasoner" in capsys.readouterr().err and not out.exists()
    assert main(["eval", "--suite", "oracle", "--baseline-vlm", "b.pt", "--out", str(out)]) == 2
    assert "--baseline-vlm is for --suite reasoner" in capsys.readouterr().err
