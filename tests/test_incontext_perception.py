"""The offline planner's perception: the tiny VLM's (the default) never reads privileged truth, a
perfect answerer gives the privileged parse, bad answers and bad checkpoints fail cleanly."""

import types

import numpy as np
import pytest

from steerlab import cli
from steerlab.conventions import COORD_MAX
from steerlab.incontext import InContextPlanner, RubricSpec, scene_from_env, suite_task
from steerlab.incontext.perception import (
    VLMPerception,
    instruction_names,
    make_perception,
    paint_over,
)
from steerlab.io import data_samples
from steerlab.policy.trainer import CheckpointError
from steerlab.sim import SteerEnv, sample_layout

VLM = data_samples() / "checkpoints" / "vlm.pt"


def suite_env(task: str, prompt: int = 0, seed: int = 20_001):
    """A rubric-suite episode's env, reset, and its first observation."""
    spec, _ = suite_task(RubricSpec(task, prompt, seed))
    env = SteerEnv(spec)
    obs, _ = env.reset(
        seed=seed, options={"layout": sample_layout(spec, np.random.default_rng([seed, 1]))}
    )
    return env, obs


class Public:
    """All VLM perception may read of an env: the instruction, the camera's projection and the
    robot's own pose and state. Anything else (segmentation, objects, labels) raises."""

    def __init__(self, env):
        self._env = env
        self.task = types.SimpleNamespace(instruction=env.task.instruction)

    def project(self, points):
        return self._env.project(points)

    def unproject(self, pixels, z=None, depth=None):
        return self._env.unproject(pixels, z=z, depth=depth)

    def tool_pose(self):
        return self._env.tool_pose()

    def state(self):
        return self._env.state()


class Perfect:
    """A scripted answerer that points where the privileged parse says (mirrored in the mirror
    image; the twin not painted over), and gives no point for a kind the scene lacks."""

    def __init__(self, env, obs):
        self.truth, self.image = scene_from_env(env, obs), obs["image"]

    def point_batch(self, images, questions):
        out = []
        for image, q in zip(images, questions):
            label = q.removeprefix("point at the ").removesuffix(".")
            found = [o.point for o in self.truth.objects if o.label == label]
            if np.array_equal(image, self.image[:, ::-1]):
                found = [(COORD_MAX - x, y) for x, y in found]
            elif not np.array_equal(image, self.image):  # painted over: the one still shown
                found = [p for p in found if (image == self.image)[p[1] // 2, p[0] // 2].all()]
            out.append(found[0] if found else "there is none")
        return out


def test_instruction_names_the_objects_twins_and_categories():
    assert instruction_names("put the banana on the left plate") == (
        ["banana", "plate", "plate"],
        [],
    )
    assert instruction_names("stack the blocks on the towel") == (
        ["towel", "green block", "yellow block"],
        [],
    )
    named, candidates = instruction_names("sort the food and the toys into the bowl and the pot")
    assert named == ["bowl", "pot"] and {"carrot", "spoon", "green block"} <= set(candidates)
    assert "hammer" not in candidates  # a held-out kind is no robot catalogue object
    named, candidates = instruction_names("make the green block the only object on the plate")
    assert named == ["green block", "plate"] and "green block" not in candidates


def test_paint_over_fills_the_box_with_the_median_colour_only():
    image = np.zeros((128, 128, 3), np.uint8)
    image[10:20, 10:20] = 200
    out = paint_over(image, (20, 20, 39, 39))  # the 256 frame: pixels 10..19
    assert (out[15, 15] == 0).all() and (out[0, 0] == 0).all() and (out[40, 40] == 0).all()
    assert (image[15, 15] == 200).all()  # a copy


@pytest.mark.parametrize("task", ["long_horizon_2", "spatial", "motion"])
def test_a_perfect_answerer_gives_the_privileged_parse(task):
    env, obs = suite_env(task)
    try:
        truth = scene_from_env(env, obs)
        perception = VLMPerception(Perfect(env, obs))
        perception.reset(Public(env))
        seen = perception.scene(obs)
    finally:
        env.close()
    asked = set(perception.labels)  # the spatial task's distractor is not named: not asked about
    assert asked == {o.label for o in truth.objects} or task == "spatial"
    assert sorted((o.label, o.point) for o in seen.objects) == sorted(
        (o.label, o.point) for o in truth.objects if o.label in asked
    )
    assert (seen.gripper, seen.opening, seen.height) == (truth.gripper, truth.opening, truth.height)
    for o in seen.objects:  # a box from the kind's size around the point
        assert o.contains(o.point) and 0 < o.area < 0.2


def test_vlm_perception_never_reads_privileged_labels(monkeypatch):
    """The shipped VLM through an env that exposes nothing privileged, then through the real env
    with its labels and segmentation scrambled: the same scene."""
    env, obs = suite_env("long_horizon_1", prompt=1)
    try:
        perception = make_perception(f"vlm={VLM}")
        perception.reset(Public(env))
        guarded = perception.scene(obs)
        before = scene_from_env(env, obs)
        rng = np.random.default_rng(0)
        monkeypatch.setattr(env, "instances", list(rng.permutation(env.instances)))
        monkeypatch.setattr(
            env, "segmentation", lambda: rng.integers(-1, 3, (128, 128)).astype(np.int64)
        )
        assert scene_from_env(env, obs) != before  # scrambling changes the privileged parse
        perception.reset(env)
        scrambled = perception.scene(obs)
    finally:
        env.close()
    assert scrambled == guarded and {"green block", "plate"} <= {o.label for o in guarded.objects}
    assert perception.stats["vlm_questions"] > 0 and perception.stats["vlm_unparsed"] == 0


class Garbled:
    """An answerer whose answers do not parse: text, out of the frame, booleans, or it raises."""

    def __init__(self):
        self.calls = 0

    def point_batch(self, images, questions):
        self.calls += 1
        if len(questions) > 1:
            raise ValueError("no point in the answer")
        return [("[1, 2]", (300, 5), (True, 1), None)[self.calls % 4]]


def test_unparsed_answers_are_not_found_and_counted_and_the_planner_goes_on():
    env, obs = suite_env("semantic")
    try:
        planner = InContextPlanner("full", perception=VLMPerception(Garbled()))
        planner.reset(env)
        commands = [planner.command(obs, []) for _ in range(2)]
    finally:
        env.close()
    assert planner.trace[0].scene.objects == ()  # nothing found: the task itself is said
    assert commands == [env.task.instruction] * 2
    assert planner.stats["vlm_unparsed"] == planner.stats["vlm_questions"] == 6  # 2 + 2 + 2


def test_a_bad_vlm_checkpoint_is_one_clear_error(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="vlm checkpoint"):
        make_perception(f"vlm={tmp_path / 'none.pt'}")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt or not a checkpoint"):
        make_perception(f"vlm={tmp_path / 'junk.pt'}")
    policy = data_samples() / "checkpoints" / "steerable.pt"
    with pytest.raises(CheckpointError, match="expected kind 'steerlab.vlm'"):
        make_perception(f"vlm={policy}")
    with pytest.raises(ValueError, match="unknown perception 'sam'"):
        make_perception("sam")
    out = tmp_path / "ic.json"
    argv = ["eval", "--suite", "incontext", "--vlm", str(policy), "--out", str(out)]
    assert cli.main([*argv, "--task", "spatial", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "expected kind 'steerlab.vlm'" in err
    assert not out.exists() and not (tmp_path / "incontext.jsonl").exists()
    assert cli.main([*argv[:3], "--perception", "privileged", "--vlm", str(VLM)]) == 2
    assert "--vlm is for --perception vlm" in capsys.readouterr().err


def test_an_image_the_vlm_cannot_read_is_an_error_not_a_miss():
    env, obs = suite_env("semantic")
    try:
        perception = make_perception("vlm")
        perception.reset(env)
        with pytest.raises(ValueError, match=r"image must be \(128, 128, 3\) uint8"):
            perception.scene({**obs, "image": obs["image"][:64]})
    finally:
        env.close()
