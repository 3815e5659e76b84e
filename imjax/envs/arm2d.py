"""The 2-DoF planar arm of chapters 3-4 (models.md §2.1, §3.1).

Shoulder at (0, 0), two segments of 4 units; shoulder angle α ∈ [0°, 180°] from +x, elbow angle
β ∈ [0°, 180°] relative to the upper arm. Angles are kept in degrees.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

SEGMENT_LENGTH = 4.0
JOINT_LO = 0.0
JOINT_HI = 180.0


class ObjectLayout(NamedTuple):
    """Circular objects (tasks) on the plane: centres [n_objects, 2], common radius []."""

    centres: jnp.ndarray
    radius: jnp.ndarray


def hand_xy(alpha, beta):
    """hand = 4 (cos α, sin α) + 4 (cos(α+β), sin(α+β)) with (α, β) in degrees as separate values (scalars
    or arrays of one shape) -> (x, y); the kernels call it so that no [..., 2] array is sliced."""
    a = jnp.deg2rad(alpha)
    ab = a + jnp.deg2rad(beta)
    return SEGMENT_LENGTH * (jnp.cos(a) + jnp.cos(ab)), SEGMENT_LENGTH * (jnp.sin(a) + jnp.sin(ab))


REACH_GRID_DEG = 0.5  # joint-angle step of reach_gap's grid


def reach_gap(centres: np.ndarray) -> np.ndarray:
    """[n] distance from each centre [n, 2] to the nearest hand position of a grid of the joint box (every
    REACH_GRID_DEG degrees), less the most by which the grid can miss a reachable point (half a step of
    each joint: 8 × Δα/2 + 4 × Δβ/2 in radians): an object of radius r is out of reach where this exceeds r."""
    q = np.deg2rad(np.arange(JOINT_LO, JOINT_HI + REACH_GRID_DEG / 2, REACH_GRID_DEG))
    a, b = np.meshgrid(q, q, indexing="ij")
    hand = SEGMENT_LENGTH * np.stack([np.cos(a) + np.cos(a + b), np.sin(a) + np.sin(a + b)], axis=-1).reshape(-1, 2)
    miss = (2 * SEGMENT_LENGTH + SEGMENT_LENGTH) * np.deg2rad(REACH_GRID_DEG) / 2
    return np.array([np.sqrt(((hand - c) ** 2).sum(axis=1).min()) for c in np.asarray(centres, float)]) - miss


def hand_position(q_deg: jnp.ndarray) -> jnp.ndarray:
    """hand_xy of q_deg = (α, β) in degrees -> [2]."""
    return jnp.stack(hand_xy(q_deg[..., 0], q_deg[..., 1]), axis=-1)


def command_to_delta(command: jnp.ndarray, max_delta: float) -> jnp.ndarray:
    """Linear remap of a [0, 1] command to a joint displacement in [-max_delta, max_delta] degrees."""
    return (2.0 * command - 1.0) * max_delta


def move(q_deg: jnp.ndarray, delta_deg: jnp.ndarray) -> jnp.ndarray:
    """q ← clip(q + Δq, joint limits)."""
    return jnp.clip(q_deg + delta_deg, JOINT_LO, JOINT_HI)


def touches(q_deg: jnp.ndarray, centre: jnp.ndarray, radius) -> jnp.ndarray:
    """True when the hand (a point) lies inside the circular object [D]."""
    d = hand_position(q_deg) - centre
    return jnp.sum(d * d, axis=-1) <= radius * radius


def start_from_uniform(u: jnp.ndarray, centre: jnp.ndarray, radius) -> jnp.ndarray:
    """A random joint configuration whose hand does not touch the object (§3.1 [D]).

    u: [n_candidates, 2] U[0, 1) samples -> candidates uniform over the joint box; the first that
    does not touch is taken (rejection sampling with a fixed count, traceable). With objects of
    radius ~1 the chance that all 16 touch is negligible; if it happens the last one is used.
    """
    cand = JOINT_LO + (JOINT_HI - JOINT_LO) * u
    ok = ~touches(cand, centre, radius)
    idx = jnp.where(jnp.any(ok), jnp.argmax(ok), u.shape[0] - 1)
    return cand[idx]


def random_start(key: jax.Array, centre: jnp.ndarray, radius, n_candidates: int = 16) -> jnp.ndarray:
    """start_from_uniform with its samples drawn from key."""
    return start_from_uniform(jax.random.uniform(key, (n_candidates, 2)), centre, radius)
