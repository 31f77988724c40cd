"""Env speed: control steps/s with one render against the raw MuJoCo ceiling on the same scene.

The ceiling is what MuJoCo alone costs per control step: 100 ``mj_step`` plus one render
of the policy camera, driven by the very joint targets the env produced, so both loops
simulate the same motion and contacts. The two are timed in alternating chunks so a
busy machine slows both alike.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from steerlab.expert import ScriptedExpert
from steerlab.sim.env import SUBSTEPS, SteerEnv
from steerlab.sim.tasks import sample_task


def _demo_actions(seed: int) -> tuple:
    """A task, its layout, and one expert episode's actions (recorded without rendering)."""

    rng = np.random.default_rng(seed)
    task, layout = sample_task("put", rng)
    env = SteerEnv(task, render=False)
    env.reset(seed=seed, options={"layout": layout})
    expert = ScriptedExpert(rng)
    expert.reset(env)
    actions = []
    for _ in range(env.max_steps):
        actions.append(expert.act(env))
        env.step(actions[-1])
        if expert.done:
            break
    env.close()
    return task, layout, actions


def bench_env(seconds: float = 10.0, image_size: int = 128, seed: int = 0) -> dict:
    """Measure for about ``seconds`` in all; returns {env_steps_per_s, ceiling_steps_per_s, ratio,
    ...}."""
    task, layout, actions = _demo_actions(seed)
    env = SteerEnv(task, image_size=image_size)
    raw_data = mujoco.MjData(env.model)
    raw_render = mujoco.Renderer(env.model, image_size, image_size)
    totals = {"env": [0, 0.0], "ceiling": [0, 0.0]}
    ctrls: list[np.ndarray] = []
    deadline = time.perf_counter() + seconds
    try:
        while time.perf_counter() < deadline:
            # env chunk: one episode of expert actions, recording the joint targets it sends
            env.reset(seed=seed, options={"layout": layout})
            raw_data.qpos[:], raw_data.qvel[:] = env.data.qpos, env.data.qvel
            ctrls.clear()
            t0 = time.perf_counter()
            for a in actions:
                env.step(a)
                ctrls.append(env.data.ctrl.copy())
            totals["env"][0] += len(actions)
            totals["env"][1] += time.perf_counter() - t0
            # ceiling chunk: the same joint targets through bare mj_step + render
            t0 = time.perf_counter()
            for c in ctrls:
                raw_data.ctrl[:] = c
                mujoco.mj_step(env.model, raw_data, nstep=SUBSTEPS)
                raw_render.update_scene(raw_data, camera="policy_cam")
                raw_render.render()
            totals["ceiling"][0] += len(ctrls)
            totals["ceiling"][1] += time.perf_counter() - t0
    finally:
        raw_render.close()
        env.close()
    env_rate = totals["env"][0] / totals["env"][1]
    ceiling_rate = totals["ceiling"][0] / totals["ceiling"][1]
    return {
        "env_steps_per_s": round(env_rate, 1),
        "ceiling_steps_per_s": round(ceiling_rate, 1),
        "ratio": round(env_rate / ceiling_rate, 3),
        "image_size": image_size,
        "steps_measured": totals["env"][0],
    }
