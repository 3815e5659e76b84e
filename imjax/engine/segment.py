"""The segment every experiment runs (README.md, "Layout"): reset the block, train every replication
of every group until it has done its trials, then test each replication, vmapped.

A group's system is anything with the methods of ``GroupSystem`` (pure functions of one
replication; this module vmaps them over the group's replications), and a replication's state is
a NamedTuple with the fields of ``SegmentState``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import jax
import jax.numpy as jnp

from imjax.core.replications import REPLICATIONS


class SegmentState(Protocol):
    """The fields the engine reads and resets in a replication's state (a NamedTuple)."""

    trials_done: jax.Array  # int32: trials finished in the current segment; the step idles at trials_per_segment
    test_key: jax.Array  # raw key data, fixed: the segment's test key is fold_in(test_key, segment index)
    block: Any  # the segment's record of training (reset at the segment's start; its metrics)

    def _replace(self, **changes) -> SegmentState: ...


class GroupSystem(Protocol):
    """What the engine needs of the system a group of replications shares (one replication each)."""

    def init(self, key: jax.Array, inputs: Any) -> SegmentState:
        """A fresh replication from its key and its inputs (the traced numbers of its row)."""

    def block_init(self) -> Any:
        """An empty training record of one segment."""

    def train_step(self, state: SegmentState, inputs: Any, trials_per_segment: int) -> SegmentState:
        """One step with learning and auto-reset; unchanged once trials_done reaches trials_per_segment."""

    def segment_metrics(self, state: SegmentState) -> dict[str, jax.Array]:
        """The training metrics of the segment just run, from the state at its end."""

    def test(self, state: SegmentState, key: jax.Array, inputs: Any, trials: int) -> jax.Array:
        """Test success (learning off) with `trials` test trials per task or goal."""


def pad_rows(tree, n_rows: int, multiple: int):
    """Every array of tree (leading axis n_rows) padded to a multiple of `multiple` rows with copies of
    row 0 (the caller drops them from the outputs)."""
    pad = (-n_rows) % multiple
    if pad == 0:
        return tree
    return jax.tree.map(lambda a: jnp.concatenate([a, jnp.repeat(a[:1], pad, axis=0)]), tree)


def train_until_done(states: dict, step, trials_per_segment: int, steps_per_iteration: int = 1) -> dict:
    """One while_loop over all groups: step(states) -> states until every replication of every group
    has finished trials_per_segment trials (a finished replication idles, unchanged, inside step).

    steps_per_iteration > 1 unrolls that many steps per loop iteration.
    """

    def cond(c):
        return jnp.any(jnp.stack([jnp.any(s.trials_done < trials_per_segment) for s in c.values()]))

    def body(c):
        for _ in range(steps_per_iteration):
            c = step(c)
        return c

    return jax.lax.while_loop(cond, body, states)


def segment_test_keys(test_key_data: jnp.ndarray, segment_index) -> jax.Array:
    """Keys of a segment's tests, one per replication: fold_in(test key, segment index)."""
    return jax.vmap(lambda kd: jax.random.fold_in(jax.random.wrap_key_data(kd), segment_index))(test_key_data)


Trainer = Callable[[dict, dict], dict]  # (states, inputs) -> states: a segment's training of every group


def reset_block(system: GroupSystem, st):
    """A group's batched state at a segment's start: no trials done, an empty block."""
    return st._replace(trials_done=jnp.zeros_like(st.trials_done),
                       block=jax.vmap(lambda _: system.block_init())(st.trials_done))


def train_group_step(system: GroupSystem, st, inputs, trials_per_segment: int):
    """One training step of every replication of a group (train_step vmapped under the REPLICATIONS axis)."""
    return jax.vmap(system.train_step, in_axes=(0, 0, None), axis_name=REPLICATIONS)(st, inputs, trials_per_segment)


def train_groups(systems: dict[str, GroupSystem], states: dict, inputs: dict, trials_per_segment: int,
                 steps_per_iteration: int = 1) -> dict:
    """A segment's training of the groups in `states`: their replications step together in one while_loop
    until all have done their trials_per_segment trials."""

    def step(c):
        return {g: train_group_step(systems[g], s, inputs[g], trials_per_segment) for g, s in c.items()}

    return train_until_done(states, step, trials_per_segment, steps_per_iteration)


def make_segment_fn(systems: dict[str, GroupSystem], trials_per_segment: int, test_trials: int,
                    steps_per_iteration: int = 1, trainer: Trainer | None = None):
    """segment(states, inputs, segment_index) -> (states, metrics), states / inputs / metrics being
    dicts group -> batched pytrees (replication axis first).

    Every group's replications step together in one while_loop until all have done their
    trials_per_segment trials (``steps_per_iteration`` steps per iteration), unless ``trainer``
    trains the groups its own way (e.g. one GPU kernel per group); then the metrics of each group,
    and its test (test_trials > 0) under the key fold_in(test_key, segment_index).
    """

    def segment(states, inputs, segment_index):
        states = {g: reset_block(systems[g], s) for g, s in states.items()}
        if trainer is not None:
            states = trainer(states, inputs)
        else:
            states = train_groups(systems, states, inputs, trials_per_segment, steps_per_iteration)
        metrics = {}
        for g, s in states.items():
            m = jax.vmap(systems[g].segment_metrics)(s)
            if test_trials > 0:
                m["test_success"] = jax.vmap(systems[g].test, in_axes=(0, 0, 0, None))(
                    s, segment_test_keys(s.test_key, segment_index), inputs[g], test_trials)
            metrics[g] = m
        return states, metrics

    return segment
