"""The multi-step rubric suite: scoring with revocation, the five tasks, the runner and the
Table II summary."""

import json
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from steerlab import incontext
from steerlab.commands import parse
from steerlab.control import runner
from steerlab.incontext.experiment import PAPER_TABLE2, format_table2, table2
from steerlab.incontext.rubrics import (
    SUITE_TASKS,
    RubricItem,
    RubricSpec,
    RubricTracker,
    make_rubric_suite,
    run_rubric_episode,
    run_rubric_suite,
    suite_task,
    summarize_rubrics,
)
from steerlab.sim import SteerEnv, sample_layout


class StillPolicy:
    def act(self, image, command, state):
        return np.array([0, 0, 0, 0, 0, 0, 1.0])


def flag(name, keep=False):
    return RubricItem(name, lambda w: w.flags[name], keep=keep)


def world(**flags):
    return SimpleNamespace(flags=flags)


# ---------------------------------------------------------------- scoring


def test_credit_is_revoked_when_undone_but_pick_ups_keep_it():
    t = RubricTracker([flag("picked", keep=True), flag("placed")])
    assert t.update(world(picked=True, placed=False)) == [True, False]
    assert t.update(world(picked=False, placed=True)) == [True, True]  # done: frozen from here
    assert t.done and t.progress == 1.0
    assert t.update(world(picked=False, placed=False)) == [True, True]
    u = RubricTracker([flag("picked", keep=True), flag("placed"), flag("other")])
    u.update(world(picked=True, placed=True, other=False))
    u.update(
        world(picked=False, placed=False, other=False)
    )  # the placed object was taken off again
    assert u.credits == [True, False, False] and not u.done and u.progress == pytest.approx(1 / 3)
    assert u.history == [[True, True, False], [True, False, False]]
    with pytest.raises(ValueError, match="at least one item"):
        RubricTracker([])


# ---------------------------------------------------------------- the suite


def test_suite_tasks_parse_and_have_the_papers_rubric_sizes():
    sizes = {"long_horizon_1": 4, "long_horizon_2": 6, "motion": 4, "spatial": 2, "semantic": 2}
    for name in SUITE_TASKS:
        for prompt in (0, 1):
            task, rubric = suite_task(RubricSpec(name, prompt, 20_000 + prompt))
            parse(task.instruction)  # the task-only policy is given this text
            assert len(rubric) == sizes[name], (name, [r.text for r in rubric])
            again, _ = suite_task(RubricSpec(name, prompt, 20_000 + prompt))
            assert again == task
    assert suite_task(RubricSpec("semantic", 1, 0))[0].objects[0] == "screw"
    with pytest.raises(ValueError, match="no task 'cook'"):
        suite_task(RubricSpec("cook", 0, 0))


def test_make_rubric_suite_alternates_prompts_and_spatial_sides():
    specs = make_rubric_suite(8, tasks=["spatial"])
    assert [s.prompt for s in specs] == [0, 1] * 4
    sides = [(s.prompt, suite_task(s)[0].side) for s in specs]
    for p in (0, 1):
        assert sorted(side for q, side in sides if q == p) == ["left", "left", "right", "right"]
    with pytest.raises(ValueError, match="unknown task"):
        make_rubric_suite(2, tasks=["dance"])


def scene(spec):
    task, rubric = suite_task(spec)
    env = SteerEnv(task, render=False)
    env.reset(
        seed=spec.seed, options={"layout": sample_layout(task, np.random.default_rng(spec.seed))}
    )
    return task, rubric, env


def score(rubric, env):
    return [bool(item.check(env.world_state())) for item in rubric]


def test_stacking_rubric_reads_the_sim():
    task, rubric, env = scene(RubricSpec("motion", 1, 3))
    try:
        towel = env.world_state().pos[env.object_names.index("towel")]
        assert score(rubric, env) == [False, False, False, False]
        env.place("yellow_block", [towel[0], towel[1], towel[2] + 0.026])
        env.place("green_block", [towel[0], towel[1], towel[2] + 0.066])
        mujoco.mj_step(env.model, env.data, nstep=200)
        assert score(rubric, env) == [False, True, False, True]
        env.place("yellow_block", [0.25, 0.15, 0.02])
        assert score(rubric, env)[1] is False
    finally:
        env.close()


def test_only_on_plate_rubric_reads_the_sim():
    task, rubric, env = scene(RubricSpec("long_horizon_1", 0, 5))
    try:
        main, other = task.objects
        assert score(rubric, env) == [False, False, False, False]
        plate = env.world_state().pos[env.object_names.index("plate")]
        env.place(other, [0.25, 0.18 if plate[1] < 0.05 else -0.12, 0.03])
        env.place(main, [plate[0], plate[1], plate[2] + 0.03])
        mujoco.mj_step(env.model, env.data, nstep=200)
        assert score(rubric, env) == [
            True,
            True,
            False,
            True,
        ]  # moved, not picked: interaction without a pick-up
    finally:
        env.close()


# ---------------------------------------------------------------- running and the table


def test_episode_row_scores_every_query_and_the_end():
    controller = {"policy": "unused.pt", "high_level": "incontext:offline", "queries": 3}
    row = run_rubric_episode(
        RubricSpec("spatial", 0, 7), controller, keep_images=True, policy=StillPolicy()
    )
    assert row["steps"] == 60 and len(row["timeline"]) == 3 and len(row["scores"]) == 4
    assert row["progress"] == 0.0 and row["credits"] == [False, False] and not row["complete"]
    assert sum(row["styles"].values()) == 3 and len(row["frames"]) == 3
    assert not any(t["fallback"] for t in row["timeline"])
    stats = row["high_level_stats"]  # the planner saw through the tiny VLM, the default
    assert set(stats) == {"vlm_questions", "vlm_unparsed"} and stats["vlm_questions"] >= 9
    assert row["high_level"].trace[0].style == "point"  # two plates: a point names the right one
    json.dumps({k: v for k, v in row.items() if k not in ("frames", "high_level")})


def test_run_rubric_suite_appends_resumes_and_summarises(tmp_path, monkeypatch):
    ckpt = tmp_path / "still.pt"
    ckpt.write_bytes(b"")
    still = StillPolicy()
    monkeypatch.setattr(runner, "cached_policy", lambda path, *settings: still)
    controller = {"policy": str(ckpt), "high_level": "task", "queries": 1}
    specs = make_rubric_suite(2, tasks=["semantic", "spatial"])
    out = tmp_path / "r.jsonl"
    first = run_rubric_suite(specs[:2], controller, out, workers=1, progress=False)
    assert first["episodes"] == 2 and list(first["tasks"]) == ["semantic"]
    again = run_rubric_suite(specs, controller, out, workers=1, progress=False)
    assert len(out.read_text().splitlines()) == 4 and again["episodes"] == 4
    assert again["progress"] == (0.0, 0.0) and again["styles"] == {"subtask": 4}
    with pytest.raises(FileNotFoundError):
        run_rubric_suite(specs, {"policy": str(tmp_path / "missing.pt")}, out, workers=1)


def test_summary_and_table_put_ours_beside_the_papers():
    rows = [
        {
            "task": "spatial",
            "prompt": p,
            "seed": s,
            "progress": v,
            "complete": v == 1.0,
            "styles": {"point": 2},
            "instruction": f"put it {p}",
        }
        for p, s, v in [(0, 1, 1.0), (0, 2, 0.5), (1, 3, 0.0)]
    ]
    summary = summarize_rubrics(rows)
    assert summary["prompts"]["spatial/0"]["progress"] == pytest.approx((75.0, 25.0))
    assert summary["tasks"]["spatial"]["episodes"] == 3 and summary["styles"] == {"point": 6}
    assert "vlm" not in summary  # no VLM drove these episodes
    table = table2({"full": summary})
    assert len(table) == len(PAPER_TABLE2) and table[-1]["paper_full"] == (84.0, 3.7)
    spatial = next(r for r in table if r["row"] == "spatial/0")
    assert (
        spatial["full"] == pytest.approx((75.0, 25.0))
        and spatial["saycan"] is None
        and spatial["paper_saycan"] == 80.0
    )
    text = format_table2(table)
    assert "84±4" in text and "75±25 / 100" in text


def test_incontext_experiment_writes_the_table(tmp_path, monkeypatch):
    paths, policies = {}, {}
    for role in ("steerable", "baseline"):
        paths[role] = tmp_path / f"{role}.pt"
        paths[role].write_bytes(role.encode())
        policies[str(paths[role])] = StillPolicy()
    monkeypatch.setattr(runner, "cached_policy", lambda path, *settings: policies[str(path)])
    out = incontext.incontext_experiment(
        paths["steerable"],
        paths["baseline"],
        episodes=2,
        workers=1,
        results_dir=tmp_path / "ic",
        tasks=["semantic"],
        queries=1,
        progress=False,
    )
    assert set(out["summaries"]) == set(incontext.CONTROLLERS) and out["episodes_per_task"] == 2
    assert out["warnings"] == [] and out["perception"] == "vlm"
    assert out["checkpoints"]["baseline"]["path"] == str(paths["baseline"])
    assert out["checkpoints"]["vlm"]["sha256"] and out["summaries"]["full"]["perception"]
    saved = json.loads((tmp_path / "ic" / "incontext.json").read_text())
    assert (
        saved["table"][-1]["row"] == "aggregate"
        and len((tmp_path / "ic" / "incontext.jsonl").read_text().splitlines()) == 8
    )
    one = incontext.incontext_experiment(
        paths["steerable"],
        paths["baseline"],
        episodes=1,
        workers=1,
        tasks=["semantic"],
        queries=1,
        results_dir=tmp_path / "one",
        out=tmp_path / "one.json",
        controllers=[incontext.PLANNERS["saycan"]],
        progress=False,
        perception="privileged",
    )
    assert (
        list(one["summaries"]) == ["saycan"]
        and json.loads((tmp_path / "one.json").read_text())["episodes_per_task"] == 1
    )
    assert one["perception"] == "privileged" and "vlm" not in one["checkpoints"]
    high = one["summaries"]["saycan"]["controller"]["high_level"]
    assert high == "incontext:saycan:privileged" and "perception" not in one["summaries"]["saycan"]
    with pytest.raises(ValueError, match="unknown perception 'sam'"):
        incontext.incontext_experiment(
            paths["steerable"], paths["baseline"], results_dir=tmp_path, perception="sam"
        )
    assert set(incontext.PLANNERS.values()) <= set(incontext.ALL_CONTROLLERS)
    with pytest.raises(ValueError, match="allow_fallback is for a VLM controller"):
        incontext.incontext_experiment(
            paths["steerable"], paths["baseline"], results_dir=tmp_path, allow_fallback=True
        )
    with pytest.raises(ValueError, match="unknown controller 'oracle'"):
        incontext.incontext_experiment(
            paths["steerable"], paths["baseline"], results_dir=tmp_path, controllers=["oracle"]
        )
