"""Statistics over training seeds: a claim about a training method is a claim over its seeds.

A group's scores form a (training seeds x scenario seeds) matrix. In rliable (Agarwal et al.,
"Deep reinforcement learning at the edge of the statistical precipice", NeurIPS 2021) each
cell of such a matrix is a training run of its own, so its stratified bootstrap resamples runs
independently within each task. Here a row is one trained policy scored on every subject of
the set: the cells of a row share that training, and resampling them independently treats
them as independent (on the headline's data its "95 %" interval covered about 74 %; on
`nominal`, whose ten seeds are one subject, it was three times too narrow). The independent
units are the training seeds, so every aggregate is taken over each seed's own score (its mean
over the set's subjects):

- the mean over seeds, with its 95 % t-interval (R - 1 degrees of freedom; with 5 seeds a
  percentile bootstrap of 5 values covers about 82 %);
- the interquartile mean over seeds (25 % trimmed from each end: with 5 seeds, the mean of
  the middle 3), robust to one outlying seed, with a 95 % percentile bootstrap that resamples
  whole seeds (rliable's bootstrap with the seeds as its units).

Both hold the set's subjects fixed: they say how another five training seeds would do on these
subjects. `two_way_ci` resamples the subjects too (the baseline and oracle on the same draw),
for claims about subjects beyond these ones. In numpy and scipy: `rliable` would bring arch,
statsmodels, pandas and seaborn into the environment for these few lines.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats

BOOTSTRAP_REPS = 5000
CONFIDENCE = 0.95
NO_INTERVAL = (float("nan"), float("nan"))  # fewer than two seeds: nothing to say


def iqm(values: np.ndarray) -> np.ndarray:
    """Interquartile mean along the last axis: 25 % trimmed from each end (scipy's trim_mean)."""
    return stats.trim_mean(np.asarray(values, dtype=float), 0.25, axis=-1)


def t_interval(values: np.ndarray) -> tuple[float, float]:
    """95 % t-interval of the mean of independent values (NO_INTERVAL for fewer than two)."""
    values = np.asarray(values, dtype=float)
    if values.size < 2:
        return NO_INTERVAL
    sem = float(stats.sem(values))
    if sem == 0.0:
        return float(values.mean()), float(values.mean())
    lo, hi = stats.t.interval(CONFIDENCE, values.size - 1, loc=float(values.mean()), scale=sem)
    return float(lo), float(hi)


def percentile_interval(values: np.ndarray) -> tuple[float, float]:
    """The central 95 % of bootstrap replicates (NaN replicates, e.g. undefined shares, dropped)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return NO_INTERVAL
    tail = 100.0 * (1.0 - CONFIDENCE) / 2.0
    lo, hi = np.percentile(values, [tail, 100.0 - tail])
    return float(lo), float(hi)


def seed_bootstrap_ci(
    per_seed: np.ndarray, statistic: Callable[[np.ndarray], np.ndarray], reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile interval of `statistic` (mapping (reps, seeds) to one value each) over
    resamples of whole training seeds, with replacement."""
    per_seed = np.asarray(per_seed, dtype=float)
    if per_seed.size < 2:
        return NO_INTERVAL
    picks = np.random.default_rng(seed).integers(0, per_seed.size, size=(reps, per_seed.size))
    return percentile_interval(statistic(per_seed[picks]))


def two_way_ci(
    scores: np.ndarray,
    reference: dict[str, np.ndarray],
    statistic: Callable[[np.ndarray, dict[str, np.ndarray]], np.ndarray],
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile interval of `statistic(scores, reference)` when both the training seeds (rows
    of `scores`) and the subjects (its columns) are resampled; each `reference` row (a
    baseline's or the oracle's score per subject) is resampled with the same subjects, so paired
    comparisons stay paired. `statistic` maps (reps, seeds, subjects) scores and (reps,
    subjects) references to one value each."""
    scores = np.asarray(scores, dtype=float)
    runs, subjects = scores.shape
    if runs < 2:
        return NO_INTERVAL
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, runs, size=(reps, runs))
    cols = rng.integers(0, subjects, size=(reps, subjects))
    resampled = scores[rows[:, :, None], cols[:, None, :]]
    drawn = {k: np.asarray(v, dtype=float)[cols] for k, v in reference.items()}
    return percentile_interval(statistic(resampled, drawn))


@dataclass
class SeedSummary:
    """One method's score over training seeds: each seed's own, their mean with its t-interval
    and their IQM with its seed-bootstrap interval (NaN bounds with fewer than two seeds)."""

    per_seed: list[float]
    mean: float
    mean_ci: tuple[float, float]
    iqm: float
    iqm_ci: tuple[float, float]


def summarise_seeds(per_seed: np.ndarray) -> SeedSummary:
    """Aggregates of the training seeds' scores (one each: its mean over the set's subjects)."""
    per_seed = np.asarray(per_seed, dtype=float)
    return SeedSummary(
        per_seed=[float(v) for v in per_seed],
        mean=float(per_seed.mean()),
        mean_ci=t_interval(per_seed),
        iqm=float(iqm(per_seed)),
        iqm_ci=seed_bootstrap_ci(per_seed, iqm),
    )
