"""Scores: trials to reach a success criterion (models.md §3.5, §4.4)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def trials_to_criterion(test_success: np.ndarray, tasks, trials_per_segment: int, cap: int,
                        threshold: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """test_success [reps, tests, n_tasks] -> (score [reps], final mean success [reps]).

    The score is the trial count of the first test whose mean success over `tasks` is ≥ threshold;
    a replication that never gets there scores `cap` (its final mean success is returned too).
    """
    mean = test_success[:, :, list(tasks)].mean(axis=2)
    hit = mean >= threshold - 1e-9
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), -1)
    score = np.where(first >= 0, (first + 1) * trials_per_segment, cap)
    return score.astype(np.int64), mean[:, -1]


def reached_criterion(score: np.ndarray, final: np.ndarray, cap: int, threshold: float = 0.95) -> np.ndarray:
    """Which replications met the criterion at some test (from trials_to_criterion's outputs): a score
    under the cap, or a final mean success at the threshold (met first at the last test, scored `cap`)."""
    return (score < cap) | (final >= threshold - 1e-9)


def trials_covered(test_success: np.ndarray, trials_per_segment: int) -> int:
    """Trials per replication that metrics with a test after each segment cover ([reps, tests, ...]):
    the config's total once a run is complete, less for a partial run."""
    return test_success.shape[1] * trials_per_segment


def trials_to_threshold(successes: np.ndarray, block_trials: int, threshold: float, cap: int) -> np.ndarray:
    """successes [rows, blocks] (training successes per block of block_trials trials) -> trials at the end
    of the first block whose success rate is ≥ threshold (cap if none): the calibration's score (§3.1)."""
    rate = successes / block_trials
    hit = rate >= threshold
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), -1)
    return np.where(first >= 0, (first + 1) * block_trials, cap)


class SystemScores(NamedTuple):
    """Chapters 5-6: every replication's score over all goals, with the rows of each system."""

    cap: int  # trials the metrics cover
    n_goals: int
    score: np.ndarray  # [rows] trials to 95% mean test success (cap: never)
    final: np.ndarray  # [rows] final mean test success
    systems: list  # in the config's order
    idx: dict  # system -> its rows in the replication table


def system_scores(cfg, metrics: dict, table: list[dict], goals=None) -> SystemScores:
    """The scores of a run whose replication table has a "system" column (chapters 5 and 6, §4.4, §5.5),
    over `goals` (None: every goal); the final success is the mean over the same goals."""
    tps = cfg.protocol.trials_per_segment
    cap = trials_covered(metrics["test_success"], tps)
    n_goals = metrics["test_success"].shape[2]
    score, final = trials_to_criterion(metrics["test_success"], range(n_goals) if goals is None else goals, tps, cap)
    systems = list(cfg.systems)
    return SystemScores(cap, n_goals, score, final, systems,
                        {s: [i for i, r in enumerate(table) if r["system"] == s] for s in systems})
