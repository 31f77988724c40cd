"""Synthetic affordance trials with a known answer: check that the learning finds what was put in.

`synthetic_trials` draws states (a skill and the situation flags) and, for every style,
a Bernoulli outcome from ``rates(situation, style)``; the rows have the schema of real
trials (`steerlab.affordance.trials`). `paper_rates` puts in the paper's qualitative
pattern: points win for unfamiliar objects, motions for left/right targets, traces for
raised targets, subtasks for familiar parts (the scripted oracle's hand-written rules
say the same, so they are the synthetic rows' ``rule_style``). `synthetic_online` is
`steerlab.affordance.improve_online` with draws in place of rollouts.

Taught in notebook 07_learning_which_abstraction.
"""

from __future__ import annotations

import numpy as np

from steerlab.affordance.chooser import ARMS
from steerlab.affordance.rollouts import SKILLS
from steerlab.affordance.situation import Situation

#: context -> (the style that works best there, its success rate); every other style succeeds at
#: `BASE_RATE`
PAPER_WINNERS = {
    "novel": ("point", 0.7),
    "relation": ("motion", 0.7),
    "raised": ("trace", 0.7),
    "familiar": ("subtask", 0.7),
}
BASE_RATE = 0.3
CONTEXTS = ("familiar", "novel", "relation", "raised")


def paper_rates(situation: Situation, style: str) -> float:
    """The success rate of `PAPER_WINNERS` for ``style`` in ``situation``."""
    best, rate = PAPER_WINNERS[_context(situation)]
    return rate if style == best else BASE_RATE


def _context(situation: Situation) -> str:
    """The first flag of `PAPER_WINNERS` that holds, else familiar."""
    return next((f for f in situation.flags() if f in PAPER_WINNERS), "familiar")


def synthetic_trials(
    states: int, rates=paper_rates, arms=ARMS, seed: int = 0, stalled: float = 0.3, first: int = 0
) -> list[dict]:
    """Trial rows of ``states`` drawn states (seeds ``first``..; a context of `CONTEXTS`, a skill,
    stalled with probability ``stalled``), every arm in each, outcomes drawn with ``rates(situation,
    style)`` (0..1)."""
    if not isinstance(states, int) or states < 1:
        raise ValueError(f"synthetic_trials: states must be a positive int, got {states!r}")
    rng = np.random.default_rng([seed, first])
    rows = []
    for i in range(first, first + states):
        context = CONTEXTS[int(rng.integers(len(CONTEXTS)))]
        situation = Situation(
            task="synthetic",
            skill=str(rng.choice(SKILLS)),
            obj="object",
            novel=context == "novel",
            relation=context == "relation",
            raised=context == "raised",
            stalls=int(rng.random() < stalled),
        )
        for style in arms:
            p = float(rates(situation, style))
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"synthetic_trials: rates gave {p} for {style!r}; want 0..1")
            rows.append(
                {
                    "state": f"synthetic/{i}",
                    "seed": i,
                    "style": style,
                    "situation": situation.to_dict(),
                    "success": bool(rng.random() < p),
                    "rule_style": PAPER_WINNERS[_context(situation)][0],
                }
            )
    return rows


def synthetic_online(
    chooser, states: int, batch: int = 12, rates=paper_rates, seed: int = 0, first: int = 10_000
):
    """(the updated copy of ``chooser``, trials per batch): per batch of fresh synthetic states, the
    one style a Thompson draw of the chooser as it stands picks, then the update."""
    learner = chooser.copy(explore=False)
    batches = []
    for b in range(first, first + states, batch):
        draw = learner.copy(explore=True, seed=seed + b)
        rows = synthetic_trials(min(batch, first + states - b), rates, learner.arms, seed, first=b)
        by_state: dict[str, list[dict]] = {}
        for r in rows:
            by_state.setdefault(r["state"], []).append(r)
        picked = []
        for group in by_state.values():
            style = draw.rank(Situation.from_dict(group[0]["situation"]))[0]
            picked += [r for r in group if r["style"] == style]
        for r in picked:
            learner.update(Situation.from_dict(r["situation"]), r["style"], r["success"])
        batches.append(picked)
    return learner, batches
