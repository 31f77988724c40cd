"""`StyleChooser`: a contextual bandit over steering styles, with Beta posteriors that back off to
coarser buckets.

Each arm is a style; the context is a `Situation`'s bucket. Success counts are kept per
finest bucket (skill and flags, `Situation.key`); the posterior of a style there is
``Beta(m p + s, m (1 - p) + f)`` with ``s``/``f`` its successes and failures in the bucket,
``m`` the backoff strength and ``p`` the posterior mean one level up: the bucket without
its skill (`Situation.context`), whose own prior is the style's mean over everything
(``Beta(a + S, a + F)``). So a bucket never seen falls back to its context, a context never
seen to the style's overall rate, and data anywhere sharpens everything above it.
``explore=True`` ranks styles by one Thompson draw from each posterior (online learning);
``explore=False`` by posterior mean (evaluation). Saved as JSON with the policy's
vocabulary, so a high level can tell unfamiliar names without the policy.

Taught in notebook 07_learning_which_abstraction.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from steerlab.affordance.situation import Situation, observe

#: the styles a subtask can be said in (the task style repeats the instruction)
ARMS = ("subtask", "motion", "trace", "point", "combination")
FORMAT = "steerlab-style-chooser"


class ChooserError(ValueError):
    """A chooser file or argument is malformed; the message names the file and the field."""


class StyleChooser:
    """Beta-Bernoulli bandit over ``arms`` per situation bucket (see the module docstring).

    prior: the ``a`` of the overall ``Beta(a + S, a + F)`` per style.
    strength: ``m``, pseudo-counts a bucket borrows from the level above.
    vocabulary: the policy's command words (None: held-out names are the unfamiliar ones).
    explore: Thompson sampling (True) or posterior means (False) in `rank`.
    seed: seeds the Thompson draws.
    """

    def __init__(
        self,
        arms=ARMS,
        prior: float = 1.0,
        strength: float = 4.0,
        vocabulary=None,
        explore: bool = False,
        seed: int = 0,
    ):
        arms = tuple(arms)
        if not arms or len(set(arms)) != len(arms):
            raise ChooserError(f"StyleChooser: arms must be distinct styles, got {arms!r}")
        if prior <= 0 or strength < 0:
            raise ChooserError(
                f"StyleChooser: prior must be > 0 and strength >= 0, got {prior}, {strength}"
            )
        self.arms, self.prior, self.strength = arms, float(prior), float(strength)
        self.vocabulary = frozenset(vocabulary) if vocabulary is not None else None
        self.explore = bool(explore)
        self.rng = np.random.default_rng(seed)
        self.counts: dict[
            str, dict[str, list[int]]
        ] = {}  # finest key -> style -> [successes, failures]
        self.trials = 0

    # ------------------------------------------------------------------ learning
    def update(self, situation: Situation, style: str, success: bool) -> None:
        """Count one outcome of ``style`` in ``situation``."""
        if style not in self.arms:
            raise ChooserError(f"StyleChooser.update: {style!r} is not an arm; arms: {self.arms}")
        cell = self.counts.setdefault(situation.key(), {}).setdefault(style, [0, 0])
        cell[0 if success else 1] += 1
        self.trials += 1

    def fit(self, rows) -> StyleChooser:
        """Count every trial row of `steerlab.affordance.read_affordances` whose style is an arm;
        returns self."""
        for row in rows:
            if row["style"] in self.arms:
                self.update(
                    Situation.from_dict(row["situation"]), row["style"], bool(row["success"])
                )
        return self

    # ------------------------------------------------------------------ posteriors
    def _sum(self, keep) -> np.ndarray:
        """(arms, 2) successes and failures over the finest keys ``keep(key)`` accepts."""
        out = np.zeros((len(self.arms), 2))
        for key, cells in self.counts.items():
            if keep(key):
                for k, style in enumerate(self.arms):
                    out[k] += cells.get(style, (0, 0))
        return out

    def posterior(self, situation: Situation) -> np.ndarray:
        """(arms, 2) Beta parameters (alpha, beta) of each arm's success rate in ``situation``."""
        total = self._sum(lambda key: True)
        mean = (self.prior + total[:, 0]) / (2 * self.prior + total.sum(1))
        context, key = situation.context(), situation.key()
        for keep in (lambda k: k.split("|", 1)[1] == context, lambda k: k == key):
            counts = self._sum(keep)
            alpha, beta = (
                self.strength * mean + counts[:, 0],
                self.strength * (1 - mean) + counts[:, 1],
            )
            mean = alpha / (alpha + beta)
        return np.stack([alpha, beta], axis=1)

    def means(self, situation: Situation) -> dict[str, float]:
        """Posterior mean success rate per arm."""
        ab = self.posterior(situation)
        return dict(zip(self.arms, (ab[:, 0] / ab.sum(1)).tolist()))

    def rank(self, situation: Situation, allowed=None) -> list[str]:
        """Arms (those in ``allowed`` if given, which may add styles outside the arms, ranked last),
        best first."""
        ab = self.posterior(situation)
        score = self.rng.beta(ab[:, 0], ab[:, 1]) if self.explore else ab[:, 0] / ab.sum(1)
        order = sorted(range(len(self.arms)), key=lambda k: (-score[k], k))
        ranked = [self.arms[k] for k in order]
        if allowed is None:
            return ranked
        allowed = list(allowed)
        return [s for s in ranked if s in allowed] + [s for s in allowed if s not in ranked]

    def rank_for(
        self, env, skill, obj, stalls: int = 0, last_style=None, allowed=None, obs=None
    ) -> list[str]:
        """`rank` of the situation `observe` reads in ``env``: the hook the high levels call."""
        return self.rank(
            observe(env, skill, obj, stalls, last_style, self.vocabulary, obs), allowed
        )

    # ------------------------------------------------------------------ what it learned
    def restyle(self, reasoner, answer, command: str, image, state=None):
        """A reasoner high level's checked (answer, command), rewritten in the style this chooser
        ranks first (`steerlab.affordance.restyle.restyle`)."""
        from steerlab.affordance.restyle import restyle

        return restyle(reasoner, answer, command, image, state)

    def contexts(self) -> list[str]:
        """Context keys seen in the data, most trials first."""
        n: dict[str, int] = {}
        for key, cells in self.counts.items():
            ctx = key.split("|", 1)[1]
            n[ctx] = n.get(ctx, 0) + sum(sum(c) for c in cells.values())
        return sorted(n, key=lambda c: (-n[c], c))

    def table(self, by: str = "context") -> tuple[list[str], np.ndarray, np.ndarray]:
        """Heat-map data: row keys, ``(rows, arms)`` posterior means and trial counts.

        by: ``"context"`` (rows = flag combinations, skills pooled) or ``"key"`` (skill and flags).
        """
        if by not in ("context", "key"):
            raise ChooserError(f"StyleChooser.table: by must be 'context' or 'key', got {by!r}")
        if by == "context":
            rows = self.contexts()
            probe = [_probe(None, c) for c in rows]
            keep = [lambda k, c=c: k.split("|", 1)[1] == c for c in rows]
        else:
            rows = sorted(self.counts)
            probe = [_probe(*k.split("|", 1)) for k in rows]
            keep = [lambda k, r=r: k == r for r in rows]
        means = np.array([[self.means(s)[a] for a in self.arms] for s in probe]).reshape(
            len(rows), len(self.arms)
        )
        counts = np.array([self._sum(f).sum(1) for f in keep]).reshape(len(rows), len(self.arms))
        return rows, means, counts

    def best(self, context: str) -> str:
        """The arm with the highest posterior mean in a context (skills pooled)."""
        means = self.means(_probe(None, context))
        return max(self.arms, key=lambda a: (means[a], -self.arms.index(a)))

    # ------------------------------------------------------------------ storage
    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": 1,
            "arms": list(self.arms),
            "prior": self.prior,
            "strength": self.strength,
            "vocabulary": sorted(self.vocabulary) if self.vocabulary is not None else None,
            "trials": self.trials,
            "counts": self.counts,
        }

    @classmethod
    def from_dict(
        cls, d: dict, explore: bool = False, seed: int = 0, where: str = "chooser"
    ) -> StyleChooser:
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise ChooserError(f"{where}: not a style chooser (want 'format': {FORMAT!r})")
        try:
            out = cls(d["arms"], d["prior"], d["strength"], d["vocabulary"], explore, seed)
            for key, cells in d["counts"].items():
                if "|" not in key or set(cells) - set(out.arms):
                    raise ChooserError(f"{where}: bad bucket {key!r} or styles {sorted(cells)}")
                out.counts[key] = {s: [int(v[0]), int(v[1])] for s, v in cells.items()}
            out.trials = int(d["trials"])
        except (KeyError, TypeError, IndexError) as exc:
            raise ChooserError(f"{where}: malformed field ({exc!r})") from None
        return out

    def save(self, path: str | os.PathLike) -> Path:
        """Write the chooser as JSON, atomically."""
        from steerlab.io import write_json

        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike, explore: bool = False, seed: int = 0) -> StyleChooser:
        """Read a chooser written by `save`; raises FileNotFoundError or `ChooserError` naming the
        file."""
        from steerlab.io import read_json

        d = read_json(path, "style chooser", ChooserError)
        return cls.from_dict(d, explore, seed, where=f"style chooser {str(path)!r}")

    def copy(self, explore: bool | None = None, seed: int = 0) -> StyleChooser:
        return StyleChooser.from_dict(
            self.to_dict(), self.explore if explore is None else explore, seed
        )


def _probe(skill: str | None, context: str) -> Situation:
    """A stand-in situation with ``skill`` and the flags of ``context`` (for reading posteriors)."""
    flags = set(context.split(",")) - {"familiar"}
    return Situation(
        task="",
        skill=None if skill in (None, "?") else skill,
        obj=None,
        novel="novel" in flags,
        relation="relation" in flags,
        raised="raised" in flags,
        stalls=int("stalled" in flags),
    )
