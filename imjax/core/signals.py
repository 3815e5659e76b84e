"""Intrinsic-motivation signals: PE and PEI from a per-task ring buffer of errors (models.md §1.4)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from imjax.core import indexing

PEI_MODES = ("abs", "signed", "positive")


class ErrorHistory(NamedTuple):
    """The last 2T absolute prediction errors of each task's own attempts (ring buffer)."""

    errors: jnp.ndarray  # [n_tasks, 2T]
    count: jnp.ndarray  # attempts recorded per task [n_tasks] int32


def history_init(n_tasks: int, window: int) -> ErrorHistory:
    """Empty history for T = window (the buffer holds 2T attempts)."""
    return ErrorHistory(jnp.zeros((n_tasks, 2 * window), jnp.float32), jnp.zeros((n_tasks,), jnp.int32))


def history_push(h: ErrorHistory, k, error, gate=True) -> ErrorHistory:
    """Record attempt error e of task k (gate False: unchanged)."""
    size = h.errors.shape[1]
    pos = indexing.take(h.count, k) % size
    slot = (jnp.arange(size) == pos) & gate
    row = jnp.where(slot, error, indexing.take(h.errors, k))
    return ErrorHistory(indexing.set_at(h.errors, k, row), indexing.add_at(h.count, k, slot.any().astype(jnp.int32)))


def pei(h: ErrorHistory, k, mode) -> jnp.ndarray:
    """PEI of task k over its last 2T attempts (§1.4).

    signed = mean(|e| over attempts atm-2T+1..atm-T) - mean(|e| over atm-T+1..atm); mode 0 "abs"
    takes its absolute value, 1 "signed" keeps it, 2 "positive" is max(0, signed). 0 until the task
    has 2T recorded attempts. mode is an int (traced) indexing PEI_MODES.
    """
    size = h.errors.shape[1]
    window = size // 2
    count = indexing.take(h.count, k)
    ages = (count - 1 - jnp.arange(size)) % size  # 0 = newest
    newer = ages < window
    row = jnp.abs(indexing.take(h.errors, k))
    mean_new = jnp.sum(jnp.where(newer, row, 0.0)) / window
    mean_old = jnp.sum(jnp.where(newer, 0.0, row)) / window
    signed = mean_old - mean_new
    value = jnp.where(mode == 0, jnp.abs(signed), jnp.where(mode == 1, signed, jnp.maximum(signed, 0.0)))
    return jnp.where(count >= size, value, 0.0)


def competence_pe(reached, p) -> jnp.ndarray:
    """PE of a competence-based predictor: 1 - P if the goal was reached, 0 otherwise."""
    return jnp.where(reached, 1.0 - p, 0.0)
