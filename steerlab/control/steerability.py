"""Steerability checks in closed loop: from one start state, do different commands give the commanded motion?

* `motion_agreement`: "move left", "move up", ... for a few steps from the same start;
  a run agrees when the tool's net displacement lies within 60° of the commanded axis
  (cosine >= 0.5) and covers at least ``min_move`` along it.
* `point_reaching`: "reach for the object at [x, y]", naming only the point (the word
  "object", never the object's name) of one scene object; a run succeeds when the tool
  ends within ``tolerance`` (2 cm) of that object horizontally.

Task success under the task command is `steerlab.control.run_suite` with the ``"task"``
high level. Rollouts go through `steerlab.control.run_hierarchical` with a
`steerlab.control.FixedCommand`, so the grammar gate and the loop are the ones every
experiment uses. Each check returns the tool paths (``(T + 1, 3)`` m, base frame) for
plotting; the same seeds give the same start states.
"""

from __future__ import annotations

import numpy as np

from steerlab import sim
from steerlab.commands.grammar import AXES
from steerlab.control.loop import FixedCommand, run_hierarchical
from steerlab.stats import mean_sem


def _run(env, policy, command: str, steps: int, seed: int, layout) -> np.ndarray:
    rollout = run_hierarchical(
        env, policy, FixedCommand(command), seed=seed, layout=layout, max_steps=steps
    )
    return rollout.path[:, :3]


def motion_agreement(
    policy,
    seeds,
    family: str = "reach",
    directions=tuple(AXES),
    steps: int = 5,
    min_move: float = 0.01,
) -> dict:
    """Share of (start state, direction) runs whose net tool motion follows "move <direction>".

    Returns ``agreement`` and its standard error, per-run ``rows`` and ``paths[(seed, direction)]``.
    """

    rows, paths = [], {}
    for seed in seeds:
        task, layout = sim.sample_task(family, np.random.default_rng(seed))
        env = sim.SteerEnv(task)
        try:
            for d in directions:
                path = _run(env, policy, f"move {d}", steps, seed, layout)
                disp = path[-1] - path[0]
                along = float(disp @ np.asarray(AXES[d], dtype=float))
                cosine = along / max(float(np.linalg.norm(disp)), 1e-9)
                rows.append(
                    {
                        "seed": seed,
                        "direction": d,
                        "along_m": along,
                        "cosine": cosine,
                        "agrees": bool(along >= min_move and cosine >= 0.5),
                    }
                )
                paths[(seed, d)] = path
        finally:
            env.close()
    rate, se = mean_sem([r["agrees"] for r in rows])
    return {"agreement": rate, "agreement_se": se, "rows": rows, "paths": paths}


def point_reaching(
    policy, seeds, family: str = "put", steps: int = 15, tolerance: float = 0.02
) -> dict:
    """Share of runs that end within ``tolerance`` m (xy) of the object at the commanded pixel.

    The object is drawn (per seed) among the task's visible objects. Returns ``reached``
    and its standard error, per-run ``rows`` and ``paths[seed]``.
    """

    rows, paths = [], {}
    for seed in seeds:
        rng = np.random.default_rng(seed)
        task, layout = sim.sample_task(family, rng)
        env = sim.SteerEnv(task)
        try:
            env.reset(seed=seed, options={"layout": layout})
            priv = env.privileged()
            names = priv["object_names"]
            movable = [
                i for i, n in enumerate(names) if n in task.objects and priv["object_visible"][i]
            ]
            if not movable:
                continue
            i = int(rng.choice(movable))
            x, y = (int(v) for v in priv["object_pixels"][i])
            path = _run(env, policy, f"reach for the object at [{x}, {y}]", steps, seed, layout)
            miss = float(np.linalg.norm(path[-1, :2] - env.privileged()["object_pos"][i][:2]))
            rows.append(
                {
                    "seed": seed,
                    "object": names[i],
                    "pixel": [x, y],
                    "miss_m": miss,
                    "reached": miss <= tolerance,
                }
            )
            paths[seed] = path
        finally:
            env.close()
    rate, se = mean_sem([r["reached"] for r in rows])
    return {"reached": rate, "reached_se": se, "rows": rows, "paths": paths}
