"""Intervals over episodes: the one method every tool of the package reports (``docs/metrics.md``).

Episodes are independent draws (episode ``k`` seeded ``seed + k``), so a metric's per-episode values are an
i.i.d. sample and its mean is reported with a **95 % percentile-bootstrap interval**: the mean's 2.5 and 97.5
percentiles over ``BOOTSTRAP_RESAMPLES`` resamples of the episodes with replacement, drawn from a fixed
generator (reruns give the same interval). A rate's interval stays within [0, 1]. Two policies flown on the same
seeds are compared by the bootstrap of the per-episode difference (:func:`paired_difference`): the pairing
removes the episode-to-episode variance both share.

Across training seeds (a few runs of one recipe, each flown on the same episodes) the seeds' means are reported
with a Student-t interval (:func:`across_seeds`): the seeds are the sample there, not the episodes.
"""

from __future__ import annotations

import math

import numpy as np

BOOTSTRAP_RESAMPLES = 2000
"""Resamples of the episodes per interval."""
INTERVAL = f"95 % percentile bootstrap over episodes ({BOOTSTRAP_RESAMPLES} resamples)"
"""How the intervals are made, in words (tables, ``run.json``)."""


def bootstrap_ci(values, level: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0):
    """``(mean, low, high, n)``: the mean of the finite ``values`` and its percentile-bootstrap interval
    (``resamples`` resamples of the episodes, a fixed generator: reproducible). NaN for no values; a single
    value or zero spread collapses the interval to the mean."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (math.nan, math.nan, math.nan, 0)
    m = float(v.mean())
    if v.size < 2 or np.all(v == v[0]):
        return (m, m, m, int(v.size))
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(resamples, v.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return (m, float(min(lo, m)), float(max(hi, m)), int(v.size))


def mean_ci(values, level: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)`` of :func:`bootstrap_ci` (without the count)."""
    return bootstrap_ci(values, level)[:3]


def paired_difference(a, b, level: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)`` of ``a - b`` over the episodes where both are finite (the same seeds: paired), by
    the bootstrap of the per-episode differences."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    return mean_ci(a[ok] - b[ok], level)


def across_seeds(values, level: float = 0.95, bounds: tuple[float, float] | None = None) -> tuple[float, float, float]:
    """``(mean, low, high)`` over training seeds: the mean of the seeds' values (each a seed's mean over the same
    episodes) and its Student-t interval with ``n - 1`` degrees of freedom, the interval RL papers report over a few
    seeds (a bootstrap of 3 values would be degenerate), clipped to ``bounds`` (a rate's ``(0, 1)``). NaN for no
    value; one value collapses to itself."""
    from scipy import stats as st

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (math.nan, math.nan, math.nan)
    m = float(v.mean())
    if v.size < 2:
        return (m, m, m)
    half = float(st.t.ppf((1 + level) / 2, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))
    lo, hi = m - half, m + half
    if bounds is not None:
        lo, hi = max(lo, bounds[0]), min(hi, bounds[1])
    return (m, lo, hi)
