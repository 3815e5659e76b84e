"""What an experiment hands the engine (DESIGN.md layer 4 -> 5)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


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
