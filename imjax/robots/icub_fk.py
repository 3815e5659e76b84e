"""A closed-form forward kinematics of the iCub arms' two 4-joint chains, generated from the compiled MJCF
(issue 43, point 3): the fingertip of each arm as a fixed product of each body's offset (its pos and quat)
and its hinge's rotation (Rodrigues' formula about the joint's axis, through the joint's anchor), exactly
MuJoCo's mj_kinematics for a chain of hinge joints. An option beside MJX (`world.kinematics =
"closed_form"`), not the default: tests/test_icub_fk.py holds it to MJX and MuJoCo within 1e-6 m.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import mujoco
import numpy as np


class Chain(NamedTuple):
    """One arm from the world body to its fingertip site, root first (numpy arrays, float32)."""

    body_pos: np.ndarray  # [n, 3] each body's position in its parent's frame
    body_rot: np.ndarray  # [n, 3, 3] its orientation in its parent's frame
    joint_axis: np.ndarray  # [n, 3] its hinge's axis (body frame)
    joint_pos: np.ndarray  # [n, 3] its hinge's anchor (body frame)
    qpos_index: np.ndarray  # [n] int: the hinge's entry of qpos (−1: a static body, no joint)
    qpos0: np.ndarray  # [n] the hinge's reference angle (rotation = q − qpos0)
    site_pos: np.ndarray  # [3] the fingertip site in the last body's frame


def _quat_to_mat(q) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64))
    return m.reshape(3, 3)


def chain_of(model: mujoco.MjModel, site: str) -> Chain:
    """The chain of bodies from the world to `site`, each with at most one joint, a hinge (the iCub arms' model,
    its static bodies fused or not); anything else is refused."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise ValueError(f"no site {site!r} in the model")
    bodies, b = [], int(model.site_bodyid[sid])
    while b != 0:
        bodies.append(b)
        b = int(model.body_parentid[b])
    bodies.reverse()
    axis, anchor, index, ref = [], [], [], []
    for b in bodies:
        js = [j for j in range(model.njnt) if model.jnt_bodyid[j] == b]
        if len(js) > 1 or any(model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in js):
            raise ValueError(f"body {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)!r}: the closed form takes "
                             "at most one hinge joint per body")
        if js:
            j = js[0]
            axis.append(model.jnt_axis[j])
            anchor.append(model.jnt_pos[j])
            index.append(model.jnt_qposadr[j])
            ref.append(model.qpos0[model.jnt_qposadr[j]])
        else:  # a static body: no rotation (index −1)
            axis.append((0.0, 0.0, 1.0))
            anchor.append((0.0, 0.0, 0.0))
            index.append(-1)
            ref.append(0.0)
    f = lambda x: np.asarray(x, np.float32)  # noqa: E731
    return Chain(f(model.body_pos[bodies]), f([_quat_to_mat(model.body_quat[b]) for b in bodies]), f(axis), f(anchor),
                 np.asarray(index, np.int32), f(ref), f(model.site_pos[sid]))


def _rotation(axis, angle):
    """Rodrigues' rotation matrix about a unit axis [3] by `angle` (rad)."""
    k = jnp.asarray([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]], jnp.float32)
    return jnp.eye(3, dtype=jnp.float32) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


def site_position(chain: Chain, q) -> jnp.ndarray:
    """[3] the chain's site in the world frame for qpos q (mj_kinematics: a body's frame is its parent's times
    its offset; its hinge rotates it about the anchor, which stays in place)."""
    rot, pos = jnp.eye(3, dtype=jnp.float32), jnp.zeros(3, jnp.float32)
    for i in range(chain.body_pos.shape[0]):  # a chain of 4: unrolled at trace time
        pos = pos + rot @ chain.body_pos[i]
        rot = rot @ chain.body_rot[i]
        if chain.qpos_index[i] < 0:  # a static body
            continue
        anchor = pos + rot @ chain.joint_pos[i]
        rot = rot @ _rotation(chain.joint_axis[i], q[chain.qpos_index[i]] - chain.qpos0[i])
        pos = anchor - rot @ chain.joint_pos[i]
    return pos + rot @ chain.site_pos


class ClosedFormFK:
    """The fingertips of both arms, as ICubReach.fingertips returns them, from the chains of `sites`."""

    def __init__(self, model: mujoco.MjModel, sites: tuple[str, ...]):
        self.chains = [chain_of(model, s) for s in sites]

    def fingertips(self, q) -> jnp.ndarray:
        """[len(sites), 3] (root frame, m) for joint angles q [nq]."""
        return jnp.stack([site_position(c, q) for c in self.chains])
