"""Scores: trials to reach a success criterion (models.md §3.5, §4.4).

Every threshold is applied to integer counts, never to a float mean: a test's success rate is a count
of successes out of n test trials per task (or goal), and "mean success over k tasks ≥ 95%" is
``100 × Σ successes ≥ 95 × n × k``, exact (docs/decisions.md, "Exact scores"). A float32 mean of 46, 50,
49 and 45 successes of 50 is 0.9499999 < float32(0.95); the counts reach it.
"""

from __future__ import annotations

from fractions import Fraction
from typing import NamedTuple

import numpy as np

CRITERION = Fraction(95, 100)  # the study's 95% (§3.5, §4.4)


def success_counts(test_success: np.ndarray, trials: int) -> np.ndarray:
    """Test success rates (means of `trials` 0/1 outcomes, any float type) -> the integer counts behind them.
    A rate that is no count out of `trials` (off by more than rounding) raises ValueError."""
    if trials < 1:
        raise ValueError(f"test success needs at least one test trial per task, got {trials}")
    x = np.asarray(test_success, np.float64) * trials
    counts = np.rint(x)
    if x.size and (not np.isfinite(x).all() or np.abs(x - counts).max() > 1e-3 or counts.min() < 0
                   or counts.max() > trials):
        raise ValueError(f"test success values are not counts of successes out of {trials} trials")
    return counts.astype(np.int64)


def meets(successes: np.ndarray, total: int | np.ndarray, threshold: Fraction = CRITERION) -> np.ndarray:
    """successes / total ≥ threshold, in integers (threshold a Fraction, e.g. 95/100)."""
    threshold = Fraction(threshold).limit_denominator(10**6)
    return np.asarray(successes, np.int64) * threshold.denominator >= threshold.numerator * np.asarray(total, np.int64)


class Criterion(NamedTuple):
    """trials_to_criterion's answer per replication."""

    score: np.ndarray  # [reps] trials at the first test that meets the criterion; `cap` if none (censored)
    final: np.ndarray  # [reps] mean success over the tasks at the last test (float64, for display)
    reached: np.ndarray  # [reps] bool: some test met the criterion (score == cap and reached: met at the last test)


def trials_to_criterion(test_success: np.ndarray, tasks, trials_per_segment: int, cap: int, trials: int,
                        threshold: Fraction = CRITERION) -> Criterion:
    """test_success [reps, tests, n_tasks], means of `trials` test trials per task -> Criterion.

    The score is the trial count of the first test whose successes over `tasks` reach `threshold` of
    their trials (integer arithmetic); a replication that never gets there scores `cap` with reached False.
    """
    tasks = list(tasks)
    counts = success_counts(test_success[:, :, tasks], trials).sum(axis=2)
    hit = meets(counts, trials * len(tasks), threshold)
    reached = hit.any(axis=1)
    score = np.where(reached, (hit.argmax(axis=1) + 1) * trials_per_segment, cap)
    final = counts[:, -1] / (trials * len(tasks)) if counts.shape[1] else np.zeros(len(counts))
    return Criterion(score.astype(np.int64), final, reached)


def censoring_text(cap: int, tests: str) -> str:
    """How a report's means and tests treat the replications that never reached 95% (censored scores)."""
    return (f"A replication that never reaches 95% is censored: it scores the cap ({cap:,}); means, SDs and "
            f"{tests} count it at the cap, so a mean with such replications is a lower bound. \"Reached 95%\" "
            "counts scores.csv's `reached` column (a replication first at 95% at the last test also scores the "
            "cap, with reached = 1).")


def trials_covered(test_success: np.ndarray, trials_per_segment: int) -> int:
    """Trials per replication that metrics with a test after each segment cover ([reps, tests, ...]):
    the config's total once a run is complete, less for a partial run."""
    return test_success.shape[1] * trials_per_segment


def trials_to_threshold(successes: np.ndarray, block_trials: int, threshold: float, cap: int) -> np.ndarray:
    """successes [rows, blocks] (training successes per block of block_trials trials) -> trials at the end
    of the first block whose success rate is ≥ threshold (cap if none): the calibration's score (§3.1),
    in integers (meets)."""
    hit = meets(successes, block_trials, Fraction(threshold))
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), -1)
    return np.where(first >= 0, (first + 1) * block_trials, cap)


class SystemScores(NamedTuple):
    """Chapters 5-6: every replication's score over all goals, with the rows of each system."""

    cap: int  # trials the metrics cover
    n_goals: int
    score: np.ndarray  # [rows] trials to 95% mean test success (cap where not reached: censored)
    final: np.ndarray  # [rows] final mean test success
    reached: np.ndarray  # [rows] bool: some test met 95% (a score of cap with reached: met at the last test)
    systems: list  # in the config's order
    idx: dict  # system -> its rows in the replication table


def system_scores(cfg, metrics: dict, table: list[dict], goals=None) -> SystemScores:
    """The scores of a run whose replication table has a "system" column (chapters 5 and 6, §4.4, §5.5),
    over `goals` (None: every goal); the final success is the mean over the same goals."""
    tps = cfg.protocol.trials_per_segment
    cap = trials_covered(metrics["test_success"], tps)
    n_goals = metrics["test_success"].shape[2]
    score, final, reached = trials_to_criterion(metrics["test_success"], range(n_goals) if goals is None else goals,
                                                tps, cap, cfg.protocol.test_trials_per_goal)
    systems = list(cfg.systems)
    return SystemScores(cap, n_goals, score, final, reached, systems,
                        {s: [i for i, r in enumerate(table) if r["system"] == s] for s in systems})
