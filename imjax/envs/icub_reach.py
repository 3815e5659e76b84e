"""The chapter-5/6 world: the reduced iCub's two arms reaching spheres, batched with MJX (models.md §4.1, §5.1).

State per replication: the 8 arm joint angles q and velocities v (right arm 0-3, left arm 4-7).
Spheres: any number (``WorldParams.sphere_centres``), each with a schedule (``SphereSchedule``: when it
appears, from when a touch lights it, with what probability, for how many touches) and a state
(``SphereState``: present, lit, times lit); chapter 5 uses touches only, chapter 6 the lighting.
Kinematic backend (default): each 0.05 s control step the velocity follows the command,
v ← v + (Δt/τ_v)(v_cmd − v), then q ← clip(q + v Δt, limits) with v = 0 at a limit, and
``mjx.kinematics`` gives the fingertips. Dynamic backend (option): ``mjx.step`` with the model's
velocity actuators (ctrl = v_cmd) for Δt / timestep substeps. Touch = fingertip inside a sphere.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import io
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

# MJX prints "Failed to import warp" where its optional warp backend is absent: not ours to show
with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx

from imjax.robots import icub_arms, icub_fk

N_ARM_JOINTS = 4
# [D] 4 spheres (radius 4 cm) in front of the chest, two on each side of the sagittal plane y = 0,
# each reachable by both arms (tests/test_icub_world.py finds a touching configuration per arm)
SPHERE_CENTRES = ((-0.27, 0.05, 0.30), (-0.30, 0.05, 0.12), (-0.27, -0.05, 0.30), (-0.30, -0.05, 0.12))
# [D] layout B (issue 16): the 4 spheres the layout rule (analysis/ch5_calibration.layout_rule) chose from the
# per-arm calibration on the learned actor biases (results/ch5/variants/learned_biases/ch5_calibration/layout.json):
# the opposite arm learns spheres 1, 2 and 4 faster, the same-side arm sphere 3 (tests/test_committed_results.py
# checks the two agree); chapter 6's default, kept when the calibration's rerun on the new defaults picked layout C
# (configs/ch5_full_layout_c.toml; docs/decisions.md, "Chapter 5's calibration rerun")
CALIBRATED_SPHERE_CENTRES = ((-0.36, 0.05, 0.28), (-0.36, 0.10, 0.10), (-0.30, -0.10, 0.22), (-0.36, -0.10, 0.10))
SPHERE_RADIUS = 0.04
RIGHT, LEFT = 0, 1
ARM_NAMES = ("right", "left")


@functools.cache
def reach_bounds() -> tuple[tuple[tuple[float, float, float], float], ...]:
    """Per arm (right, left): its first joint's anchor (root frame, m) and an upper bound on how far its
    index fingertip gets from it, the sum of the distances along the chain anchor → anchor → fingertip
    (each is fixed in its joint's body and a rotation keeps it: the triangle inequality), from the model."""
    model = icub_arms.load_model(fuse_static=True)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    out = []
    for side in icub_arms.SIDES:
        joints = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{side}_{j}") for j in icub_arms.ARM_JOINTS]
        tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{side}_index_tip")
        points = [data.xanchor[j] for j in joints] + [data.site_xpos[tip]]
        reach = sum(float(np.linalg.norm(b - a)) for a, b in zip(points, points[1:]))
        out.append((tuple(float(x) for x in points[0]), reach))
    return tuple(out)


def out_of_reach(centres, radius: float) -> list[int]:
    """The spheres (indices) that no fingertip can get inside: farther than reach_bounds + radius from both
    arms' first joints."""
    bounds = reach_bounds()
    return [k for k, c in enumerate(centres)
            if all(np.linalg.norm(np.subtract(c, anchor)) > reach + radius for anchor, reach in bounds)]


def same_side_arm(centre) -> int:
    """The arm on a sphere's side of the sagittal plane y = 0 (y points to the robot's right): the CS's
    fixed goal → arm map (§4.3)."""
    return RIGHT if centre[1] >= 0 else LEFT


class SphereSchedule(NamedTuple):
    """What each sphere does over a run (§5.5); one entry per sphere, default: always there, lit by every
    touch. appears_at: the trial from which it is present (touchable, visible); active_from: the trial
    from which a touch lights it; light_probability: a touch lights it with this probability;
    light_limit: it lights only on its first K lightings (0: no limit). Tuples in a world's config; arrays
    [n] where a replication keeps its own (systems/grail.EventMemory.schedule)."""

    appears_at: tuple[int, ...]
    active_from: tuple[int, ...]
    light_probability: tuple[float, ...]
    light_limit: tuple[int, ...]

    @classmethod
    def always(cls, n: int) -> SphereSchedule:
        return cls((0,) * n, (0,) * n, (1.0,) * n, (0,) * n)


class SphereState(NamedTuple):
    present: jnp.ndarray  # [n] bool: there at this trial (appears_at reached)
    lit: jnp.ndarray  # [n] bool: lit by a touch at this step
    lit_count: jnp.ndarray  # [n] int32: times lit so far


def spheres_init(n: int) -> SphereState:
    return SphereState(jnp.ones((n,), bool), jnp.zeros((n,), bool), jnp.zeros((n,), jnp.int32))


def spheres_at_trial(state: SphereState, schedule: SphereSchedule, trial) -> SphereState:
    """The spheres present at training trial `trial` (counted from the run's start), none lit."""
    return state._replace(present=trial >= jnp.asarray(schedule.appears_at, jnp.int32),
                          lit=jnp.zeros_like(state.lit))


def light_spheres(state: SphereState, schedule: SphereSchedule, touched, u, trial) -> SphereState:
    """The spheres a touch lights at this step: touched [n] (a fingertip inside it), present, active since
    active_from, drawn with light_probability (u [n] uniform in [0, 1)), and under its light_limit."""
    limit = jnp.asarray(schedule.light_limit, jnp.int32)
    lit = (touched & state.present & (trial >= jnp.asarray(schedule.active_from, jnp.int32))
           & (u < jnp.asarray(schedule.light_probability, jnp.float32))
           & ((limit == 0) | (state.lit_count < limit)))
    return state._replace(lit=lit, lit_count=state.lit_count + lit.astype(jnp.int32))


KINEMATICS = ("mjx", "closed_form")  # how the fingertips are computed (WorldParams.kinematics)
# where the dynamic backend keeps the joints in range (WorldParams.dynamic_limits): the model's joint-limit
# constraints in mjx.step's solver (the MJCF as compiled), or out of the solver (mjDSBL_LIMIT), the control
# step's clip at the limits alone holding the arm in range (an option with its own trajectories; issue 43)
DYNAMIC_LIMITS = ("solver", "clip")


@dataclass(frozen=True)
class WorldParams:
    """Numbers of the chapter-5 world (static)."""

    dt: float = 0.05  # control step (s)
    tau_v: float = 0.15  # velocity response time constant (s) [D]
    max_velocity: float = 1.0  # rad/s: command 0 → -1, 1 → +1 [D]
    backend: str = "kinematic"  # or "dynamic"
    kinematics: str = "mjx"  # the fingertips by mjx.kinematics, or "closed_form" (robots/icub_fk.py, an option)
    dynamic_limits: str = "solver"  # DYNAMIC_LIMITS: the dynamic backend's joint limits in the solver or clipped
    sphere_centres: tuple = SPHERE_CENTRES
    sphere_radius: float = SPHERE_RADIUS
    sphere_schedule: SphereSchedule | None = None  # None: SphereSchedule.always (every sphere, every touch)

    def __post_init__(self):
        if self.backend not in ("kinematic", "dynamic"):
            raise ValueError(f"backend must be 'kinematic' or 'dynamic', got {self.backend!r}")
        if self.kinematics not in KINEMATICS:
            raise ValueError(f"kinematics must be one of {KINEMATICS}, got {self.kinematics!r}")
        if self.dynamic_limits not in DYNAMIC_LIMITS:
            raise ValueError(f"dynamic_limits must be one of {DYNAMIC_LIMITS}, got {self.dynamic_limits!r}")
        if self.sphere_schedule is None:
            object.__setattr__(self, "sphere_schedule", SphereSchedule.always(len(self.sphere_centres)))
        if any(len(v) != len(self.sphere_centres) for v in self.sphere_schedule):
            raise ValueError("sphere_schedule: one entry per sphere in each of its fields")

    @property
    def n_spheres(self) -> int:
        return len(self.sphere_centres)

    def same_side_arms(self) -> tuple[int, ...]:
        """Each sphere's same-side arm (same_side_arm)."""
        return tuple(same_side_arm(c) for c in self.sphere_centres)


class ArmsState(NamedTuple):
    q: jnp.ndarray  # [8] joint angles (rad)
    v: jnp.ndarray  # [8] joint velocities (rad/s)


def kinematic_step(state: ArmsState, v_cmd, lo, hi, p: WorldParams) -> ArmsState:
    """The kinematic backend's control step (§4.1): the velocity follows the command with time constant tau_v, the
    angles move and stop at the joint limits lo, hi (where a joint is clipped its velocity is 0). lo and hi are
    arguments so that a Pallas kernel can pass them in (kernels/ch5_step.py)."""
    v = state.v + (p.dt / p.tau_v) * (v_cmd - state.v)
    q_free = state.q + v * p.dt
    q = jnp.clip(q_free, lo, hi)
    return ArmsState(q, jnp.where(q_free == q, v, 0.0))


class ICubReach:
    """Pure functions of the world on one replication (vmap them for a batch).

    model: default the committed model with its static bodies fused (``icub_arms.load_model``).
    """

    def __init__(self, params: WorldParams = WorldParams(), model: mujoco.MjModel | None = None):
        self.params = params
        self.mj_model = model if model is not None else icub_arms.load_model(fuse_static=True)
        stepped = self.mj_model
        if params.backend == "dynamic" and params.dynamic_limits == "clip":  # the limit rows out of mjx.step's solver
            stepped = copy.deepcopy(self.mj_model)
            stepped.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
        self.mjx_model = mjx.put_model(stepped)
        self.lo = jnp.asarray(self.mj_model.jnt_range[:, 0], jnp.float32)
        self.hi = jnp.asarray(self.mj_model.jnt_range[:, 1], jnp.float32)
        self.spheres = jnp.asarray(params.sphere_centres, jnp.float32)
        self.substeps = max(1, round(params.dt / self.mj_model.opt.timestep))
        tips = tuple(f"{s}_index_tip" for s in icub_arms.SIDES)
        self.tip_sites = [mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_SITE, t) for t in tips]
        self.closed_form = icub_fk.ClosedFormFK(self.mj_model, tips) if params.kinematics == "closed_form" else None

    # -- kinematics -------------------------------------------------------------------------
    def fingertips(self, q) -> jnp.ndarray:
        """[2, 3]: right and left index fingertips (root frame, m) for joint angles q [8]: mjx.kinematics, or the
        closed form of the two chains (WorldParams.kinematics)."""
        if self.closed_form is not None:
            return self.closed_form.fingertips(q)
        data = mjx.kinematics(self.mjx_model, mjx.make_data(self.mjx_model).replace(qpos=q))
        return data.site_xpos[jnp.asarray(self.tip_sites)]

    def touching(self, q, spheres=None) -> jnp.ndarray:
        """[2, n_spheres] bool: fingertip of arm a inside sphere g. spheres: [n, 3] centres traced per
        replication (a calibration's candidate), default the world's own."""
        tips = self.fingertips(q)
        spheres = self.spheres if spheres is None else spheres
        d = jnp.linalg.norm(tips[:, None, :] - spheres[None, :, :], axis=-1)
        return d < self.params.sphere_radius

    # -- dynamics ---------------------------------------------------------------------------
    def command_to_velocity(self, command) -> jnp.ndarray:
        """Expert output in [0, 1] → velocity command in [-v_max, v_max] (§4.1)."""
        return (2.0 * jnp.clip(command, 0.0, 1.0) - 1.0) * self.params.max_velocity

    def step(self, state: ArmsState, arm, command) -> ArmsState:
        """One 0.05 s control step: arm (0 right, 1 left) gets command [4] in [0, 1]; the other arm's
        velocity command is 0."""
        v_cmd = jnp.zeros((2 * N_ARM_JOINTS,), jnp.float32)
        v_cmd = jnp.where(jnp.arange(2 * N_ARM_JOINTS) // N_ARM_JOINTS == arm,
                          jnp.tile(self.command_to_velocity(command), 2), v_cmd)
        if self.params.backend == "kinematic":
            return self._kinematic_step(state, v_cmd)
        return self._dynamic_step(state, v_cmd)

    def _kinematic_step(self, state: ArmsState, v_cmd) -> ArmsState:
        return kinematic_step(state, v_cmd, self.lo, self.hi, self.params)

    def _dynamic_step(self, state: ArmsState, v_cmd) -> ArmsState:
        data = mjx.make_data(self.mjx_model).replace(qpos=state.q, qvel=state.v, ctrl=v_cmd)
        data = jax.lax.fori_loop(0, self.substeps, lambda _, d: mjx.step(self.mjx_model, d), data)
        q = jnp.clip(data.qpos, self.lo, self.hi)
        v = jnp.where(q == data.qpos, data.qvel, 0.0)
        return ArmsState(q, v)

    # -- trials -----------------------------------------------------------------------------
    def start_candidates(self, key, candidates: int) -> jnp.ndarray:
        """[candidates, 8]: start configurations for either arm, both arms at the same uniform draws
        u [candidates, 4] scaled to each arm's limits. The arms are independent chains, so one
        kinematics call over these tells each candidate's touches for both arms."""
        u = jax.random.uniform(key, (candidates, N_ARM_JOINTS))
        return self.lo + jnp.tile(u, (1, 2)) * (self.hi - self.lo)

    def start_from_candidates(self, cands, touches, state: ArmsState, arm) -> ArmsState:
        """The selected arm at the first candidate whose fingertip touches no sphere (the last if all
        do), at rest; the other arm as it was [D]. touches [candidates, 2, n_spheres] of the cands."""
        mask = jnp.arange(2 * N_ARM_JOINTS) // N_ARM_JOINTS == arm
        hits = jnp.any(jnp.where(arm == RIGHT, touches[:, RIGHT], touches[:, LEFT]), axis=-1)  # [candidates]
        pick = jnp.where(jnp.all(hits), cands.shape[0] - 1, jnp.argmin(hits))  # first False
        return ArmsState(jnp.where(mask, cands[pick], state.q), jnp.where(mask, 0.0, state.v))

    def random_arm_start(self, key, state: ArmsState, arm, candidates: int = 16, spheres=None) -> ArmsState:
        """The selected arm at a uniform random configuration touching no sphere (first of
        `candidates` draws that touches none; the last if all do), at rest [D]."""
        cands = self.start_candidates(key, candidates)
        return self.start_from_candidates(cands, jax.vmap(lambda c: self.touching(c, spheres))(cands), state, arm)

