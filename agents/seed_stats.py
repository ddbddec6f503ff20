"""Statistics over training seeds: a claim about a training method is a claim over its seeds.

Following Agarwal et al., "Deep reinforcement learning at the edge of the statistical
precipice" (NeurIPS 2021) and their `rliable` library: scores form a (runs x tasks) matrix (here
runs = training seeds, tasks = the scenario set's subjects); the aggregates are the mean and the
interquartile mean (IQM: the mean of the middle 50 % of all scores, robust to one outlying
seed yet less noisy than the median); their 95 % confidence intervals come from the
stratified percentile bootstrap, which resamples runs with replacement independently within
each task. `rliable` itself would bring arch, statsmodels, pandas and seaborn into the
environment for these few lines, so the same method is written here in numpy (and checked in
the tests against a case whose answer is known).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats

BOOTSTRAP_REPS = 5000


def mean_score(scores: np.ndarray) -> np.ndarray:
    """Mean of a (runs, tasks) matrix, or of each matrix in a stack (..., runs, tasks)."""
    return np.mean(scores, axis=(-2, -1))


def iqm(scores: np.ndarray) -> np.ndarray:
    """Interquartile mean of all scores of a (runs, tasks) matrix (or of each in a stack): 25 %
    trimmed from each end (scipy's trim_mean)."""
    scores = np.asarray(scores, dtype=float)
    return stats.trim_mean(scores.reshape(*scores.shape[:-2], -1), 0.25, axis=-1)


def stratified_bootstrap_ci(
    scores: np.ndarray,
    statistic: Callable[[np.ndarray], np.ndarray],
    reps: int = BOOTSTRAP_REPS,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile interval of `statistic` over bootstrap resamples of a (runs, tasks) score
    matrix, runs resampled with replacement within each task (rliable's StratifiedBootstrap);
    `statistic` maps a stack of matrices (reps, runs, tasks) to one value each."""
    scores = np.asarray(scores, dtype=float)
    runs, tasks = scores.shape
    if runs < 2:
        value = float(statistic(scores))
        return value, value
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, runs, size=(reps, runs, tasks))
    resampled = np.take_along_axis(scores[None, :, :], picks, axis=1)
    values = statistic(resampled)
    tail = 100.0 * (1.0 - confidence) / 2.0
    lo, hi = np.percentile(values, [tail, 100.0 - tail])
    return float(lo), float(hi)


@dataclass
class SeedSummary:
    """One method's scores over training seeds: each seed's mean, the mean and IQM over all
    scores, and their 95 % stratified-bootstrap intervals."""

    per_seed: list[float]
    mean: float
    mean_ci: tuple[float, float]
    iqm: float
    iqm_ci: tuple[float, float]


def summarise_seeds(scores: np.ndarray) -> SeedSummary:
    """Aggregates of a (training seeds, tasks) score matrix."""
    scores = np.asarray(scores, dtype=float)
    return SeedSummary(
        per_seed=[float(v) for v in scores.mean(axis=1)],
        mean=float(mean_score(scores)),
        mean_ci=stratified_bootstrap_ci(scores, mean_score),
        iqm=float(iqm(scores)),
        iqm_ci=stratified_bootstrap_ci(scores, iqm),
    )
