"""The chapter-3 controller's pieces (models.md §2.2-2.3): the input codings of the eye and arm
sub-controllers, the fovea and touch event predictors trained by TD, and the reinforcement of each
condition. Pure functions of arrays; the trial loop that joins them to envs/eye_arm.py builds on these.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from imjax.core import rbf
from imjax.envs import arm2d

TOUCH_FLAG_MODES = ("copies", "rbf")  # [D] §2.2: the flag selects a grid copy, or is one more RBF dimension
OFF_RETINA_MODES = ("zero", "clip")  # [D] §2.1: the arm's input when the hand is off the retina
CONDITIONS = ("intrinsic", "extrinsic", "subtasks")

OFFSET_GRID = rbf.RBFGrid((-7.0, -7.0), (7.0, 7.0), (7, 7))  # an object's offset from the fovea (§2.2)
ANGLE_GRID = rbf.RBFGrid((arm2d.JOINT_LO,) * 2, (arm2d.JOINT_HI,) * 2, (7, 7))  # (α, β)
FLAG_GRID = rbf.RBFGrid((0.0,), (1.0,), (2,))  # the touch flag as an RBF dimension, centres {0, 1}
# one grid per axis of the event predictors (§2.3): (offset, planned displacement)
EVENT_GRID = rbf.RBFGrid((-7.0, -25.0), (7.0, 25.0), (35, 35))
EVENT_FEATURES = 2 * EVENT_GRID.n_units


def flag_weights(flag: jnp.ndarray, mode: str) -> jnp.ndarray:
    """[2] weights of a grid's two copies: (1 − f, f) ("copies": only the selected copy is active) or the
    RBF activations of f over the centres {0, 1} ("rbf")."""
    f = jnp.asarray(flag, jnp.float32)
    if mode == "copies":
        return jnp.stack([1.0 - f, f])
    return rbf.activations(FLAG_GRID, f[None])


def with_flag(features: jnp.ndarray, flag, mode: str) -> jnp.ndarray:
    """The grid × binary flag coding (models.md §1.1): the features twice, weighted by flag_weights."""
    w = flag_weights(flag, mode)
    return jnp.concatenate([w[0] * features, w[1] * features])


def seen_features(offset: jnp.ndarray, seen: jnp.ndarray) -> jnp.ndarray:
    """An object's offset on the 7 × 7 retina grid; zeros when it is not on the retina (§2.2)."""
    return rbf.activations(OFFSET_GRID, offset) * seen.astype(jnp.float32)


def eye_features(sens, touch_flag: str, distractor: bool) -> jnp.ndarray:
    """The eye's input (§2.2): the food's offset grid × touch flag (98 units); set-up 2 adds the
    distractor's (196)."""
    parts = [with_flag(seen_features(sens.food_offset, sens.food_seen), sens.touch, touch_flag)]
    if distractor:
        parts.append(with_flag(seen_features(sens.distractor_offset, sens.distractor_seen), sens.touch, touch_flag))
    return jnp.concatenate(parts)


def arm_features(q: jnp.ndarray, sens, touch_flag: str, off_retina: str) -> jnp.ndarray:
    """The arm's input (§2.2): (α, β) on 7 × 7 × the hand's offset from the fovea on 7 × 7 × touch flag
    (4,802 units). Hand off the retina: every unit 0 ("zero") or the offset clipped to the retina
    ("clip": the grid clips its inputs)."""
    joint = (rbf.activations(ANGLE_GRID, q)[:, None] * rbf.activations(OFFSET_GRID, sens.hand_offset)[None, :]).reshape(-1)
    if off_retina == "zero":
        joint = joint * sens.hand_seen.astype(jnp.float32)
    return with_flag(joint, sens.touch, touch_flag)


def event_features(offset: jnp.ndarray, planned: jnp.ndarray) -> jnp.ndarray:
    """An event predictor's input (§2.3): (offset x, planned Δx) and (offset y, planned Δy) on two 35 × 35
    grids (2,450 units)."""
    return jnp.concatenate([rbf.activations(EVENT_GRID, jnp.stack([offset[0], planned[0]])),
                            rbf.activations(EVENT_GRID, jnp.stack([offset[1], planned[1]]))])


def event_prediction(w: jnp.ndarray, b: jnp.ndarray, feat: jnp.ndarray) -> jnp.ndarray:
    """P = σ(b + w · a): the predicted activation of a sensor after the step (weights 0: P = 0.5 [D])."""
    return jax.nn.sigmoid(b + jnp.dot(w, feat))


def event_td_update(w, b, feat_prev, achieved, p_next, p_prev, terminal, gamma, lr):
    """δ_p = A_t + γ_p P_t − P_{t−1} (P_t = 0 when a world event ended the trial), Δw = η_p δ_p a_{t−1},
    the bias with input 1 [D] (§2.3); returns (w, b, δ_p)."""
    delta = jnp.asarray(achieved, jnp.float32) + gamma * jnp.where(terminal, 0.0, p_next) - p_prev
    return w + lr * delta * feat_prev, b + lr * delta, delta


def intrinsic(achieved, prediction) -> jnp.ndarray:
    """R = max(0, A − P): the sensor's activation after the step less its prediction made before (§2.3)."""
    return jnp.maximum(0.0, jnp.asarray(achieved, jnp.float32) - prediction)


def reinforcement(condition: str, eaten, reward_eat, events, predictions, grasp, grasp_cost) -> jnp.ndarray:
    """R of one transition (§2.3-2.4). events [n] sensor activations after the step (fovea on food, [fovea
    on the distractor,] touch), predictions [n] made before it. intrinsic: Re + Σ max(0, A − P) − cost;
    sub-tasks: the same with P ≡ 0; extrinsic: Re − cost."""
    base = reward_eat * jnp.asarray(eaten, jnp.float32) - grasp_cost * jnp.asarray(grasp, jnp.float32)
    if condition == "extrinsic":
        return base
    p = jnp.zeros_like(predictions) if condition == "subtasks" else predictions
    return base + jnp.sum(intrinsic(events, p))

