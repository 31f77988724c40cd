"""Statistics of seeded episodes: the mean and its standard error."""

from __future__ import annotations

import math

import numpy as np


def mean_sem(values) -> tuple[float, float]:
    """Mean and standard error of the mean (0 for fewer than two values, nan for none)."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return float("nan"), float("nan")
    sem = float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else 0.0
    return float(x.mean()), sem
