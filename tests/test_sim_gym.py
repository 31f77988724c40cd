"""SteerEnv as a registered gymnasium env: made with defaults and kwargs, checked by gymnasium."""

import importlib
import os
import subprocess
import sys
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import steerlab.sim
from steerlab.sim import ENV_ID, SteerEnv, make_task


def test_make_gives_a_default_task_that_passes_check_env():
    env = gymnasium.make(ENV_ID, image_size=32)
    try:
        task = env.unwrapped.task
        assert (task.family, task.split) == ("put", "in_distribution")
        assert env.spec.id == ENV_ID
        check_env(env.unwrapped)  # raises on any breach of the gymnasium API
    finally:
        env.close()


def test_kwargs_choose_the_family_split_seed_image_size_and_render_mode():
    env = gymnasium.make(
        ENV_ID, family="put", split="motion", task_seed=3, image_size=48, render_mode="rgb_array"
    )
    try:
        assert env.unwrapped.task.split == "motion" and env.unwrapped.task.raised
        obs, _ = env.reset(seed=1)
        assert obs["image"].shape == (48, 48, 3)
        np.testing.assert_array_equal(env.render(), obs["image"])
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    finally:
        env.close()
    same = [SteerEnv(task_seed=s, render=False).task.instruction for s in (7, 7, 8, 9, 10)]
    assert same[0] == same[1] and len(set(same[1:])) > 1


def test_steer_env_without_a_task_samples_one():
    env = SteerEnv(render=False)
    assert env.task == SteerEnv(family="put", task_seed=0, render=False).task
    obs, info = env.reset(seed=0)
    assert obs["state"].shape == (7,) and "success" in info


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"family": "juggle"}, "unknown family 'juggle'"),
        ({"family": "stack", "split": "motion"}, "split 'motion' is not defined for family"),
        ({"task": make_task("reach", ["carrot"]), "family": "put"}, "cannot go with one"),
    ],
)
def test_bad_kwargs_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gymnasium.make(ENV_ID, render=False, **kwargs)


def test_only_rgb_array_rendering():
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array', got 'ansi'"):
        SteerEnv(render=False, render_mode="ansi")


def test_registering_again_is_a_no_op():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when an id is overridden
        importlib.reload(steerlab.sim)
    assert sum(k == ENV_ID for k in gymnasium.registry) == 1


def test_a_fresh_interpreter_makes_it_by_module_prefix():
    code = (
        "import gymnasium\n"
        f"env = gymnasium.make('steerlab.sim:{ENV_ID}', render=False)\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(env.unwrapped.task.instruction)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip()
