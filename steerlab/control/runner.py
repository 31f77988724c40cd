"""The parallel, resumable episode runner every experiment shares.

A *controller* is a JSON-able dict naming the low-level checkpoint and the high level (see
`steerlab.control.make_high_level`). `run_suite` runs a suite's episodes in spawned worker
processes (or, with ``backend="ray"``, as Ray tasks on a local instance or a cluster),
appends each finished episode to a JSONL file at once (an interrupted run keeps what it
finished and resumes where it stopped), then summarises mean ± standard error per split.
Other suites (`steerlab.incontext.rubrics`) reuse it with their own episode function and
summary.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import asdict, astuple, fields
from pathlib import Path

import numpy as np

from steerlab import runtime
from steerlab.control.high_levels import make_high_level
from steerlab.control.loop import run_hierarchical
from steerlab.control.suites import EpisodeSpec
from steerlab.conventions import GRIPPER_CLOSED, GRIPPER_OPEN
from steerlab.io import code_version, file_digest
from steerlab.sim.tasks import REACH_DIST, evaluate, is_near, is_over, target_instance
from steerlab.stats import mean_sem

BACKENDS = ("process", "ray")
#: where a failed episode went wrong: the first milestone of the task's first object it never
#: reached (reach: the tool within REACH_DIST of it; grasp: both fingers on it while the policy
#: commands the hand closed, so open fingers resting on it do not count; lift: `LIFT` above its
#: start; carry: over its destination, beside it for move_near, while lifted; place: the task
#: done), "release" when it was done at some step and undone by the end, or "gave up": the
#: steering oracle had something to say and no words for it in its styles
#: (`steerlab.control.Oracle.gave_up`)
FAILURE_PHASES = ("reach", "grasp", "lift", "carry", "place", "release", "gave up")
LIFT = 0.03  # m above its start: the object is lifted (as the oracle reads it)
SET_DOWN = 0.015  # m above its start: a move_near object is set down


_POLICIES: dict = {}


def cached_policy(
    path: str,
    temperature: float | None = None,
    arm: str | None = None,
    ground_points: bool | None = None,
):
    """One loaded policy per worker process, checkpoint, sampling temperature, arm decoding and
    point grounding (None: the defaults, `steerlab.policy.TEMPERATURE`, `ARM_DECODING` and
    `GROUND_POINTS`). Its torch threads are the caller's (`run_jobs` sets them)."""
    key = (path, temperature, arm, ground_points)
    if key not in _POLICIES:
        from steerlab.policy import ARM_DECODING, GROUND_POINTS, TEMPERATURE, load_policy

        _POLICIES[key] = load_policy(
            path,
            temperature=TEMPERATURE if temperature is None else temperature,
            arm=ARM_DECODING if arm is None else arm,
            ground_points=GROUND_POINTS if ground_points is None else ground_points,
        )
    return _POLICIES[key]


def controller_policy(controller: dict):
    """`cached_policy` for a controller dict's ``"policy"``, ``"temperature"``, ``"arm"`` and
    ``"ground_points"``."""
    return cached_policy(
        str(controller["policy"]),
        controller.get("temperature"),
        controller.get("arm"),
        controller.get("ground_points"),
    )


def styles_of(queries) -> dict[str, int]:
    """``{style: count}`` of the valid commands among a rollout's `steerlab.control.Query` list."""
    from steerlab.commands import parse, style_of

    return dict(Counter(style_of(parse(q.text)) for q in queries if q.text is not None and q.valid))


def run_episode(spec: EpisodeSpec, controller: dict) -> dict:
    """Run one evaluation episode; returns its JSON-able result row (timeline included)."""
    from steerlab.sim import SteerEnv, sample_task

    t0 = time.perf_counter()
    rng = np.random.default_rng(spec.seed)
    task, layout = sample_task(spec.family, rng, split=spec.split)
    env = SteerEnv(task)
    try:
        high = make_high_level(controller.get("high_level", "task"), seed=spec.seed)
        policy = controller_policy(controller)
        # the gate is the policy's own encoder: the grammar, then the tokenizer's length limit
        watched = _Progress(policy, env)
        rollout = run_hierarchical(
            env,
            watched,
            high,
            seed=spec.seed,
            layout=layout,
            parse=policy.encode_command,
            query_every=int(controller.get("query_every", 10)),
        )
        failure = None
        if not rollout.success["success"]:
            failure = "gave up" if getattr(high, "gave_up", False) else watched.failure_phase()
    finally:
        env.close()
    return {
        **asdict(spec),
        "controller": controller_key(controller),
        "instruction": task.instruction,
        "success": bool(rollout.success["success"]),
        "failure_phase": failure,
        "partial": bool(rollout.success["partial"]),
        "moved_correct": bool(rollout.success.get("moved_correct", False)),
        "steps": rollout.steps,
        "refused": rollout.refused,
        "unstable": rollout.unstable,
        "styles": styles_of(rollout.queries),
        "high_level_stats": dict(getattr(high, "stats", {})),  # e.g. the reasoner's fallbacks
        "timeline": rollout.timeline(),
        "seconds": round(time.perf_counter() - t0, 2),
    }


class _Progress:
    """``policy``, watched: before every step it notes the milestones of `FAILURE_PHASES` the
    episode has reached, read from ``env.world_state()`` (cheap: no rendering)."""

    def __init__(self, policy, env):
        self.policy, self.env = policy, env

    def reset(self, seed=None) -> None:
        task = self.env.task
        self.obj, self.target = task.objects[0], target_instance(task)
        world = self.env.world_state()
        self.rest = float(world.bottom[world.index(self.obj)])
        self.reached: set[str] = set()
        self.closing = False  # the policy's latest action closes the hand
        if hasattr(self.policy, "reset"):
            self.policy.reset(seed=seed)

    def act(self, image, command, state=None):
        self.see()
        action = self.policy.act(image, command, state)
        self.closing = bool(action[6] < (GRIPPER_OPEN + GRIPPER_CLOSED) / 2)
        return action

    def see(self) -> None:
        task, world = self.env.task, self.env.world_state()
        i = world.index(self.obj)
        lifted = world.bottom[i] >= self.rest + LIFT
        near = task.family == "move_near"
        over = self.target is not None and (
            is_near(world, self.obj, self.target, task.side)
            if near
            else is_over(world, self.obj, self.target)
        )
        done = evaluate(task, world)["success"] and (
            not near or world.bottom[i] < self.rest + SET_DOWN
        )
        for phase, hit in (
            ("reach", np.linalg.norm(world.tool_pos - world.pos[i]) <= REACH_DIST),
            ("grasp", self.closing and self.env.privileged()["grasped"][i]),
            ("lift", lifted),
            ("carry", over and lifted),
            ("place", done),
        ):
            if hit:
                self.reached.add(phase)

    def failure_phase(self) -> str:
        """The first milestone never reached, the episode's last step included ("reach" for the
        reach family; "release" if every one was)."""
        self.see()
        if self.env.task.family == "reach":
            return "reach"
        return next((p for p in FAILURE_PHASES[:5] if p not in self.reached), "release")


def _run_job(job):
    episode_fn, spec, controller = job
    return (episode_fn or run_episode)(spec, controller)  # looked up late: tests patch run_episode


def controller_key(controller: dict) -> str:
    """A stable name for a controller, used to resume and to group results."""
    return json.dumps(controller, sort_keys=True)


def pin_checkpoint(controller: dict) -> dict:
    """``controller`` with ``"checkpoint"``, the policy file's digest, ``"arm"`` and
    ``"ground_points"``, its arm decoding and point grounding (the defaults unless given), and
    ``"code_version"`` (`steerlab.io.code_version`), so results of a retrained checkpoint at the
    same path, of another decoding or of older code are never mixed with these (a row's
    controller key names them all)."""
    from steerlab.policy import ARM_DECODING, GROUND_POINTS

    path = controller.get("policy")
    if not path:
        raise FileNotFoundError("the controller names no policy checkpoint")
    # a missing, corrupt or foreign file fails here, before any results file is opened
    controller_policy(controller)
    return {
        "arm": ARM_DECODING,
        "ground_points": GROUND_POINTS,
        **controller,
        "checkpoint": file_digest(path),
        "code_version": code_version(),
    }


def read_results(path: str | os.PathLike) -> list[dict]:
    """Rows of a results JSONL file; a torn last line (a crash mid-append) is ignored."""
    rows = []
    for line in Path(path).read_text().splitlines() if Path(path).exists() else []:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def _key(spec, controller: dict) -> tuple:
    return (controller_key(controller), type(spec).__name__, *astuple(spec))


def _row_key(row: dict, spec_type) -> tuple:
    """`_key` of a result row, read as an episode of the spec dataclass ``spec_type`` (whose
    fields the row repeats)."""
    return (
        row.get("controller"),
        spec_type.__name__,
        *(row.get(f.name) for f in fields(spec_type)),
    )


def run_jobs(
    jobs: list[tuple],
    results: str | os.PathLike,
    workers: int = 2,
    backend: str = "process",
    ray_address: str | None = None,
    progress: bool = True,
    episode_fn: Callable | None = None,
) -> int:
    """Run every ``(spec, controller)`` not yet in ``results`` (JSONL), appending rows as they end.

    backend: ``"process"`` (spawned worker processes; ``workers=1`` runs in this process)
    or ``"ray"`` (Ray tasks, one CPU each, on a local instance with ``workers`` CPUs or on
    the cluster at ``ray_address``; needs ``pip install 'steerlab[ray]'``).
    episode_fn: ``(spec, controller) -> row`` (default `run_episode`), a top-level function
    so that spawned workers can import it; a row holds the spec's fields and ``"controller"``
    (`controller_key`), which name the episode when resuming. Returns the number run now.
    Each process's torch threads: `steerlab.runtime.threads` for that many processes side by
    side (this process's count comes back afterwards).
    """
    from tqdm.auto import tqdm

    if backend not in BACKENDS:
        raise ValueError(f"run_jobs: backend must be one of {BACKENDS}, got {backend!r}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"run_jobs: workers must be a positive int, got {workers!r}")
    results = Path(results)
    results.parent.mkdir(parents=True, exist_ok=True)
    done = {_row_key(r, t) for r in read_results(results) for t in {type(s) for s, _ in jobs}}
    todo = list(
        {_key(s, c): (episode_fn, s, c) for s, c in jobs if _key(s, c) not in done}.values()
    )  # each once
    with (
        tqdm(total=len(todo), desc="evaluating", unit="ep", disable=not progress) as bar,
        open(results, "a") as sink,
    ):
        if sink.tell() and results.read_bytes()[-1:] != b"\n":
            sink.write("\n")  # end a line torn by a crash, so the next row starts clean

        def keep(row):
            sink.write(json.dumps(row) + "\n")
            sink.flush()
            bar.update()

        if backend == "ray":
            _run_ray(todo, keep, workers, ray_address)
        elif workers == 1 or len(todo) <= 1:
            with runtime.using_threads(runtime.threads()) if todo else nullcontext():
                for job in todo:
                    keep(_run_job(job))
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            with ProcessPoolExecutor(
                max_workers=workers,
                mp_context=mp.get_context("spawn"),
                initializer=runtime.use_threads,
                initargs=(runtime.threads(workers=min(workers, len(todo))),),
            ) as pool:
                futures = [pool.submit(_run_job, job) for job in todo]
                try:
                    for future in as_completed(futures):
                        keep(future.result())
                finally:  # interrupted: drop what has not started, keep what finished
                    pool.shutdown(cancel_futures=True)
    return len(todo)


def _run_ray(todo, keep, workers: int, address: str | None) -> None:
    """Fan ``todo`` out as Ray tasks; rows are kept in the order they finish."""
    try:
        import ray
    except ImportError:
        raise ImportError("backend='ray' needs Ray: pip install 'steerlab[ray]'") from None
    started = not ray.is_initialized()
    if started:
        kwargs = (
            {"address": address} if address else {"num_cpus": workers, "include_dashboard": False}
        )
        ray.init(
            log_to_driver=False,
            runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}},
            **kwargs,
        )
    try:
        task = ray.remote(num_cpus=1)(_run_job)
        pending = [task.remote(job) for job in todo]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            keep(ray.get(ready[0]))
    finally:
        if started:
            ray.shutdown()


def run_suite(
    specs: list,
    controller: dict,
    results: str | os.PathLike,
    workers: int = 2,
    progress: bool = True,
    backend: str = "process",
    ray_address: str | None = None,
    episode_fn: Callable | None = None,
    summary_fn: Callable[[list[dict]], dict] | None = None,
) -> dict:
    """Run ``specs`` under one controller (see `run_jobs`); returns ``summary_fn`` (default
    `summarize`) of its rows for ``specs``, with the code version, the controller and the
    wall time of this call."""
    controller = pin_checkpoint(controller)
    t0 = time.perf_counter()
    run_jobs(
        [(s, controller) for s in specs],
        results,
        workers,
        backend,
        ray_address,
        progress,
        episode_fn,
    )
    summary = (summary_fn or summarize)(select(read_results(results), specs, controller))
    summary.update(
        seconds=round(time.perf_counter() - t0, 1),
        code_version=code_version(),
        controller=controller,
    )
    return summary


def select(rows: list[dict], specs: list, controller: dict) -> list[dict]:
    """The rows of ``controller`` for ``specs``, one per episode (the first if repeated), in
    ``specs`` order."""
    found: dict = {}
    for r in rows:
        for t in {type(s) for s in specs}:
            found.setdefault(_row_key(r, t), r)
    return [found[k] for k in dict.fromkeys(_key(s, controller) for s in specs) if k in found]


def failure_counts(rows: list[dict]) -> dict[str, dict[str, int]]:
    """``{split: {phase: failed episodes}}``: where the failed rows went wrong (`FAILURE_PHASES`
    order, phases with none left out; ``"unknown"`` for a failed row without a phase)."""
    out: dict[str, dict[str, int]] = {}
    for split in sorted({r["split"] for r in rows}):
        seen = Counter(
            r.get("failure_phase") or "unknown"
            for r in rows
            if r["split"] == split and not r["success"]
        )
        out[split] = {p: seen[p] for p in (*FAILURE_PHASES, "unknown") if seen[p]}
    return out


def summarize(rows: list[dict]) -> dict:
    """Success and partial success, mean ± s.e., per split (and per family in it) and overall."""
    out = {"episodes": len(rows), "splits": {}}
    for split in sorted({r["split"] for r in rows}):
        sel = [r for r in rows if r["split"] == split]
        out["splits"][split] = {
            "episodes": len(sel),
            "success": mean_sem([r["success"] for r in sel]),
            "partial": mean_sem([r["partial"] for r in sel]),
            "seeds": sorted({r["seed"] for r in sel}),
            "families": {
                f: {
                    "episodes": sum(r["family"] == f for r in sel),
                    "success": mean_sem([r["success"] for r in sel if r["family"] == f]),
                }
                for f in sorted({r["family"] for r in sel})
            },
        }
    out["success"] = mean_sem([r["success"] for r in rows])
    out["partial"] = mean_sem([r["partial"] for r in rows])
    out["styles"] = dict(
        sorted(sum((Counter(r.get("styles", {})) for r in rows), Counter()).items())
    )
    return out
