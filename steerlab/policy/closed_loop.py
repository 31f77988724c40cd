"""Closed-loop checks of a policy in `SteerEnv`: task success, motion agreement, point reaching.

* `task_success`: seeded episodes of a task family, one fixed command (the task
  instruction by default), SimplerEnv-style success read at the final step, mean ± SE.
* `motion_agreement`: from one start state, "move left", "move up", ... for a few steps;
  a rollout agrees when the tool's net displacement points within 60° of the commanded
  axis (cosine >= 0.5) and covers at least ``min_move`` along it.
* `point_reaching`: "reach for the object at [x, y]" naming only the point (the word
  "object", not the object's name) of one scene object; success when the tool ends
  within ``tolerance`` (2 cm) of that object horizontally.

Every check takes seeds, so the same seeds give the same episodes. Rollouts record the
tool path (base frame) and its pixel track for plotting.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .inference import Policy

AXES = {"forward": (1, 0, 0), "backward": (-1, 0, 0), "left": (0, 1, 0), "right": (0, -1, 0),
        "up": (0, 0, 1), "down": (0, 0, -1)}


@dataclass
class Rollout:
    """One closed-loop run: ``tool_path (T+1, 3)`` m, ``gripper_pixels (T+1, 2)``, ``actions (T, 7)``."""

    command: str
    tool_path: np.ndarray
    gripper_pixels: np.ndarray
    actions: np.ndarray
    success: dict
    images: list[np.ndarray] = field(default_factory=list)


def _sim():
    from .. import sim  # imported lazily: the policy package does not need MuJoCo to train

    return sim


def rollout(policy: Policy, env, command: str, steps: int | None = None, seed: int = 0, layout=None,
            record_images: bool = False) -> Rollout:
    """Reset ``env`` (``seed``, optional ``layout``) and act with one fixed command for ``steps``."""
    obs, info = env.reset(seed=seed, options={"layout": layout} if layout is not None else None)
    policy.reset()
    steps = env.max_steps if steps is None else steps
    path, pixels, actions, images = [env.tool_pose()[0]], [env.privileged()["gripper_pixel"]], [], []
    if record_images:
        images.append(obs["image"])
    for _ in range(steps):
        action = policy.act(obs["image"], command, obs["state"] if policy.uses_state else None)
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(action)
        path.append(env.tool_pose()[0])
        pixels.append(env.privileged()["gripper_pixel"])
        if record_images:
            images.append(obs["image"])
        if terminated or truncated:
            break
    return Rollout(command, np.array(path), np.array(pixels), np.array(actions).reshape(-1, 7), info["success"], images)


def _mean_se(values) -> tuple[float, float]:
    v = np.asarray(values, dtype=float)
    se = float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else float("nan")
    return float(v.mean()), se


def task_success(policy: Policy, family: str, episodes: int = 24, seed: int = 0, split: str = "in_distribution",
                 command: str | None = None) -> dict:
    """Success and partial success (mean, standard error) over ``episodes`` seeded tasks of ``family``."""
    sim = _sim()
    results = []
    for k in range(episodes):
        task, layout = sim.sample_task(family, np.random.default_rng([seed, k]), split=split)
        env = sim.SteerEnv(task, image_size=128)
        try:
            run = rollout(policy, env, command or task.instruction, seed=seed * 100_003 + k, layout=layout)
        finally:
            env.close()
        results.append({"instruction": task.instruction, "command": run.command, **run.success})
    success, success_se = _mean_se([r["success"] for r in results])
    partial, partial_se = _mean_se([r["partial"] for r in results])
    return {"family": family, "split": split, "episodes": episodes, "success": success, "success_se": success_se,
            "partial": partial, "partial_se": partial_se, "results": results}


def motion_agreement(policy: Policy, seeds, family: str = "reach", directions=tuple(AXES), steps: int = 5,
                     min_move: float = 0.01) -> dict:
    """Share of (start state, direction) rollouts whose net tool motion follows "move <direction>"."""
    sim = _sim()
    rows, paths = [], {}
    for seed in seeds:
        task, layout = sim.sample_task(family, np.random.default_rng(seed))
        env = sim.SteerEnv(task, image_size=128)
        try:
            for d in directions:
                run = rollout(policy, env, f"move {d}", steps=steps, seed=seed, layout=layout)
                disp = run.tool_path[-1] - run.tool_path[0]
                along = float(disp @ np.asarray(AXES[d], dtype=float))
                cosine = along / max(float(np.linalg.norm(disp)), 1e-9)
                rows.append({"seed": seed, "direction": d, "along_m": along, "cosine": cosine,
                             "agrees": bool(along >= min_move and cosine >= 0.5)})
                paths[(seed, d)] = run.tool_path
        finally:
            env.close()
    rate, se = _mean_se([r["agrees"] for r in rows])
    return {"agreement": rate, "agreement_se": se, "rows": rows, "paths": paths}


def point_reaching(policy: Policy, seeds, family: str = "put", steps: int = 15, tolerance: float = 0.02) -> dict:
    """Share of rollouts that end within ``tolerance`` m (xy) of the object at the commanded pixel."""
    sim = _sim()
    rows, paths = [], {}
    for seed in seeds:
        rng = np.random.default_rng(seed)
        task, layout = sim.sample_task(family, rng)
        env = sim.SteerEnv(task, image_size=128)
        try:
            env.reset(seed=seed, options={"layout": layout})
            priv = env.privileged()
            movable = [i for i, n in enumerate(priv["object_names"]) if n in task.objects and priv["object_visible"][i]]
            if not movable:
                continue
            i = int(rng.choice(movable))
            x, y = (int(v) for v in priv["object_pixels"][i])
            run = rollout(policy, env, f"reach for the object at [{x}, {y}]", steps=steps, seed=seed, layout=layout)
            goal = env.privileged()["object_pos"][i]
            miss = float(np.linalg.norm(run.tool_path[-1, :2] - goal[:2]))
            rows.append({"seed": seed, "object": priv["object_names"][i], "pixel": [x, y], "miss_m": miss,
                         "reached": miss <= tolerance})
            paths[seed] = run.tool_path
        finally:
            env.close()
    rate, se = _mean_se([r["reached"] for r in rows])
    return {"reached": rate, "reached_se": se, "rows": rows, "paths": paths}
