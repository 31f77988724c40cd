"""Learning the chooser: offline from the affordance data, online from its own rollouts, and the
learning curve.

Every state of the offline data was tried with every style, so the value of any way of
choosing is known exactly on held-out states: the success of the style it picks there.
`choice_values` scores the learned chooser (posterior means) beside fixed references: the
oracle's hand-written rules (the style `Oracle("any")` said in that state), the best
single style of the training data, a random style, and the best any style could do.
`improve_online` goes on from the offline fit as a contextual bandit: batch by batch,
each new state gets the one style a Thompson draw picks, and its outcome updates the
posteriors. `learning_curve` scores the chooser after growing shares of the offline data
and after each online batch.

Taught in notebook 07_learning_which_abstraction.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from steerlab.affordance.chooser import StyleChooser
from steerlab.affordance.rollouts import StateSpec, collect_affordances, trials
from steerlab.affordance.situation import Situation
from steerlab.io import file_digest
from steerlab.stats import mean_sem

REFERENCES = ("rules", "single style", "random style", "best possible")


def split_rows(rows: list[dict], holdout_every: int = 5) -> tuple[list[dict], list[dict]]:
    """(training, held-out) trials (see `trials`), by seed: a state is held out if its seed is
    ``holdout_every - 1`` modulo ``holdout_every``."""
    if not isinstance(holdout_every, int) or holdout_every < 2:
        raise ValueError(f"split_rows: holdout_every must be an int >= 2, got {holdout_every!r}")
    rows = sorted(rows, key=lambda r: (r["seed"], r["state"]))
    held = [r for r in rows if r["seed"] % holdout_every == holdout_every - 1]
    return [r for r in rows if r["seed"] % holdout_every != holdout_every - 1], held


def _states(rows: list[dict], arms) -> list[tuple[Situation, dict[str, dict]]]:
    """(situation, {style: row}) per state that has every arm."""
    by: dict[str, dict[str, dict]] = {}
    for r in rows:
        by.setdefault(r["state"], {})[r["style"]] = r
    return [
        (Situation.from_dict(next(iter(s.values()))["situation"]), s)
        for s in by.values()
        if set(arms) <= set(s)
    ]


def choice_values(chooser: StyleChooser, heldout: list[dict], train: list[dict]) -> dict:
    """Success (mean, s.e.) on the held-out states (trials of every arm) of the chooser's first
    choice (``"learned"``) and of `REFERENCES`; the single style is the best in the ``train``
    trials."""
    arms = chooser.arms
    states = _states(heldout, arms)
    rate = {a: np.mean([r["success"] for r in train if r["style"] == a] or [0.0]) for a in arms}
    single = max(arms, key=lambda a: (rate[a], -arms.index(a)))
    won = lambda s, style: float(style in s and s[style]["success"])  # noqa: E731
    picks = {
        "learned": [won(s, chooser.rank(sit)[0]) for sit, s in states],
        "rules": [won(s, next(iter(s.values()))["rule_style"]) for sit, s in states],
        "single style": [won(s, single) for sit, s in states],
        "random style": [float(np.mean([won(s, a) for a in arms])) for sit, s in states],
        "best possible": [max(won(s, a) for a in arms) for sit, s in states],
    }
    return {name: mean_sem(v) for name, v in picks.items()} | {
        "states": len(states),
        "single": single,
    }


def improve_online(
    chooser: StyleChooser,
    specs: list[StateSpec],
    settings: dict,
    folder: str | os.PathLike,
    batch: int = 12,
    workers: int = 2,
    backend: str = "process",
    progress: bool = True,
) -> tuple[StyleChooser, list[list[dict]]]:
    """Go on learning from the chooser's own rollouts: per batch of ``specs``, one Thompson-picked
    style per state (`run_state` under ``settings`` plus the chooser as it stands, saved as
    ``folder/chooser_NNN.json``), then update. Rows go to ``folder/online.jsonl``; a rerun replays
    them and resumes.

    Returns (the updated copy of ``chooser``, the trials of each batch).
    """
    if not isinstance(batch, int) or batch < 1:
        raise ValueError(f"improve_online: batch must be a positive int, got {batch!r}")
    folder = Path(folder)
    learner = chooser.copy(explore=False)
    batches = []
    for b in range(0, len(specs), batch):
        snapshot = learner.save(folder / f"chooser_{b // batch:03d}.json")
        online = {**settings, "chooser": str(snapshot), "chooser_sha": file_digest(snapshot)}
        got = trials(
            collect_affordances(
                specs[b : b + batch], online, folder / "online.jsonl", workers, backend, progress
            )
        )
        for r in got:
            learner.update(Situation.from_dict(r["situation"]), r["style"], r["success"])
        batches.append(got)
    return learner, batches


def learning_curve(
    train: list[dict],
    heldout: list[dict],
    online: list[list[dict]] = (),
    points: int = 5,
    **chooser_kwargs,
) -> list[dict]:
    """Held-out `choice_values` after the first 1/points .. all training states, then after each
    online batch.

    Rows: ``{"trials", "phase" ("offline" | "online"), "learned", *REFERENCES}`` (each (mean,
    s.e.)).
    """
    names = list(dict.fromkeys(r["state"] for r in train))
    out = []
    for k in (
        sorted({max(1, round(len(names) * (i + 1) / points)) for i in range(points)})
        if names
        else []
    ):
        keep = set(names[:k])
        rows = [r for r in train if r["state"] in keep]
        chooser = StyleChooser(**chooser_kwargs).fit(rows)
        out.append(
            {"trials": len(rows), "phase": "offline", **choice_values(chooser, heldout, rows)}
        )
    chooser = StyleChooser(**chooser_kwargs).fit(train)
    seen = list(train)
    for rows in online:
        for r in rows:
            chooser.update(Situation.from_dict(r["situation"]), r["style"], r["success"])
        seen += rows
        out.append(
            {"trials": len(seen), "phase": "online", **choice_values(chooser, heldout, seen)}
        )
    return out
