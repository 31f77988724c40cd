"""SteerEnv: actions, clipping, bad input, determinism, stability, observation and privileged
schema."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest

from steerlab.data import ARRAY_FIELDS
from steerlab.sim.env import SteerEnv
from steerlab.sim.tasks import SPLIT_FAMILIES, make_task, sample_task

HOLD_OPEN = np.r_[np.zeros(6), 1.0]


@pytest.fixture
def env():
    e = SteerEnv(make_task("put", ["carrot", "spoon"], "plate"), image_size=64)
    e.reset(seed=0)
    yield e
    e.close()


def test_reset_starts_at_bridge_pose_with_open_gripper(env):
    obs, info = env.reset(seed=0)
    assert set(obs) == {"image", "state"}
    assert obs["image"].shape == (64, 64, 3) and obs["image"].dtype == np.uint8
    assert obs["state"].shape == (7,) and obs["state"].dtype == np.float32
    assert np.linalg.norm(obs["state"][:3] - [0.30, 0.0, 0.15]) < 0.02
    assert np.abs(obs["state"][3:6]).max() < 0.02 and obs["state"][6] > 0.95
    assert obs["image"].std() > 10  # a real picture, not a blank
    assert set(info["success"]) >= {"success", "partial", "moved_correct"}


def test_actions_are_clipped_on_the_target(env):
    pos0, rpy0 = env.target_pose
    env.step([1.0, -1.0, 0.01, 0.0, 0.0, 3.0, 5.0])
    pos1, rpy1 = env.target_pose
    assert np.allclose(pos1 - pos0, [0.05, -0.05, 0.01], atol=1e-9)
    assert rpy1[2] - rpy0[2] == pytest.approx(0.25, abs=1e-9)
    for _ in range(4):  # the measured tool follows the target
        env.step([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    state = env.state()
    assert np.linalg.norm(state[:3] - pos1) < 0.005 and abs(state[5] - rpy1[2]) < 0.02


def test_gripper_closes_and_state_reports_it(env):
    env.step(np.zeros(7))
    env.step(np.zeros(7))
    assert env.state()[6] < 0.05 and env.finger_gap() == pytest.approx(0.030, abs=0.002)
    env.step(HOLD_OPEN)
    env.step(HOLD_OPEN)
    assert env.state()[6] > 0.95


@pytest.mark.parametrize(
    "bad,match",
    [
        (np.zeros(6), "shape"),
        (np.zeros((1, 7)), "shape"),
        ([0, 0, np.nan, 0, 0, 0, 1], "non-finite"),
        ([0, 0, 0, np.inf, 0, 0, 1], "non-finite"),
        ("forward", "numeric|shape"),
    ],
)
def test_bad_actions_raise_and_leave_the_env_unchanged(env, bad, match):
    env.step(HOLD_OPEN)
    qpos, qvel, ctrl = env.data.qpos.copy(), env.data.qvel.copy(), env.data.ctrl.copy()
    target, steps, t = env.target_pose, env.steps, env.data.time
    with pytest.raises(ValueError, match=match):
        env.step(bad)
    assert np.array_equal(env.data.qpos, qpos) and np.array_equal(env.data.qvel, qvel)
    assert np.array_equal(env.data.ctrl, ctrl) and env.data.time == t and env.steps == steps
    assert np.array_equal(env.target_pose[0], target[0])


def test_same_seed_same_images_and_states():
    task, layout = sample_task("put", np.random.default_rng(3))
    runs = []
    for _ in range(2):
        e = SteerEnv(task, image_size=64)
        obs, _ = e.reset(seed=11)
        acts = np.random.default_rng(5).uniform(-1, 1, size=(4, 7)) * [
            0.03,
            0.03,
            0.03,
            0.1,
            0.1,
            0.1,
            1,
        ]
        frames = [obs["image"]] + [e.step(a)[0]["image"] for a in acts]
        runs.append((np.stack(frames), e.state(), e.data.qpos.copy()))
        e.close()
    assert np.array_equal(runs[0][0], runs[1][0])
    assert np.array_equal(runs[0][1], runs[1][1]) and np.array_equal(runs[0][2], runs[1][2])
    other = SteerEnv(task, image_size=64)
    obs, _ = other.reset(seed=12)
    assert not np.array_equal(obs["image"], runs[0][0][0])  # another seed, another layout
    other.close()


VARIANTS = [(f, s) for s, fams in SPLIT_FAMILIES.items() for f in fams]


@pytest.mark.parametrize("family,split", VARIANTS)
def test_every_scene_variant_runs_1s_of_random_control_without_warnings(family, split):
    rng = np.random.default_rng(VARIANTS.index((family, split)))
    task, layout = sample_task(family, rng, split)
    e = SteerEnv(task, render=False)
    e.reset(seed=0, options={"layout": layout})
    for _ in range(5):  # 5 control steps = 1 s of physics
        a = rng.uniform(-1, 1, 7) * [0.05, 0.05, 0.05, 0.25, 0.25, 0.25, 1]
        a[6] = rng.random()
        _, _, terminated, _, info = e.step(a)
        assert not terminated and not info["unstable"]
    assert all(w.number == 0 for w in e.data.warning), [
        mujoco.mjtWarning(i).name for i, w in enumerate(e.data.warning) if w.number
    ]
    e.close()


def test_object_through_the_table_is_flagged_unstable(env):
    env.place("spoon", [0.3, 0.1, -0.3])
    _, _, terminated, truncated, info = env.step(HOLD_OPEN)
    assert info["unstable"] and terminated and not truncated


def test_truncates_at_max_steps():
    e = SteerEnv(make_task("reach", ["carrot"]), render=False, max_steps=3)
    e.reset(seed=0)
    flags = [e.step(HOLD_OPEN)[3] for _ in range(3)]
    assert flags == [False, False, True]
    e.close()


def test_privileged_matches_the_episode_schema(env):
    priv = env.privileged()
    n = len(priv["object_names"])
    assert priv["object_names"] == ["carrot", "spoon", "plate"]
    for key in (
        "object_pos",
        "object_quat",
        "object_pixels",
        "object_visible",
        "object_boxes",
        "gripper_pixel",
        "grasped",
    ):
        kind, shape = ARRAY_FIELDS[key]
        arr = priv[key]
        assert arr.dtype == np.dtype(kind), key
        want = tuple(n if s == "N" else s for s in shape[1:])
        assert arr.shape == want, key
    assert priv["object_visible"].all()
    assert ((priv["object_pixels"] >= 0) & (priv["object_pixels"] <= 255)).all()
    assert not priv["grasped"].any() and 0.03 <= priv["finger_gap"] <= 0.075
    assert priv["tool_pos"].shape == (3,)
