"""What an experiment hands the engine: a ``Plan``, built by ``grouped_plan`` from a replication table."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from imjax.engine.segment import GroupSystem, Trainer, make_segment_fn


@dataclass
class Plan:
    """A batched experiment, ready to run segment by segment.

    groups: group name -> indices (into ``table``) of its replications; every array of a group's
    state, inputs and metrics has that group's replication axis first.
    init_fn(*init_args) -> state; segment_fn(state, inputs, segment_index) -> (state, metrics),
    both pure; state, inputs, metrics are dicts group -> pytree.
    engine: how the segments run (e.g. step kernel, grouping), recorded in the run's manifest.
    """

    name: str
    n_segments: int
    trials_per_segment: int
    groups: dict[str, list[int]]
    n_rows: int
    init_fn: Callable[..., Any]
    init_args: tuple
    inputs: Any
    segment_fn: Callable[..., Any]
    table: list[dict]
    engine: dict = field(default_factory=dict)


class RunPolicy(NamedTuple):
    """How the engine runs an experiment's plan: a checkpoint every checkpoint_every segments; an early
    stop when should_stop(metrics so far) is true (the run then counts as finished)."""

    checkpoint_every: int
    should_stop: Callable[[dict], bool] | None = None


def _stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def grouped_plan(name: str, table: list[dict], *, group_of: Callable[[dict], str],
                 system_of: Callable[[str, list[dict]], GroupSystem], inputs_of: Callable[[dict], Any],
                 key_of: Callable[[dict], jax.Array], n_segments: int, trials_per_segment: int, test_trials: int,
                 steps_per_iteration: int = 1, trainer_of: Callable[[dict[str, GroupSystem]], Trainer] | None = None,
                 engine: dict | None = None) -> Plan:
    """The plan of a replication table: rows grouped by ``group_of(row)``, each group sharing the system
    ``system_of(group, its rows)``; a replication starts from ``system.init(key_of(row), inputs_of(row))``
    and runs the engine's segment (``segment.make_segment_fn``; ``trainer_of(systems)``, if given,
    trains the groups instead of the shared while_loop).
    """
    groups: dict[str, list[int]] = {}
    for i, row in enumerate(table):
        groups.setdefault(group_of(row), []).append(i)
    systems = {g: system_of(g, [table[i] for i in idx]) for g, idx in groups.items()}
    inputs = {g: _stack([inputs_of(table[i]) for i in idx]) for g, idx in groups.items()}
    keys = {g: jnp.stack([jax.random.key_data(key_of(table[i])) for i in idx]) for g, idx in groups.items()}

    def init_state(inputs_, keys_):
        return {g: jax.vmap(lambda kd, inp, s=systems[g]: s.init(jax.random.wrap_key_data(kd), inp))(keys_[g], inputs_[g])
                for g in inputs_}

    trainer = trainer_of(systems) if trainer_of is not None else None
    return Plan(name=name, n_segments=n_segments, trials_per_segment=trials_per_segment, groups=groups,
                n_rows=len(table), init_fn=init_state, init_args=(inputs, keys), inputs=inputs,
                segment_fn=make_segment_fn(systems, trials_per_segment, test_trials, steps_per_iteration, trainer),
                table=table, engine=dict(engine or {}))
