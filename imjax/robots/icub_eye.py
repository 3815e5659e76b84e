"""The right-eye camera of the reduced iCub and the fixed neck angles that bring the spheres into view
(models.md §5.1; issue 16, point 4).

At zero neck angles the eye looks straight forward and sees only spheres at about its own height. The
neck's joints (icub-models: pitch −40° … 22°, yaw −50° … 50°) are locked in the reduced model;
``with_neck`` returns the model with the head turned by fixed angles, as the joints would turn it.
``project`` is the eye's pinhole model (the batched path of the chapter-6 vision; MuJoCo's renderer is
its reference, tests/test_icub_eye.py), ``sphere_margins`` how far inside the image each sphere lies,
and ``choose_neck`` the rule [D] that picks the angles.
"""

from __future__ import annotations

import mujoco
import numpy as np

from imjax.robots import icub_arms

# the neck joints that the reduced model locks (icub-models): body, axis in that body's frame (through its
# origin), range in degrees
NECK_JOINTS = {"pitch": ("neck_1", (-1.0, 0.0, 0.0), (-40.0, 22.0)),
               "yaw": ("head", (0.0, 1.0, 0.0), (-50.0, 50.0))}
# [D] the fixed neck angles of the chapter-6 eye (choose_neck over chapter 6's sphere layout,
# envs/icub_reach.CALIBRATED_SPHERE_CENTRES; docs/decisions.md, issue 16): every sphere whole, 22 px or more
# from the image's edges; negative pitch turns the head down, negative yaw to the robot's left
VISION_NECK_DEG = {"pitch": -23.0, "yaw": 6.0}


def with_neck(model: mujoco.MjModel, pitch: float = 0.0, yaw: float = 0.0) -> mujoco.MjModel:
    """A copy of the reduced model with the head turned by fixed neck pitch and yaw angles (degrees), as
    the locked joints would turn it."""
    out = model.__copy__()
    for name, degrees in (("pitch", pitch), ("yaw", yaw)):
        body_name, axis, (lo, hi) = NECK_JOINTS[name]
        if not lo <= degrees <= hi:
            raise ValueError(f"neck {name} {degrees}° outside the iCub's range {lo}° … {hi}°")
        body = model.body(body_name).id
        turn, quat = np.zeros(4), np.zeros(4)
        mujoco.mju_axisAngle2Quat(turn, np.asarray(axis, float), np.radians(degrees))
        mujoco.mju_mulQuat(quat, model.body_quat[body], turn)
        out.body_quat[body] = quat
    return out


def eye_pose(model: mujoco.MjModel, qpos=None) -> tuple[np.ndarray, np.ndarray]:
    """(position, 3 × 3 orientation: columns = image right, image up, backwards) of the right-eye camera."""
    data = mujoco.MjData(model)
    if qpos is not None:
        data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    cam = model.camera("right_eye").id
    return data.cam_xpos[cam].copy(), data.cam_xmat[cam].reshape(3, 3).copy()


def focal_px(height: int = icub_arms.EYE_RESOLUTION[1], fovy_deg: float = icub_arms.EYE_FOVY_DEG) -> float:
    return (height / 2) / np.tan(np.radians(fovy_deg) / 2)


def project(position: np.ndarray, orientation: np.ndarray, points: np.ndarray,
            resolution=icub_arms.EYE_RESOLUTION, fovy_deg: float = icub_arms.EYE_FOVY_DEG):
    """Pinhole projection: pixel coordinates (u right, v down, from the image's top-left corner) and depth
    along the line of sight of world points (a camera looks along −z of its frame)."""
    width, height = resolution
    local = (np.asarray(points, float) - position) @ orientation  # [n, 3] in the camera frame
    depth = -local[:, 2]
    f = focal_px(height, fovy_deg)
    u = width / 2 + f * local[:, 0] / depth
    v = height / 2 - f * local[:, 1] / depth
    return np.stack([u, v], axis=1), depth


def _surface(n: int = 2000) -> np.ndarray:
    """n points spread evenly over the unit sphere (a Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5**0.5) * k
    r = np.sqrt(1 - z**2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def sphere_margins(position, orientation, centres, radius: float, resolution=icub_arms.EYE_RESOLUTION,
                   fovy_deg: float = icub_arms.EYE_FOVY_DEG) -> np.ndarray:
    """Per sphere, the pixels between its image (the projections of 2,000 points on its surface, whose
    outline is the sphere's) and the nearest image edge: negative where the sphere is cut or out of view,
    −inf where part of it lies behind the eye."""
    width, height = resolution
    out = []
    for c in np.asarray(centres, float):
        uv, depth = project(position, orientation, c + radius * _surface(), resolution, fovy_deg)
        if (depth <= 0).any():
            out.append(-np.inf)
            continue
        out.append(min(uv[:, 0].min(), width - uv[:, 0].max(), uv[:, 1].min(), height - uv[:, 1].max()))
    return np.array(out)


def sphere_views(model: mujoco.MjModel, centres, radius: float, pitch: float = 0.0, yaw: float = 0.0) -> list[str]:
    """Per sphere, where the right eye with the neck at (pitch, yaw) degrees sees it: "whole" in the image,
    "cut" by its edge, or out of view "above", "below", "left" or "right" of it (by its centre), or "behind"."""
    pos, rot = eye_pose(with_neck(model, pitch, yaw))
    width, height = icub_arms.EYE_RESOLUTION
    (uv, depth), margins = project(pos, rot, np.asarray(centres, float)), sphere_margins(pos, rot, centres, radius)
    out = []
    for (u, v), d, m in zip(uv, depth, margins):
        if d <= 0:
            out.append("behind")
        elif m >= 0:
            out.append("whole")
        elif 0 <= u < width and 0 <= v < height:
            out.append("cut")
        else:
            out.append("above" if v < 0 else "below" if v >= height else "left" if u < 0 else "right")
    return out


def choose_neck(model: mujoco.MjModel, layouts: list, radius: float, step_deg: float = 1.0,
                yaws=(0.0,)) -> tuple[dict, float]:
    """The rule [D]: among the neck pitches of the joint range (every step_deg) and the given yaws, the
    angles whose smallest sphere margin over every layout is largest; returns (angles, that margin in px)."""
    lo, hi = NECK_JOINTS["pitch"][2]
    centres = np.concatenate([np.asarray(c, float) for c in layouts])
    best = ({"pitch": 0.0, "yaw": 0.0}, -np.inf)
    for yaw in yaws:
        for pitch in np.arange(lo, hi + 1e-9, step_deg):
            pos, rot = eye_pose(with_neck(model, float(pitch), float(yaw)))
            worst = float(sphere_margins(pos, rot, centres, radius).min())
            if worst > best[1]:
                best = ({"pitch": float(pitch), "yaw": float(yaw)}, worst)
    return best
