"""The experiment end to end (a stand-in policy, tiny sizes, in-process), its report, pictures and
command line."""

import json

import numpy as np
import pytest

from steerlab import affordance
from steerlab.affordance import experiment, rollouts
from steerlab.control import runner


class StillPolicy:
    command_tokenizer = type("Tok", (), {"words": ["carrot", "plate"]})()

    def encode_command(self, text):
        return np.zeros(1)

    def act(self, image, command, state):
        return np.array([0, 0, 0, 0, 0, 0, 1.0])


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """One tiny run (workers=1 runs in this process, so the stand-in policy is used everywhere)."""
    tmp = tmp_path_factory.mktemp("affordance")
    policy = StillPolicy()
    with pytest.MonkeyPatch.context() as mp:
        for module in (experiment, runner):  # the rollouts and rubrics load through runner's
            mp.setattr(module, "cached_policy", lambda path, *settings: policy)
        ckpt = tmp / "policy.pt"
        ckpt.write_bytes(b"a stand-in checkpoint")
        kwargs = dict(
            states=3,
            online=2,
            batch=1,
            steps=2,
            episodes_per_task=1,
            splits=["spatial"],
            rubric_episodes=1,
            rubric_tasks=["spatial"],
            queries=1,
            workers=1,
            progress=False,
        )
        out = affordance.affordance_experiment(ckpt, tmp / "run", **kwargs)
        yield out, tmp / "run", ckpt, kwargs


def test_every_stage_writes_its_part_and_a_rerun_resumes(result, monkeypatch):
    out, folder, ckpt, kwargs = result
    assert (
        json.loads((folder / "affordance.json").read_text())["data"]["trials"]
        == out["data"]["trials"]
    )
    assert out["data"]["trials"] == 3 * len(affordance.ARMS) and out["data"]["online_trials"] == 2
    assert out["chooser"]["trials"] == out["data"]["trials"] + 2
    assert affordance.StyleChooser.load(out["chooser"]["final"]).trials == out["chooser"]["trials"]
    assert sorted(p.name for p in (folder / "online").iterdir()) == [
        "chooser_000.json",
        "chooser_001.json",
        "online.jsonl",
    ]
    controllers = {(r["suite"], r["controller"]) for r in out["table"]}
    assert controllers == {("oracle splits", c) for c in experiment.CONTROLLERS} | {
        ("multi-step", "planner rules"),
        ("multi-step", "planner + learned"),
    }
    assert {(d["suite"], d["learned"]) for d in out["differences"]} == {
        ("oracle splits", "oracle + learned"),
        ("oracle splits", "planner + learned"),
        ("multi-step", "planner + learned"),
    }
    assert out["heatmap"]["arms"] == list(affordance.ARMS) and out["curve"]
    ran = []
    monkeypatch.setattr(
        rollouts, "run_state", lambda *a: ran.append(a) or pytest.fail("should have resumed")
    )
    again = affordance.affordance_experiment(ckpt, folder, **kwargs)
    assert ran == [] and again["table"] == out["table"]


def test_report_bars_and_pictures(result):
    out = result[0]
    text = affordance.format_report(out)
    assert "oracle rules" in text and "planner + learned - planner rules" in text
    bars = affordance.bar_data(out)
    assert set(bars) == set(experiment.CONTROLLERS) and set(bars["oracle rules"]) == {"spatial"}
    assert set(affordance.bar_data(out, "multi-step")) == {"planner rules", "planner + learned"}
    assert (
        affordance.heatmap(out["heatmap"]).axes
        and affordance.learning_curve_figure(out["curve"]).axes
    )
    with pytest.raises(ValueError, match="no situations"):
        affordance.heatmap({"rows": [], "labels": [], "arms": ["point"], "means": [], "counts": []})
    with pytest.raises(ValueError, match="no points"):
        affordance.learning_curve_figure([])


def test_the_command_line_checks_its_arguments(capsys):
    with pytest.raises(SystemExit):
        affordance.cli_main(["--splits", "mars"])
    with pytest.raises(SystemExit):
        affordance.cli_main(["--states", "many"])
    assert "usage" in capsys.readouterr().err
