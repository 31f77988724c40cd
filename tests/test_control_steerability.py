"""Steerability checks in the real sim, with scripted stand-ins for the policy: from the start
pose, and per style from phases across the task."""

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")

from steerlab import sim  # noqa: E402
from steerlab.commands import Motion, Point, Trace, parse  # noqa: E402
from steerlab.commands.features import object_phrase  # noqa: E402
from steerlab.control.steerability import (  # noqa: E402
    AXES,
    PHASES,
    STYLE_CHECKS,
    TRACE_POINTS,
    TRACE_TOL,
    format_style_table,
    motion_agreement,
    plot_style_table,
    point_reaching,
    reach_phase,
    style_steerability,
    style_table,
)
from steerlab.viz.plots import rate_heatmap  # noqa: E402


class Scripted:
    """Acts like a `Policy`: "move <dir>" moves 3 cm a step that way, anything else stands still."""

    def __init__(self, swap=None):
        self.seen, self.swap = [], swap or {}

    def act(self, image, command, state=None):
        assert image.dtype == np.uint8 and image.shape[-1] == 3
        self.seen.append(command)
        action = np.zeros(7, np.float32)
        action[6] = 1.0
        word = self.swap.get(command, command).removeprefix("move ")
        if word in AXES:
            action[:3] = 0.03 * np.asarray(AXES[word])
        return action


def test_motion_agreement_scores_following_and_contrary_policies():
    result = motion_agreement(Scripted(), seeds=[0], directions=("left", "up", "backward"), steps=3)
    assert result["agreement"] == 1.0
    assert all(r["along_m"] > 0.05 for r in result["rows"])
    path = result["paths"][(0, "left")]
    assert path.shape == (4, 3) and path[-1, 1] > path[0, 1]
    contrary = motion_agreement(
        Scripted({"move left": "move right"}), seeds=[0], directions=("left",), steps=3
    )
    assert contrary["agreement"] == 0.0 and contrary["rows"][0]["cosine"] < -0.9


def test_point_reaching_fails_for_a_still_policy():
    policy = Scripted()
    result = point_reaching(policy, seeds=[0], steps=2)
    assert result["reached"] == 0.0 and result["rows"][0]["miss_m"] > 0.02
    assert policy.seen[0].startswith("reach for the object at [")
    assert result["paths"][0].shape == (3, 3)


# ------------------------------------------------------------------ across the task

SEED = 10_002  # a put task whose expert reaches every phase in a few steps


class Follower:
    """Does exactly what each command says, reading the sim's truth (``envs[-1]`` is the env in
    use): every `style_steerability` check must pass."""

    def __init__(self, envs):
        self.envs = envs

    def reset(self, last_action=None, seed=None):
        self.grip = 1.0 if last_action is None else float(last_action[6])
        self.waypoints = None

    def act(self, image, command, state=None):
        env = self.envs[-1]
        priv, (target, _) = env.privileged(), env.target_pose
        name = {object_phrase(n): n for n in env.object_names}
        cmd = parse(command)
        if isinstance(cmd, Motion):
            step = 0.02 * sum((np.asarray(AXES[d], float) for d in cmd.directions), np.zeros(3))
        elif isinstance(cmd, Point):
            step = self._over(env, target, name[cmd.obj], 0.10)
        elif isinstance(cmd, Trace):
            step = self._along(env, target, cmd.points)
        else:  # a subtask
            i = env.object_names.index(name[cmd.obj])
            if cmd.skill == "reach":
                goal = priv["object_pos"][i] + [0, 0, 0.01]
                step = self._over(env, target, name[cmd.obj], target[2])
                if not step.any():
                    step = goal - target
            elif cmd.skill == "grasp":
                step, self.grip = np.zeros(3), 0.0
            elif cmd.skill == "move":
                step = self._over(env, target, name[cmd.target], 0.12)
            else:  # place: the held object's bottom 8 mm over the target's surface
                j = env.object_names.index(name[cmd.target])
                surface = priv["object_pos"][j, 2] + env.instances[j].spec.surface
                step = np.array([0, 0, surface + 0.008 - priv["object_bottom"][i]])
        norm = np.linalg.norm(step)
        step = step * min(1.0, 0.03 / norm) if norm > 0 else step
        return np.array([*step, 0, 0, 0, self.grip], np.float32)

    def _over(self, env, target, name, height):
        """Toward the held object (or the tool) above body ``name``, rising to ``height`` first."""
        priv = env.privileged()
        held = np.flatnonzero(priv["grasped"])
        here = priv["object_pos"][held[0], :2] if len(held) else priv["tool_pos"][:2]
        gap = priv["object_pos"][env.object_names.index(name), :2] - here
        if np.linalg.norm(gap) < 0.005:
            return np.zeros(3)
        if target[2] < height - 0.005:
            return np.array([0, 0, height - target[2]])
        return np.array([*gap, 0.0])

    def _along(self, env, target, points):
        """Through the trace's pixels at the depth the hand has now: its picture is the trace."""
        if self.waypoints is None:
            cam = env.camera
            depth = -((target - cam.pos) @ cam.mat)[2]
            self.waypoints = list(env.unproject(np.asarray(points) + 0.5, depth=depth))
        while self.waypoints and np.linalg.norm(self.waypoints[0] - target) < 1e-3:
            self.waypoints.pop(0)
        return self.waypoints[0] - target if self.waypoints else np.zeros(3)


class Still:
    """Ignores every command: stands still, the hand as it was."""

    def reset(self, last_action=None, seed=None):
        self.grip = 1.0 if last_action is None else float(last_action[6])

    def act(self, image, command, state=None):
        return np.array([0, 0, 0, 0, 0, 0, self.grip], np.float32)


@pytest.fixture
def envs(monkeypatch):
    """Every env the checks make, newest last."""
    made = []

    class Recorded(sim.SteerEnv):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(sim, "SteerEnv", Recorded)
    return made


def test_reach_phase_runs_the_expert_into_each_phase():
    task, layout = sim.sample_task("put", np.random.default_rng(SEED))
    starts = {p: reach_phase(task, layout, SEED, p) for p in PHASES}
    assert len(starts["empty"].actions) == 0 and not starts["empty"].held
    assert starts["holding"].held and starts["above_target"].held
    assert not starts["low_beside"].held and starts["low_beside"].priv["tool_pos"][2] < 0.05
    assert len(starts["low_beside"].actions) < len(starts["holding"].actions)
    assert len(starts["holding"].actions) < len(starts["above_target"].actions)
    assert all(2 <= len(s.trace) <= TRACE_POINTS for s in starts.values())
    again = reach_phase(task, layout, SEED, "holding")
    np.testing.assert_array_equal(again.actions, starts["holding"].actions)
    with pytest.raises(ValueError, match="unknown phase 'airborne'.*phases"):
        reach_phase(task, layout, SEED, "airborne")


def test_a_policy_that_follows_every_command_passes_every_check(envs):
    report = style_steerability(Follower(envs), [SEED])
    failed = [r for r in report["rows"] if not r["passed"]]
    assert not failed, failed
    assert report["unreached"] == dict.fromkeys(PHASES, 0)
    for style in STYLE_CHECKS:
        for phase in PHASES:
            assert report["table"][style][phase] == {"mean": 1.0, "se": 0.0, "n": 1}
    assert all(c["mean"] <= TRACE_TOL for c in report["trace_distance_px"].values())
    text = format_style_table(report)
    assert text.splitlines()[1].startswith("point") and "1.00 ± 0.00 (1)" in text
    figure = plot_style_table(report)
    assert figure.axes[0].images[0].get_array().shape == (len(STYLE_CHECKS), len(PHASES))


def test_a_policy_that_ignores_commands_fails_them(envs):
    report = style_steerability(Still(), [SEED], phases=("empty", "holding"))
    assert not any(r["passed"] for r in report["rows"])
    assert {r["style"] for r in report["rows"]} == set(STYLE_CHECKS)
    assert all(r["distance_px"] > TRACE_TOL for r in report["rows"] if r["style"] == "trace")
    assert list(report["table"]["motion"]) == ["empty", "holding"]


def test_style_steerability_names_the_valid_choices():
    with pytest.raises(ValueError, match="unknown styles \\['telepathy'\\]; styles"):
        style_steerability(Still(), [SEED], styles=["point", "telepathy"])
    with pytest.raises(ValueError, match="unknown phases"):
        style_steerability(Still(), [SEED], phases="flying")


def test_style_table_and_rate_heatmap_on_synthetic_rows():
    rows = [
        {"style": "point", "phase": "empty", "passed": True},
        {"style": "point", "phase": "empty", "passed": False},
    ]
    table = style_table(rows, phases=("empty", "holding"), styles=("point",))
    assert table["point"]["empty"]["mean"] == 0.5 and table["point"]["empty"]["n"] == 2
    assert table["point"]["holding"] == {"mean": None, "se": None, "n": 0}
    with pytest.raises(ValueError, match="must all be"):
        rate_heatmap(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((1, 2)), ["a", "b"], ["c", "d"])
    with pytest.raises(ValueError, match="0..1"):
        rate_heatmap(np.full((1, 1), 2.0), np.zeros((1, 1)), np.ones((1, 1)), ["a"], ["b"])


def test_eval_policy_prints_the_per_style_table_and_writes_it_in_json(monkeypatch, capsys):
    from steerlab import cli, policy
    from steerlab.control import runner, steerability
    from steerlab.conventions import SEEDS

    rows = [{"style": s, "phase": p, "passed": True} for s in STYLE_CHECKS for p in PHASES]
    report = {
        "table": style_table(rows),
        "trace_distance_px": {p: {"mean": 1.0, "se": 0.0, "n": 1} for p in PHASES},
        "unreached": dict.fromkeys(PHASES, 0),
        "rows": rows,
    }
    asked = []
    monkeypatch.setattr(runner, "run_suite", lambda specs, *a, **k: {"success": (0.5, 0.1)})
    monkeypatch.setattr(policy, "load_policy", lambda *a, **k: None)
    monkeypatch.setattr(
        steerability, "motion_agreement", lambda p, s: {"agreement": 1, "agreement_se": 0}
    )
    monkeypatch.setattr(
        steerability, "point_reaching", lambda p, s: {"reached": 1, "reached_se": 0}
    )
    monkeypatch.setattr(
        steerability, "style_steerability", lambda p, seeds: asked.append(list(seeds)) or report
    )
    argv = ["eval-policy", "--policy", "p.pt", "--seeds", "dev", "--steer-seeds", "2"]
    assert cli.main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out.splitlines()[-1])
    dev = SEEDS["dev"].start
    assert out["seed"] == dev and asked == [[dev, dev + 1]]
    assert out["steerability_by_style"] == json.loads(
        json.dumps({k: v for k, v in report.items() if k != "rows"})
    )
    assert format_style_table(out["steerability_by_style"]) == format_style_table(report)  # sorted
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert format_style_table(report) in printed and "steerability_by_style" not in printed
    assert cli.main([*argv, "--no-per-style", "--json"]) == 0
    assert "steerability_by_style" not in json.loads(capsys.readouterr().out.splitlines()[-1])
