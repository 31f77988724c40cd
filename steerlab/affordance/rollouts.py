"""Affordance data from rollouts: from seeded states, say the current subtask in each style and see
if it gets done.

A `StateSpec` names a seeded episode of an evaluation split and a subtask skill. The
scripted expert runs from the reset until the oracle's subtask tracker (`Oracle.phase`)
first reports that skill; those actions are kept and replayed, so every style starts
from the very same state. A spec may ask for a warm-up: the steerable policy first
follows a command of another style for ``warm_steps``, which gives the situation a
history (stalled or not, the last style). Then, for each style, the oracle restricted to
that style says the current subtask once, the policy follows it for up to ``steps``
control steps, and the trial succeeds if the subtask tracker moves past the subtask
(a later skill or a later subgoal) within them. The fixed rules' choice there
(`Oracle("any")`) is recorded beside. `collect_affordances` runs states with
`steerlab.control.run_jobs` (spawned worker processes or Ray) and appends one JSON line
per state, all its trials in it, as it finishes; an interrupted run resumes where it
stopped; `read_affordances` checks every line.

Taught in notebook 07_learning_which_abstraction.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from steerlab.affordance.chooser import ARMS, StyleChooser
from steerlab.affordance.situation import Situation, observe
from steerlab.control.runner import controller_key, controller_policy, run_jobs, select
from steerlab.io import code_version, file_digest

FORMAT_VERSION = 1
#: first episode seed of the states: far from training (0..), evaluation (10_000..), rubrics
#: (20_000..)
STATE_SEED = 30_000
#: skills a state may start in, per task family (the retreat after success is left out)
FAMILY_SKILLS = {"reach": ("reach",)}
SKILLS = ("reach", "grasp", "lift", "move", "place", "release")
#: field -> type of a state row, and of each of its trials
ROW_FIELDS = {
    "format_version": int,
    "state": str,
    "family": str,
    "split": str,
    "seed": int,
    "skill": str,
    "warm": (str, type(None)),
    "controller": str,
    "trials": list,
}
TRIAL_FIELDS = {
    "style": str,
    "command": (str, type(None)),
    "rule_style": (str, type(None)),
    "situation": dict,
    "success": bool,
    "refused": bool,
    "steps": int,
    "prefix": int,
    "progress": list,
}


class AffordanceDataError(ValueError):
    """An affordance data file is malformed; the message names the file, the line and the field."""


@dataclass(frozen=True)
class StateSpec:
    """A seeded start state: episode ``seed`` of ``family`` on ``split``, at the start of ``skill``,
    after a warm-up command of style ``warm`` (None: no warm-up)."""

    family: str
    split: str
    seed: int
    skill: str
    warm: str | None = None

    @property
    def name(self) -> str:
        return f"{self.family}/{self.split}/{self.seed}/{self.skill}/{self.warm or '-'}"


def make_states(
    n: int, seed: int = STATE_SEED, splits=None, warm_fraction: float = 0.3, arms=ARMS
) -> list[StateSpec]:
    """``n`` seeded specs cycling over the (split, family) pairs of
    `steerlab.control.SUITE_FAMILIES`; episode seeds ``seed + i``, skills in turn,
    a warm-up of a random arm on a ``warm_fraction`` of them."""
    from steerlab.control.suites import SPLIT_NAMES, SUITE_FAMILIES

    if not isinstance(n, int) or n < 1:
        raise ValueError(f"make_states: n must be a positive int, got {n!r}")
    if not 0.0 <= warm_fraction <= 1.0:
        raise ValueError(f"make_states: warm_fraction must be in 0..1, got {warm_fraction}")
    splits = (splits,) if isinstance(splits, str) else tuple(splits or SPLIT_NAMES)
    unknown = [s for s in splits if s not in SUITE_FAMILIES]
    if unknown:
        raise ValueError(f"make_states: unknown splits {unknown}; splits: {list(SUITE_FAMILIES)}")
    pairs = [(s, f) for s in splits for f in SUITE_FAMILIES[s]]
    rng = np.random.default_rng([seed, 17])
    out = []
    for i in range(n):
        split, family = pairs[i % len(pairs)]
        skills = FAMILY_SKILLS.get(family, SKILLS)
        warm = str(rng.choice(arms)) if rng.random() < warm_fraction else None
        out.append(
            StateSpec(family, split, seed + i, skills[(i // len(pairs)) % len(skills)], warm)
        )
    return out


# --------------------------------------------------------------------- one state


def _rank(referee) -> tuple[int, int]:
    """How far the task is along, comparable between steps: (minus the subgoals the plan still
    needs, or 1 once the goal holds; the skill's index in `SKILL_ORDER`), and (2, 0) once the oracle
    falls silent."""
    from steerlab.control.oracle import SKILL_ORDER
    from steerlab.expert import plan

    env = referee.env
    phase, subgoal = referee.phase()
    if phase is None:
        return 2, 0
    return (1 if subgoal is None else -len(plan(env.task, env.world_state()))), SKILL_ORDER.index(
        phase.skill
    )


def _reach(env, spec: StateSpec, layout, referee) -> list[np.ndarray] | None:
    """The expert's actions from the reset until the referee first reports ``spec.skill`` (None:
    never)."""
    from steerlab.expert import ScriptedExpert

    expert = ScriptedExpert(np.random.default_rng([spec.seed, 3]))
    env.reset(seed=spec.seed, options={"layout": layout})
    referee.reset(env)
    expert.reset(env)
    actions = []
    while env.steps < env.task.horizon and not expert.done:
        phase, _ = referee.phase()
        if phase is not None and phase.skill == spec.skill:
            return actions
        actions.append(expert.act(env))
        env.step(actions[-1])
    return None


def _follow(
    env, obs: dict, policy, command: str, steps: int, referee, watchers=()
) -> tuple[dict, int, bool, tuple]:
    """Up to ``steps`` policy steps on ``command``, stopping once the referee's rank rises:
    (last observation, steps run, whether it rose, the last rank). ``watchers`` (oracles) track
    every step."""
    rank0 = rank = _rank(referee)
    for t in range(steps):
        obs = _step(env, policy.act(obs["image"], command, obs["state"]), watchers)
        rank = _rank(referee)
        if rank > rank0:
            return obs, t + 1, True, rank
        if env.steps >= env.max_steps or obs.get("unstable"):
            return obs, t + 1, False, rank
    return obs, steps, False, rank


def _step(env, action, watchers) -> dict:
    """One env step after every watcher tracked the subtask (`Oracle.phase` keeps what it saw): the
    observation, with ``"unstable"`` when the sim went unstable."""
    for oracle in watchers:
        oracle.phase()
    obs, _, terminated, _, _ = env.step(action)
    return {**obs, "unstable": terminated}


def _refused(policy, text: str | None) -> bool:
    """Whether the policy's own gate (the grammar, then its tokenizer's length limit) refuses
    ``text``."""
    if text is None:
        return True
    try:
        policy.encode_command(text)
    except ValueError:
        return True
    return False


def run_state(spec: StateSpec, controller: dict) -> dict:
    """One state's row: a trial per arm, or with a ``"chooser"`` file in the controller one trial of
    the arm its Thompson draw picks in the situation (``trials`` empty and ``"skipped"`` set if the
    state never comes).

    controller: ``{"policy": checkpoint, "arms": [...], "steps": N, "warm_steps": W[, "chooser":
    path]}`` (see `trial_settings`).
    """
    from steerlab.control import Oracle
    from steerlab.sim import SteerEnv, sample_task

    t0 = time.perf_counter()
    policy = controller_policy(controller)
    steps, warm_steps = int(controller["steps"]), int(controller["warm_steps"])
    vocabulary = set(policy.command_tokenizer.words)
    pick = (
        StyleChooser.load(controller["chooser"], explore=True, seed=spec.seed)
        if controller.get("chooser")
        else None
    )
    arms = tuple(controller["arms"])
    task, layout = sample_task(spec.family, np.random.default_rng(spec.seed), split=spec.split)
    env = SteerEnv(task, max_steps=task.horizon + warm_steps + steps)
    row = {
        "format_version": FORMAT_VERSION,
        "state": spec.name,
        **asdict(spec),
        "controller": controller_key(controller),
        "trials": [],
    }
    try:
        referee = Oracle("any", seed=spec.seed)
        prefix = _reach(env, spec, layout, referee)
        if prefix is None:
            row["skipped"] = f"the expert never reached a {spec.skill} subtask"
        for arm in (arms if pick is None else [None]) if prefix is not None else []:
            obs, _ = env.reset(seed=spec.seed, options={"layout": layout})
            speakers = {s: Oracle(s, seed=spec.seed, min_gap=1) for s in (*arms, "any")}
            warm = Oracle(spec.warm, seed=spec.seed, min_gap=1) if spec.warm else None
            for oracle in (referee, *speakers.values(), *([warm] if warm else [])):
                oracle.reset(env)
            watchers = list(speakers.values()) + ([warm] if warm else [])
            for action in prefix:
                obs = _step(env, action, [referee, *watchers])
            if hasattr(
                policy, "reset"
            ):  # it takes over from the expert's last action; every arm draws alike
                policy.reset(prefix[-1] if prefix else None, seed=spec.seed)
            stalls, last = 0, None
            if warm is not None:
                text = warm.command(obs, [])
                speakers["any"].command(
                    obs, []
                )  # the fixed rules speak too: their next choice follows a stall
                if not _refused(policy, text):
                    obs, _, rose, _ = _follow(env, obs, policy, text, warm_steps, referee, watchers)
                    stalls, last = int(not rose), spec.warm
            phase, _ = referee.phase()
            if phase is None:
                row["skipped"] = "the task was done before the trial"
                break
            situation = observe(env, phase.skill, phase.obj, stalls, last, vocabulary, obs)
            style = arm if pick is None else pick.rank(situation)[0]
            text = speakers[style].command(obs, [])
            rule = speakers["any"].command(obs, [])
            rank0 = _rank(referee)
            refused = _refused(policy, text)
            n, success, rank = (
                (0, False, rank0)
                if refused
                else _follow(env, obs, policy, text, steps, referee)[1:]
            )
            row["trials"].append(
                {
                    "style": style,
                    "command": text,
                    "situation": situation.to_dict(),
                    "rule_style": speakers["any"].log[-1]["style"] if rule is not None else last,
                    "success": bool(success),
                    "refused": refused,
                    "steps": n,
                    "prefix": len(prefix),
                    "progress": [list(rank0), list(rank)],
                }
            )
    finally:
        env.close()
    return {**row, "seconds": round(time.perf_counter() - t0, 2)}


def trial_settings(
    policy_path: str | os.PathLike,
    arms=ARMS,
    steps: int = 20,
    warm_steps: int = 10,
    chooser: str | os.PathLike | None = None,
) -> dict:
    """The settings of a collection (JSON-able; its `controller_key` names its rows): the checkpoint
    and its digest, the arms, the trial and warm-up lengths, the code version
    (`steerlab.io.code_version`, so rows of older code are never reused) and for online trials the
    chooser file and its digest."""
    policy_path = str(policy_path)
    if not Path(policy_path).is_file():
        raise FileNotFoundError(f"policy checkpoint {policy_path!r} does not exist")
    if not isinstance(steps, int) or steps < 1 or not isinstance(warm_steps, int) or warm_steps < 1:
        raise ValueError(
            f"trial_settings: steps and warm_steps must be positive ints, got {steps}, {warm_steps}"
        )
    unknown = [a for a in arms if a not in ("task", *ARMS)]
    if unknown or not arms:
        raise ValueError(
            f"trial_settings: arms must be styles of {('task', *ARMS)}, got {list(arms)}"
        )
    out = {
        "policy": policy_path,
        "checkpoint": file_digest(policy_path),
        "arms": list(arms),
        "steps": steps,
        "warm_steps": warm_steps,
        "code_version": code_version(),
    }
    if chooser is not None:
        out.update(chooser=str(chooser), chooser_sha=file_digest(chooser))
    return out


# --------------------------------------------------------------------- files


def read_affordances(path: str | os.PathLike) -> list[dict]:
    """Every state row of an affordance JSONL file, checked; a torn last line (a crash mid-write) is
    dropped.

    Raises `AffordanceDataError` naming the file, line and field of the first bad row.
    """
    path = Path(path)
    if not path.exists():
        return []
    lines = path.read_bytes().split(b"\n")
    lines.pop()  # after the last newline: empty, or a line torn by a crash mid-write
    rows = []
    for i, line in enumerate(lines, 1):
        if line.strip():
            rows.append(
                _check_row(_json(line, f"{str(path)!r} line {i}"), f"{str(path)!r} line {i}")
            )
    return rows


def _json(line: bytes, where: str):
    try:
        return json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise AffordanceDataError(
            f"{where} is not JSON ({exc}); delete that line (or the file) and run again"
        ) from None


def _check_fields(d, fields: dict, where: str) -> None:
    if not isinstance(d, dict):
        raise AffordanceDataError(f"{where}: want a JSON object, got {type(d).__name__}")
    for name, kind in fields.items():
        if name not in d:
            raise AffordanceDataError(f"{where}: field {name!r} is missing")
        if not isinstance(d[name], kind) or (kind is int and isinstance(d[name], bool)):
            raise AffordanceDataError(f"{where}: field {name!r} has type {type(d[name]).__name__}")


def _check_row(row, where: str) -> dict:
    _check_fields(row, ROW_FIELDS, where)
    if row["format_version"] != FORMAT_VERSION:
        raise AffordanceDataError(
            f"{where}: format_version {row['format_version']}, this steerlab reads {FORMAT_VERSION}"
        )
    for k, trial in enumerate(row["trials"]):
        _check_fields(trial, TRIAL_FIELDS, f"{where}, trial {k}")
        try:
            Situation.from_dict(trial["situation"])
        except (TypeError, ValueError) as exc:
            raise AffordanceDataError(f"{where}, trial {k}: bad situation: {exc}") from None
    return row


def trials(rows: list[dict]) -> list[dict]:
    """The trials of state rows, flat, each with its state's fields (seed, state, family, split,
    ...)."""
    return [
        {**{k: v for k, v in r.items() if k != "trials"}, **t} for r in rows for t in r["trials"]
    ]


def _cut_torn_tail(path: Path) -> None:
    """Drop a torn last line (a crash mid-write), so that appending starts a clean line."""
    if path.exists():
        raw = path.read_bytes()
        if raw and not raw.endswith(b"\n"):
            os.truncate(path, raw.rfind(b"\n") + 1)


def collect_affordances(
    specs: list[StateSpec],
    settings: dict,
    path: str | os.PathLike,
    workers: int = 2,
    backend: str = "process",
    progress: bool = True,
) -> list[dict]:
    """Run every state of ``specs`` not yet in ``path`` (JSONL, resumable) under ``settings``
    (`trial_settings`); returns their rows, in ``specs`` order. A corrupt file raises
    `AffordanceDataError` before anything runs."""
    path = Path(path)
    read_affordances(path)
    _cut_torn_tail(path)
    run_jobs(
        [(s, settings) for s in specs],
        path,
        workers,
        backend,
        progress=progress,
        episode_fn=run_state,
    )
    return select(read_affordances(path), specs, settings)
