"""GRAIL's level 1 (models.md §5.2-5.3): goals formed from events and matched against them, as pure
functions of a ``GoalMemory`` that vmap over replications.

An event map (the 80 × 60 pixels that changed, flattened to 4,800) reaches two layers:
- IR-V, a winner-take-all network of ``n_goals`` units: weights w_ji (goal unit j, pixel i) start
  U[0, 0.1], each pixel's outgoing weights L2-normalised [D]; input = the map L2-normalised [D];
  activation = weighted sum, the winner = the largest; only the winner learns, Δw = 0.3 x, then its
  incoming weights are L2-normalised [D];
- ER-M, one unit per pixel: the map arrives one-to-one with weight 0.7, plus v_gj from IR-V unit g.
  v starts at 0, learns by a Hebbian rule with decay and post-synaptic gating,
  Δv_gj = 0.08 x_j (x_g − 1/n_goals) (x_g = 1 for the winner, else 0; x_j = 0.7 × the normalised map
  + v_winner,j during learning [D]), clipped to [0, 0.3].
Goal g is formed once max_j v_gj reaches 0.25 (so that 0.25 + 0.7 = 0.95 can be reached); selected, it
is matched when some ER-M unit, v_gj + 0.7 × the binary map, exceeds 0.95.

A memory of n_goals rows may hold a network of fewer units (``GoalMemory.active``: GRAIL4G's 4 inside a
group of 10-unit systems, §5.4): the other rows start at 0, never win and never learn, and n_goals above
is the number of active units, so that it learns as a network of its own size would.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

N_GOALS = 10  # IR-V units (§5.2)
W_INIT = 0.1  # w_ji ~ U[0, W_INIT] before normalisation
WTA_LR = 0.3  # Δw = WTA_LR x for the winner
MAP_WEIGHT = 0.7  # the event map -> ER-M, one-to-one
HEBB_LR = 0.08  # Δv_gj = HEBB_LR x_j (x_g − 1/n_goals)
V_MAX = 0.3  # v clipped to [0, V_MAX]
FORMATION_THRESHOLD = 0.25  # goal formed: max_j v_gj ≥ this
MATCH_THRESHOLD = 0.95  # goal matched: some ER-M unit > this


class GoalMemory(NamedTuple):
    w: jnp.ndarray  # [n_goals, n_pixels] IR-V weights
    v: jnp.ndarray  # [n_goals, n_pixels] IR-V -> ER-M weights
    active: jnp.ndarray  # [n_goals] bool: the network's units (the rest is padding, see the module's docstring)


def _l2(x: jnp.ndarray, axis: int = -1) -> jnp.ndarray:
    """x / ||x|| along an axis (a zero vector stays zero)."""
    n = jnp.sqrt(jnp.sum(x * x, axis=axis, keepdims=True))
    return x / jnp.where(n > 0, n, 1.0)


def init(key: jax.Array, n_pixels: int, n_goals: int = N_GOALS, active=None) -> GoalMemory:
    """w ~ U[0, W_INIT], each pixel's outgoing weights (to the active units) L2-normalised [D]; v = 0 (§5.2).
    active: [n_goals] bool, the network's units (default: all); the others' rows are 0."""
    active = jnp.ones(n_goals, bool) if active is None else jnp.asarray(active, bool)
    w = jnp.where(active[:, None], jax.random.uniform(key, (n_goals, n_pixels), minval=0.0, maxval=W_INIT), 0.0)
    return GoalMemory(_l2(w, axis=0), jnp.zeros((n_goals, n_pixels), jnp.float32), active)


def normalised(event_map: jnp.ndarray) -> jnp.ndarray:
    """The IR-V input: the (flattened) binary event map, L2-normalised [D]."""
    return _l2(jnp.asarray(event_map, jnp.float32).reshape(-1))


def _winner_of(mem: GoalMemory, x: jnp.ndarray) -> jnp.ndarray:
    return jnp.argmax(jnp.where(mem.active, mem.w @ x, -jnp.inf)).astype(jnp.int32)


def winner(mem: GoalMemory, event_map: jnp.ndarray) -> jnp.ndarray:
    """The active IR-V unit with the largest weighted sum of the normalised map (int32)."""
    return _winner_of(mem, normalised(event_map))


def learn(mem: GoalMemory, event_map: jnp.ndarray, gate=True) -> tuple[GoalMemory, jnp.ndarray]:
    """One presentation of an event (§5.2): the winner's weights move towards the map and are normalised;
    v learns by the gated Hebbian rule with x_j = 0.7 × the normalised map + v_winner,j. gate False (no
    event this step) leaves the memory unchanged. Returns (memory, winner)."""
    x = normalised(event_map)
    g = _winner_of(mem, x)
    is_winner = jnp.arange(mem.w.shape[0]) == g
    w = jnp.where(is_winner[:, None], _l2(mem.w + WTA_LR * x[None, :]), mem.w)
    post = MAP_WEIGHT * x + mem.v[g]  # the ER-M activation during learning [D]
    pre = is_winner.astype(jnp.float32) - 1.0 / jnp.sum(mem.active)  # 1/n_goals of the active units
    v = jnp.clip(mem.v + HEBB_LR * pre[:, None] * post[None, :], 0.0, V_MAX)
    new = GoalMemory(w, v, mem.active)
    return jax.tree.map(lambda a, b: jnp.where(gate, a, b), new, mem), g


def _reaches_formation(v_rows: jnp.ndarray) -> jnp.ndarray:
    return jnp.max(v_rows, axis=-1) >= FORMATION_THRESHOLD


def formed(mem: GoalMemory) -> jnp.ndarray:
    """[n_goals] bool: goal g can reach the formation threshold (max_j v_gj ≥ 0.25, §5.2)."""
    return _reaches_formation(mem.v)


def goal_formed(mem: GoalMemory, goal) -> jnp.ndarray:
    """formed(mem)[goal], reading goal's row only (a training step asks it of the selected goal)."""
    return _reaches_formation(mem.v[goal])


def erm_activation(mem: GoalMemory, goal, event_map: jnp.ndarray) -> jnp.ndarray:
    """[n_pixels] the ER-M with goal unit `goal` active: v_goal + 0.7 × the binary map (§5.3)."""
    return mem.v[goal] + MAP_WEIGHT * jnp.asarray(event_map, jnp.float32).reshape(-1)


def matched(mem: GoalMemory, goal, event_map: jnp.ndarray) -> jnp.ndarray:
    """The goal-matching signal (§5.3): some ER-M unit exceeds 0.95 with the selected goal active."""
    return jnp.any(erm_activation(mem, goal, event_map) > MATCH_THRESHOLD)
