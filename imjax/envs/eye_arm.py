"""The chapter-3 world (models.md §2.1): a 2-D eye and the 2-DoF arm of arm2d, a table with food (and,
in set-up 2, a distractor), and a mouth. Lengths in units, angles in degrees; pure functions of a
``EyeArmState`` that vmap over replications.

A step: the eye moves (clipped to the table), the grasp is taken or let go (a grasp needs the touch
sensor on before the step), the arm moves (joints clipped), held food moves with the hand, then the
trial ends when held food's centre is inside the mouth (eaten), when free food's centre is off the
table (fallen), or at the time-out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from imjax.envs import arm2d

CARRY_MODES = ("rigid", "snap")


@dataclass(frozen=True)
class EyeArmParams:
    """The world's fixed sizes (models.md §2.1; static: they shape the program)."""

    table: tuple[float, float, float, float] = (-7.0, 0.0, 0.0, 4.0)  # x0, x1, y0, y1
    food_radius: float = 0.15
    distractor: bool = False  # set-up 2: a distractor fixed at the table's centre
    distractor_radius: float = 0.2
    eye_max_step: float = 8.0  # |Δx|, |Δy| of the fovea per step
    retina_half: float = 7.0  # the retina: a 14 × 14 square centred on the fovea
    max_steps: int = 40
    start_candidates: int = 32  # rejection sampling of the trial start (a fixed count, traceable)

    @property
    def distractor_centre(self) -> tuple[float, float]:
        x0, x1, y0, y1 = self.table
        return ((x0 + x1) / 2, (y0 + y1) / 2)


# The [D] sizes of §2.1 that §2.5's sensitivity map varies, at their defaults (the one place they live)
HAND_RADIUS = 0.10  # the touch sensor: food within hand_radius + food_radius of the hand's centre
FOVEA_RADIUS = 0.0  # the fovea sensor, a point at e (§2.1): food overlaps it within its radius (0.15, distractor 0.2)
MOUTH = (-4.0, -3.0, -1.3, -0.7)  # x0, x1, y0, y1
CARRY = "rigid"  # held food keeps its offset to the hand ("rigid") or sits at its centre ("snap")


class Geometry(NamedTuple):
    """The [D] choices of §2.1 / §2.5 as traced arrays, so that a sensitivity sweep's variants share one
    program (a vmapped axis like any other number)."""

    hand_radius: jnp.ndarray  # []
    fovea_radius: jnp.ndarray  # []
    mouth: jnp.ndarray  # [4] x0, x1, y0, y1
    snap: jnp.ndarray  # [] bool: held food snaps to the hand's centre (else it keeps its offset)


def geometry(hand_radius: float = HAND_RADIUS, fovea_radius: float = FOVEA_RADIUS, mouth=MOUTH,
             carry: str = CARRY) -> Geometry:
    if carry not in CARRY_MODES:
        raise ValueError(f"carry: one of {CARRY_MODES}, got {carry!r}")
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return Geometry(f(hand_radius), f(fovea_radius), f(mouth), jnp.asarray(carry == "snap"))


def touch_distance(params: EyeArmParams, geom: Geometry) -> jnp.ndarray:
    return geom.hand_radius + params.food_radius


class EyeArmState(NamedTuple):
    q: jnp.ndarray  # [2] joint angles α, β (degrees)
    eye: jnp.ndarray  # [2] the fovea's centre e
    food: jnp.ndarray  # [2] the food's centre
    held: jnp.ndarray  # [] bool
    grip: jnp.ndarray  # [2] held food's offset from the hand's centre
    steps: jnp.ndarray  # [] int32 steps taken in the trial
    eaten: jnp.ndarray  # [] bool
    fallen: jnp.ndarray  # [] bool

    @property
    def done(self) -> jnp.ndarray:
        return self.eaten | self.fallen


class Sensors(NamedTuple):
    """What the controller and the predictors read (models.md §2.1-2.3)."""

    food_offset: jnp.ndarray  # [2] food − e
    food_seen: jnp.ndarray  # [] bool: the offset lies on the retina
    distractor_offset: jnp.ndarray  # [2] distractor − e (set-up 2; zeros otherwise)
    distractor_seen: jnp.ndarray
    hand_offset: jnp.ndarray  # [2] hand − e
    hand_seen: jnp.ndarray
    hand_minus_food: jnp.ndarray  # [2] the touch predictor's input
    fovea_food: jnp.ndarray  # [] bool
    fovea_distractor: jnp.ndarray  # [] bool (False in set-up 1)
    touch: jnp.ndarray  # [] bool


def _inside(p: jnp.ndarray, rect) -> jnp.ndarray:
    x0, x1, y0, y1 = (rect[i] for i in range(4))
    return (p[..., 0] >= x0) & (p[..., 0] <= x1) & (p[..., 1] >= y0) & (p[..., 1] <= y1)


def _on_retina(offset: jnp.ndarray, params: EyeArmParams) -> jnp.ndarray:
    return jnp.all(jnp.abs(offset) <= params.retina_half, axis=-1)


def _near(a: jnp.ndarray, b: jnp.ndarray, distance: float) -> jnp.ndarray:
    d = a - b
    return jnp.sum(d * d, axis=-1) <= distance * distance


def sensors(state: EyeArmState, params: EyeArmParams, geom: Geometry) -> Sensors:
    hand = arm2d.hand_position(state.q)
    food_offset = state.food - state.eye
    hand_offset = hand - state.eye
    if params.distractor:
        distractor = jnp.asarray(params.distractor_centre, jnp.float32)
        d_offset = distractor - state.eye
        d_seen = _on_retina(d_offset, params)
        d_fovea = _near(distractor, state.eye, geom.fovea_radius + params.distractor_radius)
    else:
        d_offset, d_seen, d_fovea = jnp.zeros(2), jnp.asarray(False), jnp.asarray(False)
    return Sensors(food_offset, _on_retina(food_offset, params), d_offset, d_seen, hand_offset,
                   _on_retina(hand_offset, params), hand - state.food,
                   _near(state.food, state.eye, geom.fovea_radius + params.food_radius), d_fovea,
                   _near(hand, state.food, touch_distance(params, geom)))


def _uniform_in(u: jnp.ndarray, rect) -> jnp.ndarray:
    x0, x1, y0, y1 = rect
    return jnp.stack([x0 + (x1 - x0) * u[..., 0], y0 + (y1 - y0) * u[..., 1]], axis=-1)


def _first(ok: jnp.ndarray, candidates: jnp.ndarray) -> jnp.ndarray:
    """The first candidate that satisfies ok (the last one if none does)."""
    return candidates[jnp.where(jnp.any(ok), jnp.argmax(ok), ok.shape[0] - 1)]


def reset(key: jax.Array, params: EyeArmParams, geom: Geometry) -> EyeArmState:
    """A trial's start (models.md §2.1): food uniform on the table; joint angles uniform over the joint box
    among those whose hand is on the table and does not touch the food; the eye uniform on the table
    among the positions that do not foveate the food (rejection sampling over start_candidates draws)."""
    k_food, k_arm, k_eye = jax.random.split(key, 3)
    food = _uniform_in(jax.random.uniform(k_food, (2,)), params.table)
    n = params.start_candidates
    q = arm2d.JOINT_LO + (arm2d.JOINT_HI - arm2d.JOINT_LO) * jax.random.uniform(k_arm, (n, 2))
    hand = arm2d.hand_position(q)
    q = _first(_inside(hand, params.table) & ~_near(hand, food, touch_distance(params, geom)), q)
    eyes = _uniform_in(jax.random.uniform(k_eye, (n, 2)), params.table)
    eye = _first(~_near(food, eyes, geom.fovea_radius + params.food_radius), eyes)
    false = jnp.asarray(False)
    return EyeArmState(q, eye, food, false, jnp.zeros(2), jnp.asarray(0, jnp.int32), false, false)


class Moved(NamedTuple):
    """What a step executed: the eye's displacement and the hand's (FK(q + Δq) − FK(q) after clipping),
    the predictors' planned displacements (models.md §2.3)."""

    eye: jnp.ndarray
    hand: jnp.ndarray


def _motion(state: EyeArmState, eye_delta, joint_delta, params: EyeArmParams):
    """The eye and the arm after a command (models.md §2.1): the eye moved by eye_delta clipped to
    ±eye_max_step, then to the table; the joints moved by joint_delta (degrees) within their limits ->
    (eye, q, hand before, hand after)."""
    x0, x1, y0, y1 = params.table
    eye_delta = jnp.clip(eye_delta, -params.eye_max_step, params.eye_max_step)
    eye = jnp.clip(state.eye + eye_delta, jnp.asarray([x0, y0]), jnp.asarray([x1, y1]))
    q = arm2d.move(state.q, joint_delta)
    return eye, q, arm2d.hand_position(state.q), arm2d.hand_position(q)


def moves(state: EyeArmState, eye_delta, joint_delta, params: EyeArmParams) -> Moved:
    """The eye's and the hand's displacements a command would make from `state` (step's, without the rest)."""
    eye, _, hand_before, hand = _motion(state, eye_delta, joint_delta, params)
    return Moved(eye - state.eye, hand - hand_before)


def step(state: EyeArmState, eye_delta: jnp.ndarray, joint_delta: jnp.ndarray, grasp: jnp.ndarray,
         params: EyeArmParams, geom: Geometry) -> tuple[EyeArmState, Moved]:
    """One step (models.md §2.1). eye_delta in units (clipped to ±eye_max_step), joint_delta in degrees,
    grasp the thresholded grasp output."""
    eye, q, hand_before, hand = _motion(state, eye_delta, joint_delta, params)
    touching = _near(hand_before, state.food, touch_distance(params, geom))
    grasp = jnp.asarray(grasp, bool)
    takes = grasp & ~state.held & touching
    held = grasp & (state.held | touching)
    grip_now = jnp.where(geom.snap, 0.0, state.food - hand_before)
    grip = jnp.where(takes, grip_now, state.grip)
    food = jnp.where(held, hand + grip, state.food)
    eaten = held & _inside(food, geom.mouth)
    fallen = ~held & ~_inside(food, params.table)
    new = EyeArmState(q, eye, food, held, grip, state.steps + 1, eaten, fallen)
    return new, Moved(eye - state.eye, hand - hand_before)


def timed_out(state: EyeArmState, params: EyeArmParams) -> jnp.ndarray:
    return state.steps >= params.max_steps
