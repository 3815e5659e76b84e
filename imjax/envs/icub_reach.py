"""The chapter-5 world: the reduced iCub's two arms reaching 4 spheres, batched with MJX (SPEC.md §4.1).

State per replication: the 8 arm joint angles q and velocities v (right arm 0-3, left arm 4-7).
Kinematic backend (default): each 0.05 s control step the velocity follows the command,
v ← v + (Δt/τ_v)(v_cmd − v), then q ← clip(q + v Δt, limits) with v = 0 at a limit, and
``mjx.kinematics`` gives the fingertips. Dynamic backend (option): ``mjx.step`` with the model's
velocity actuators (ctrl = v_cmd) for Δt / timestep substeps. Touch = fingertip inside a sphere.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from imjax.robots import icub_arms

N_ARM_JOINTS = 4
# [D] 4 spheres (radius 4 cm) in front of the chest, two on each side of the sagittal plane y = 0,
# each reachable by both arms (tests/test_icub_world.py finds a touching configuration per arm)
SPHERE_CENTRES = ((-0.27, 0.05, 0.30), (-0.30, 0.05, 0.12), (-0.27, -0.05, 0.30), (-0.30, -0.05, 0.12))
SPHERE_RADIUS = 0.04
RIGHT, LEFT = 0, 1


@dataclass(frozen=True)
class WorldParams:
    """Numbers of the chapter-5 world (static)."""

    dt: float = 0.05  # control step (s)
    tau_v: float = 0.15  # velocity response time constant (s) [D]
    max_velocity: float = 1.0  # rad/s: command 0 → -1, 1 → +1 [D]
    backend: str = "kinematic"  # or "dynamic"
    sphere_centres: tuple = SPHERE_CENTRES
    sphere_radius: float = SPHERE_RADIUS

    def __post_init__(self):
        if self.backend not in ("kinematic", "dynamic"):
            raise ValueError(f"backend must be 'kinematic' or 'dynamic', got {self.backend!r}")


class ArmsState(NamedTuple):
    q: jnp.ndarray  # [8] joint angles (rad)
    v: jnp.ndarray  # [8] joint velocities (rad/s)


class ICubReach:
    """Pure functions of the world on one replication (vmap them for a batch).

    model: default the committed model with its static bodies fused (``icub_arms.load_model``).
    """

    def __init__(self, params: WorldParams = WorldParams(), model: mujoco.MjModel | None = None):
        self.params = params
        self.mj_model = model if model is not None else icub_arms.load_model(fuse_static=True)
        self.mjx_model = mjx.put_model(self.mj_model)
        self.lo = jnp.asarray(self.mj_model.jnt_range[:, 0], jnp.float32)
        self.hi = jnp.asarray(self.mj_model.jnt_range[:, 1], jnp.float32)
        self.spheres = jnp.asarray(params.sphere_centres, jnp.float32)
        self.substeps = max(1, round(params.dt / self.mj_model.opt.timestep))
        self.tip_sites = [mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_SITE, f"{s}_index_tip")
                          for s in icub_arms.SIDES]

    # -- kinematics -------------------------------------------------------------------------
    def fingertips(self, q) -> jnp.ndarray:
        """[2, 3]: right and left index fingertips (root frame, m) for joint angles q [8]."""
        data = mjx.kinematics(self.mjx_model, mjx.make_data(self.mjx_model).replace(qpos=q))
        return data.site_xpos[jnp.asarray(self.tip_sites)]

    def touching(self, q) -> jnp.ndarray:
        """[2, n_spheres] bool: fingertip of arm a inside sphere g."""
        tips = self.fingertips(q)
        d = jnp.linalg.norm(tips[:, None, :] - self.spheres[None, :, :], axis=-1)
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
        p = self.params
        v = state.v + (p.dt / p.tau_v) * (v_cmd - state.v)
        q_free = state.q + v * p.dt
        q = jnp.clip(q_free, self.lo, self.hi)
        v = jnp.where(q_free == q, v, 0.0)
        return ArmsState(q, v)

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

    def random_arm_start(self, key, state: ArmsState, arm, candidates: int = 16) -> ArmsState:
        """The selected arm at a uniform random configuration touching no sphere (first of
        `candidates` draws that touches none; the last if all do), at rest [D]."""
        cands = self.start_candidates(key, candidates)
        return self.start_from_candidates(cands, jax.vmap(self.touching)(cands), state, arm)

