"""Seeded evaluation suites: which task families run on which split, with which seeds.

A *suite* is a list of `EpisodeSpec` (family, split, seed); `steerlab.control.run_suite` runs it.
"""

from __future__ import annotations

from dataclasses import dataclass

from steerlab.conventions import SEEDS
from steerlab.sim import SPLIT_FAMILIES

#: split -> task families evaluated on it (SimplerEnv runs >= 24 episodes per task)
SUITE_FAMILIES = {
    "in_distribution": ("put", "move_near", "stack"),
    "motion": ("put",),
    "spatial": ("put",),
    "semantic": ("put",),
}


SPLIT_NAMES = tuple(SUITE_FAMILIES)


@dataclass(frozen=True)
class EpisodeSpec:
    """One evaluation episode: which task family, which split, which seed."""

    family: str
    split: str
    seed: int


def make_suite(
    splits=SPLIT_NAMES, episodes_per_task: int = 24, seed: int = SEEDS["dev"].start, families=None
) -> list[EpisodeSpec]:
    """Seeded episode specs, ``episodes_per_task`` per (split, family), seeds ``seed + i``; every
    split reuses the same seeds. The default is the development range's start
    (`steerlab.conventions.SEEDS`); reported figures use ``SEEDS["report"].start``."""
    if isinstance(splits, str):
        splits = (splits,)
    if not isinstance(episodes_per_task, int) or episodes_per_task < 1:
        raise ValueError(
            f"make_suite: episodes_per_task must be a positive int, got {episodes_per_task!r}"
        )
    specs = []
    for split in splits:
        if split not in SUITE_FAMILIES:
            raise ValueError(f"make_suite: unknown split {split!r}; splits: {list(SUITE_FAMILIES)}")

        for family in families or SUITE_FAMILIES[split]:
            if family not in SPLIT_FAMILIES[split]:
                raise ValueError(
                    f"make_suite: family {family!r} is not defined on split {split!r}; "
                    f"defined: {SPLIT_FAMILIES[split]}"
                )
            specs += [EpisodeSpec(family, split, seed + i) for i in range(episodes_per_task)]
    return specs
