"""The shared runner: suites, statistics, the JSONL runner (append, resume, workers, code versions),
failure phases, the oracle experiment's JSON."""

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

import steerlab.control.runner as runner
from steerlab import control
from steerlab.control.experiment import bar_data, oracle_experiment
from steerlab.control.runner import read_results, run_suite, summarize
from steerlab.control.suites import EpisodeSpec, make_suite
from steerlab.policy import (
    ActionTokenizer,
    CommandTokenizer,
    ModelConfig,
    SteerablePolicyNet,
    save_checkpoint,
)
from steerlab.stats import mean_sem


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    """An untrained tiny policy: the mechanics under test do not need a good one."""
    torch.manual_seed(0)
    long = (
        "move left and down from [1, 2] along [1, 2], [3, 4], [5, 6], [7, 8], [9, 10] "
        "toward the carrot at [1, 2]"
    )
    tok = CommandTokenizer.from_texts(
        ["reach for the carrot", "put the carrot on the plate", long + " " + long]
    )
    model = SteerablePolicyNet(
        ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len, image_size=32)
    )
    actions = np.random.default_rng(0).uniform(-0.05, 0.05, size=(64, 7))
    actions[:, 6] = np.random.default_rng(1).integers(0, 2, 64)
    return save_checkpoint(
        tmp_path_factory.mktemp("ckpt") / "p.pt",
        model,
        tok,
        ActionTokenizer.fit(actions),
        {"steps": 1},
        {"train": []},
        {},
    )


REACH = dict(splits=["in_distribution"], families=["reach"])  # 30-step episodes: quick


def test_make_suite_counts_seeds_and_refuses_bad_input():
    specs = make_suite()
    assert len(specs) == 24 * (3 + 1 + 1 + 1)
    assert {s.seed for s in specs if s.split == "spatial"} == set(range(10_000, 10_024))
    assert make_suite("semantic", 2) == [
        EpisodeSpec("put", "semantic", 10_000),
        EpisodeSpec("put", "semantic", 10_001),
    ]
    with pytest.raises(ValueError, match="unknown split 'moon'"):
        make_suite(["moon"])
    with pytest.raises(ValueError, match="family 'stack' is not defined on split 'spatial'"):
        make_suite(["spatial"], families=["stack"])
    with pytest.raises(ValueError, match="episodes_per_task"):
        make_suite(episodes_per_task=0)


def test_mean_sem_and_summarize():
    m, s = mean_sem([1, 0, 1, 0])
    assert m == 0.5 and math.isclose(s, np.std([1, 0, 1, 0], ddof=1) / 2)
    assert mean_sem([1]) == (1.0, 0.0) and all(math.isnan(v) for v in mean_sem([]))
    rows = [
        dict(
            family="put",
            split="spatial",
            seed=i,
            success=i % 2 == 0,
            partial=True,
            styles={"motion": 2},
        )
        for i in range(4)
    ]
    out = summarize(rows)
    assert out["splits"]["spatial"]["success"] == mean_sem([1, 0, 1, 0])
    assert out["splits"]["spatial"]["partial"] == (1.0, 0.0)
    assert out["splits"]["spatial"]["families"]["put"]["episodes"] == 4
    assert out["styles"] == {"motion": 8} and out["episodes"] == 4


def test_run_suite_appends_rows_and_resumes_after_an_interruption(ckpt, tmp_path, monkeypatch):
    specs = make_suite(episodes_per_task=3, **REACH)
    controller = {"policy": str(ckpt), "high_level": "oracle:point"}
    results = tmp_path / "r.jsonl"
    real, calls = runner.run_episode, []

    def dies_on_the_second(spec, ctrl):
        calls.append(spec.seed)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(spec, ctrl)

    monkeypatch.setattr(runner, "run_episode", dies_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        run_suite(specs, controller, results, workers=1, progress=False)
    assert [r["seed"] for r in read_results(results)] == [10_000]  # the finished episode was kept
    with open(results, "a") as f:
        f.write('{"torn": ')  # a crash mid-append
    monkeypatch.setattr(runner, "run_episode", real)
    summary = run_suite(specs, controller, results, workers=1, progress=False)
    rows = read_results(results)
    assert sorted(r["seed"] for r in rows) == [10_000, 10_001, 10_002]  # only the missing ones ran
    assert summary["episodes"] == 3 and summary["splits"]["in_distribution"]["seeds"] == [
        10_000,
        10_001,
        10_002,
    ]
    row = rows[0]
    assert set(row) >= {
        "family",
        "split",
        "seed",
        "controller",
        "instruction",
        "success",
        "partial",
        "steps",
        "refused",
        "timeline",
        "styles",
        "seconds",
    }
    assert json.loads(row["controller"])["checkpoint"] == summary["controller"]["checkpoint"]
    assert set(row["styles"]) == {"point"} and row["timeline"][0]["step"] == 0
    for r in rows:  # an untrained policy: where each failure stopped, by the judge's reading
        assert (r["failure_phase"] is None) == r["success"]
        assert r["success"] or r["failure_phase"] in runner.FAILURE_PHASES
    assert summary["code_version"]


def test_spawned_workers_give_the_same_rows_as_one_process(ckpt, tmp_path):
    specs = make_suite(episodes_per_task=2, **REACH)
    controller = {"policy": str(ckpt), "high_level": "oracle:any"}
    one = run_suite(specs, controller, tmp_path / "a.jsonl", workers=1, progress=False)
    two = run_suite(specs, controller, tmp_path / "b.jsonl", workers=2, progress=False)
    strip = lambda rows: sorted((r["seed"], r["success"], json.dumps(r["timeline"])) for r in rows)  # noqa: E731
    assert strip(read_results(tmp_path / "a.jsonl")) == strip(read_results(tmp_path / "b.jsonl"))
    assert one["splits"] == two["splits"]


@dataclasses.dataclass(frozen=True)
class CoinSpec:
    """A spec of another suite: the runner only needs a dataclass whose fields its rows repeat."""

    coin: str
    seed: int


def toss(spec, controller):
    """An episode function (top level: spawned workers import it by name)."""
    return {
        **dataclasses.asdict(spec),
        "controller": control.controller_key(controller),
        "heads": spec.seed % 2 == 0,
    }


def count_heads(rows):
    return {"episodes": len(rows), "heads": sum(r["heads"] for r in rows)}


def test_run_suite_takes_another_suites_episode_function_and_summary(ckpt, tmp_path):
    specs = [CoinSpec("penny", seed) for seed in range(4)]
    results = tmp_path / "coins.jsonl"
    kw = dict(workers=2, progress=False, episode_fn=toss, summary_fn=count_heads)
    first = run_suite(specs[:3], {"policy": str(ckpt)}, results, **kw)  # in spawned workers
    assert first["episodes"] == 3 and first["heads"] == 2 and first["controller"]["checkpoint"]
    again = run_suite(specs, {"policy": str(ckpt)}, results, **kw)
    assert again["episodes"] == 4 and again["heads"] == 2
    assert sorted(r["seed"] for r in read_results(results)) == [
        0,
        1,
        2,
        3,
    ]  # only the missing one ran


def test_rows_of_other_code_are_run_again_not_reused(ckpt, tmp_path, monkeypatch):
    specs = [CoinSpec("penny", seed) for seed in range(2)]
    results = tmp_path / "coins.jsonl"
    kw = dict(workers=1, progress=False, episode_fn=toss, summary_fn=count_heads)
    monkeypatch.setattr(runner, "code_version", lambda: "abc1234")
    first = run_suite(specs, {"policy": str(ckpt)}, results, **kw)
    assert first["controller"]["code_version"] == "abc1234"
    assert len(read_results(results)) == 2
    run_suite(specs, {"policy": str(ckpt)}, results, **kw)
    assert len(read_results(results)) == 2  # same code: resumed, nothing ran
    monkeypatch.setattr(runner, "code_version", lambda: "def5678+dirty")
    later = run_suite(specs, {"policy": str(ckpt)}, results, **kw)
    rows = read_results(results)
    assert len(rows) == 4 and later["episodes"] == 2  # both ran again; the old rows stay unused
    assert [json.loads(r["controller"])["code_version"] for r in rows] == ["abc1234"] * 2 + [
        "def5678+dirty"
    ] * 2


def test_grasp_milestone_needs_the_hand_closed_on_the_object():
    from steerlab.sim import SteerEnv, make_task

    class Hand:
        grip = 1.0

        def act(self, image, command, state=None):
            return np.array([0, 0, 0, 0, 0, 0, self.grip])

    env = SteerEnv(make_task("put", ["carrot"], "plate"), render=False)
    obs, _ = env.reset(seed=0)
    hand = Hand()
    watched = runner._Progress(hand, env)
    watched.reset(seed=0)
    touching = env.privileged()
    env.privileged = lambda: {**touching, "grasped": np.ones(len(env.object_names), bool)}
    watched.act(obs["image"], "x", obs["state"])  # both fingers on it, the hand commanded open
    watched.see()
    assert not watched.closing and "grasp" not in watched.reached
    hand.grip = 0.0
    watched.act(obs["image"], "x", obs["state"])  # ... now commanded closed
    watched.see()
    assert watched.closing and "grasp" in watched.reached
    env.close()


def test_failure_phase_is_the_first_milestone_never_reached():
    from steerlab.sim import SteerEnv, make_task

    class Still:
        def act(self, image, command, state=None):
            return np.array([0, 0, 0, 0, 0, 0, 1.0])

    env = SteerEnv(make_task("put", ["carrot"], "plate"), render=False)
    env.reset(seed=0)
    watched = runner._Progress(Still(), env)
    watched.reset(seed=0)
    assert watched.failure_phase() == "reach"  # the hand never came near the carrot
    plate = env.world_state().pos[env.object_names.index("plate")]
    env.place("carrot", [plate[0], plate[1], 0.08])  # over the plate, high: lifted, never grasped
    assert watched.failure_phase() == "reach" and {"lift", "carry"} <= watched.reached
    watched.reached |= {"reach", "grasp"}  # as if the hand had brought it there
    assert watched.failure_phase() == "place"
    env.place("carrot", [plate[0], plate[1], 0.03])  # on the plate: done ...
    assert watched.failure_phase() == "release" and "place" in watched.reached
    env.place("carrot", [plate[0] + 0.2, plate[1], 0.03])  # ... and undone: still "release"
    assert watched.failure_phase() == "release"
    env.close()


def _failed(split, phase):
    return {"split": split, "success": False, "failure_phase": phase}


def test_failure_counts_and_their_table():
    rows = [
        _failed("spatial", "grasp"),
        _failed("spatial", "grasp"),
        _failed("spatial", "gave up"),
        {"split": "spatial", "success": True, "failure_phase": None},
        _failed("motion", "carry"),
        _failed("motion", None),
        {"split": "semantic", "success": True, "failure_phase": None},
    ]
    counts = runner.failure_counts(rows)
    assert counts == {
        "motion": {"carry": 1, "unknown": 1},
        "semantic": {},
        "spatial": {"grasp": 2, "gave up": 1},
    }
    assert list(counts["spatial"]) == ["grasp", "gave up"]  # in FAILURE_PHASES order
    table = control.experiment.format_failures({"task": counts}).splitlines()
    header = table[0].split()
    assert header[-2:] == ["unknown", "failed"] and "carry" in header
    spatial = next(line for line in table if line.startswith("task / spatial")).split()
    assert spatial[-1] == "3" and spatial[header.index("grasp") + 1] == "2"


def test_run_suite_refuses_a_missing_checkpoint_and_a_bad_backend(ckpt, tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        run_suite(
            make_suite(episodes_per_task=1, **REACH), {"policy": "nope.pt"}, tmp_path / "r.jsonl"
        )
    with pytest.raises(ValueError, match="backend"):
        run_suite(
            make_suite(episodes_per_task=1, **REACH),
            {"policy": str(ckpt)},
            tmp_path / "r.jsonl",
            backend="mpi",
        )


def test_oracle_experiment_writes_its_json(ckpt, tmp_path, monkeypatch):
    monkeypatch.setitem(control.SUITE_FAMILIES, "in_distribution", ("reach",))
    out = oracle_experiment(
        ckpt,
        splits=["in_distribution"],
        episodes_per_task=1,
        workers=1,
        results_dir=tmp_path,
        methods=["task", "all styles"],
        progress=False,
    )
    doc = control.load_results(tmp_path / "oracle.json")
    assert doc == json.loads(json.dumps(out))
    assert set(doc["methods"]) == {"task", "all styles"}
    assert doc["methods"]["all styles"]["high_level"] == "oracle:any"
    assert doc["checkpoints"]["policy"]["sha256_12"] == control.experiment.file_digest(ckpt)
    assert (
        doc["suite"]["episodes_per_task"] == 1 and doc["code_version"] and doc["run"]["seconds"] > 0
    )
    assert set(doc["failures"]) == {"task", "all styles"}
    for method, per_split in doc["failures"].items():
        failed = round(1 - doc["methods"][method]["splits"]["in_distribution"]["success"][0])
        assert sum(per_split["in_distribution"].values()) == failed
    bars = bar_data(doc)
    assert list(bars) == ["task", "all styles"]  # the paper's order, though JSON sorted the keys
    assert set(bars["task"]) == {"in_distribution"} and len(bars["task"]["in_distribution"]) == 2
    assert len(control.plot_experiment(doc).axes[0].patches) == 2  # one bar per method
    with pytest.raises(ValueError, match="unknown methods"):
        oracle_experiment(ckpt, methods=["telepathy"], results_dir=tmp_path)


def test_load_results_names_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.json"):
        control.load_results(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="'methods'"):
        control.load_results(tmp_path / "bad.json")


@pytest.mark.slow
def test_ray_backend_on_a_local_instance(ckpt, tmp_path):
    pytest.importorskip("ray", reason="Ray is optional: pip install 'steerlab[ray]'")
    specs = make_suite(episodes_per_task=2, **REACH)
    controller = {"policy": str(ckpt), "high_level": "oracle:subtask"}
    out = run_suite(
        specs, controller, tmp_path / "ray.jsonl", workers=2, backend="ray", progress=False
    )
    local = run_suite(specs, controller, tmp_path / "local.jsonl", workers=1, progress=False)
    assert out["episodes"] == 2 and out["splits"] == local["splits"]


def test_oracle_trend_checks_each_claim():
    bars = {
        "task": {"semantic": (0.1, 0), "spatial": (0.2, 0)},
        "motion": {"semantic": (0.3, 0), "spatial": (0.7, 0)},
        "trace/point": {"semantic": (0.6, 0), "spatial": (0.5, 0)},
        "all styles": {"semantic": (0.9, 0), "spatial": (0.85, 0)},
    }
    assert all(control.oracle_trend(bars).values()) and len(control.oracle_trend(bars)) == 5
    bars["trace/point"]["semantic"] = (0.3, 0)  # a tie does not lead
    assert not control.oracle_trend(bars)["trace/point leads the single styles on semantic"]
    bars["motion"]["spatial"] = (0.1, 0)
    trend = control.oracle_trend(bars)
    assert not trend["motion leads the single styles on spatial"]
    assert not trend["every single style beats the task command alone"]
