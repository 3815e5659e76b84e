"""The reduced iCub model of chapters 5-6 (models.md §4.1), built from icub-models' iCubGazeboV2_5 URDF.

``python -m imjax.robots.icub_arms`` (or ``build_xml()``) loads the URDF with MuJoCo and keeps the
kinematic tree root → torso → chest → {neck → head, both arms down to the hands} with the URDF's own
frames, joint axes and ranges; it then
- removes every other body (legs, sensor and skin frames) and every joint but the 8 arm joints
  (shoulder pitch, roll, yaw and elbow of each arm): torso, neck and wrists are locked at 0;
- replaces each mesh by a box fitted to the mesh's vertices in their principal axes; each hand
  becomes a palm box (fingers closed) plus a straight index-finger capsule ending at the fingertip;
- adds a site at each index fingertip (derived from the hand mesh, see ``fingertip_offset``), a
  camera at the right eye (``EYE_POSITION_ROOT``, 57° vertical field of view, 320 × 240), velocity
  actuators on the 8 arm joints (for the dynamic backend), zero gravity and no contacts.
The output is committed as ``assets/icub_arms.xml`` with ``assets/README.md`` beside it.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import mujoco
import numpy as np

ROBOT = "iCubGazeboV2_5"
SIDES = ("r", "l")
ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")
ARM_BODIES = ("shoulder_1", "shoulder_2", "shoulder_3", "upper_arm", "elbow_1", "forearm", "wrist_1", "hand")
TRUNK_BODIES = ("root_link", "torso_1", "torso_2", "chest", "neck_1", "neck_2", "head")
# iCub's right_v2.5 eye chain at zero neck and eye angles (models.md §4.1): the eye centre in the root frame
EYE_POSITION_ROOT = (-0.056, 0.034, 0.347)
EYE_FOVY_DEG = 57.0
EYE_RESOLUTION = (320, 240)
VELOCITY_RANGE = 1.0  # rad/s (models.md §4.1 [D])
ACTUATOR_KV = 5.0  # [D] gain of the velocity actuators of the dynamic backend
INDEX_RADIUS = 0.008  # [D] radius of the index-finger capsule (m)
ASSET = Path(__file__).parent / "assets" / "icub_arms.xml"


def joint_names() -> list[str]:
    """The 8 arm joints in the order of the model's qpos: right arm, then left arm."""
    return [f"{s}_{j}" for s in SIDES for j in ARM_JOINTS]


def urdf_path() -> Path:
    try:
        import icub_models
    except ImportError as e:  # pragma: no cover - a dependency of the package
        raise FileNotFoundError("the iCub description needs the PyPI package icub-models") from e
    return Path(icub_models.get_model_file(ROBOT))


def full_spec() -> mujoco.MjSpec:
    """The whole URDF as a MuJoCo spec, meshes included (the reference model of the tests)."""
    path = urdf_path()
    meshdir = path.parents[2] / "meshes" / "simmechanics"
    if not meshdir.is_dir():
        raise FileNotFoundError(f"icub-models meshes not found at {meshdir}")
    text = path.read_text()
    compiler = (f'<mujoco><compiler meshdir="{meshdir}" discardvisual="false" fusestatic="false" '
                'strippath="true"/></mujoco>')
    text = re.sub(r"(<robot[^>]*>)", lambda m: m.group(1) + compiler, text, count=1)
    return mujoco.MjSpec.from_string(text)


def _body_mesh_points(model: mujoco.MjModel, body: str) -> np.ndarray:
    """Vertices of the collision meshes of a body, in the body's frame [n, 3]."""
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    points = []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == b and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and model.geom_contype[g]:
            mesh = model.geom_dataid[g]
            start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            points.append(model.mesh_vert[start:start + count] @ rot.reshape(3, 3).T + model.geom_pos[g])
    return np.concatenate(points) if points else np.zeros((0, 3))


def _fingers(points: np.ndarray, tip_depth: float = 0.03, gap: float = 0.006):
    """Split a hand mesh's distal vertices into fingers.

    The finger axis is the direction of the vertex farthest from the wrist origin; the distal
    vertices (within tip_depth of the farthest along that axis) are split into fingers by gaps of
    more than `gap` along the hand's width (the principal direction of the distal vertices across
    the axis). Returns (axis, width direction, list of vertex arrays sorted along the width).
    """
    far = points[np.argmax(np.linalg.norm(points, axis=1))]
    axis = far / np.linalg.norm(far)
    along = points @ axis
    distal = points[along > along.max() - tip_depth]
    across = distal - np.outer(distal @ axis, axis)
    _, _, vt = np.linalg.svd(across - across.mean(0))
    width = vt[0]
    order = np.argsort(distal @ width)
    coord = (distal @ width)[order]
    splits = np.where(np.diff(coord) > gap)[0] + 1
    return axis, width, [distal[order][s] for s in np.split(np.arange(len(coord)), splits)]


def fingertip_offset(model: mujoco.MjModel, hand: str) -> np.ndarray:
    """The straight index fingertip in the hand (wrist) frame, from the hand mesh (models.md §4.1).

    The index is the finger next to the thumb; the thumb is the part of the mesh that sticks out
    farthest along the hand's width. The fingertip is the mean of the index's vertices within
    3 mm of its most distal one.
    """
    points = _body_mesh_points(model, hand)
    axis, width, fingers = _fingers(points)
    thumb_side = np.sign(points[np.argmax(np.abs(points @ width))] @ width)
    index = fingers[-1] if thumb_side > 0 else fingers[0]
    tip = index[(index @ axis) > (index @ axis).max() - 0.003]
    return tip.mean(axis=0)


def _principal_box(points: np.ndarray):
    """(centre, quaternion, half-sizes) of the box bounding the points in their principal axes."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)  # V only: no N×N U
    rot = vt.T
    if np.linalg.det(rot) < 0:
        rot[:, 2] *= -1
    local = (points - centre) @ rot
    lo, hi = local.min(axis=0), local.max(axis=0)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    return centre + rot @ ((lo + hi) / 2), quat, np.maximum((hi - lo) / 2, 1e-3)


def _round(x, digits: int = 9):
    return [float(v) for v in np.round(np.asarray(x, float), digits)]


def build_spec() -> mujoco.MjSpec:
    """The reduced model as a MuJoCo spec (see the module docstring for every change)."""
    spec = full_spec()
    full = spec.compile()
    data = mujoco.MjData(full)
    mujoco.mj_kinematics(full, data)
    keep = set(TRUNK_BODIES) | {f"{s}_{b}" for s in SIDES for b in ARM_BODIES}
    keep_joints = set(joint_names())
    points = {name: _body_mesh_points(full, name) for name in keep}
    tips = {s: fingertip_offset(full, f"{s}_hand") for s in SIDES}
    head = mujoco.mj_name2id(full, mujoco.mjtObj.mjOBJ_BODY, "head")
    head_rot = data.xmat[head].reshape(3, 3)
    eye_in_head = head_rot.T @ (np.asarray(EYE_POSITION_ROOT) - data.xpos[head])
    # camera frame: x = image right = robot's right (+y), y = image up (+z), looking forward (-x)
    cam_x, cam_y = head_rot.T @ np.array([0.0, 1.0, 0.0]), head_rot.T @ np.array([0.0, 0.0, 1.0])

    def prune(body):
        for child in list(body.bodies):
            if child.name in keep:
                prune(child)
            else:
                spec.delete(child)

    prune(spec.worldbody)
    for joint in list(spec.joints):
        if joint.name not in keep_joints:
            spec.delete(joint)
    for geom in list(spec.geoms):
        spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    for sensor in list(spec.sensors):
        spec.delete(sensor)

    colour = {"trunk": [0.75, 0.75, 0.78, 1.0], "r": [0.85, 0.55, 0.35, 1.0], "l": [0.35, 0.55, 0.85, 1.0]}
    for name in sorted(keep):
        body = spec.body(name)
        rgba = colour.get(name[0], colour["trunk"]) if name[1] == "_" else colour["trunk"]
        pts = points[name]
        if name.endswith("_hand"):
            side = name[0]
            axis, _, _ = _fingers(pts)
            tip = tips[side]
            knuckle = (tip @ axis) - 0.06  # [D] the index's length beyond the palm (6 cm)
            pts = pts[pts @ axis < knuckle]
            base = tip - 0.06 * axis + INDEX_RADIUS * axis
            body.add_geom(name=f"{side}_index", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[INDEX_RADIUS, 0, 0],
                          fromto=_round(np.concatenate([base, tip - INDEX_RADIUS * axis])), rgba=rgba,
                          contype=0, conaffinity=0)
            body.add_site(name=f"{side}_index_tip", pos=_round(tip), size=[0.005, 0, 0], rgba=[1, 0, 0, 1])
        if len(pts) >= 4:
            centre, quat, half = _principal_box(pts)
            body.add_geom(name=f"{name}_box", type=mujoco.mjtGeom.mjGEOM_BOX, pos=_round(centre), quat=_round(quat),
                          size=_round(half), rgba=rgba, contype=0, conaffinity=0)
    spec.body("head").add_camera(name="right_eye", pos=_round(eye_in_head), fovy=EYE_FOVY_DEG,
                                 resolution=list(EYE_RESOLUTION))
    cam = spec.camera("right_eye")
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = _round(np.concatenate([cam_x, cam_y]))
    for jname in joint_names():
        act = spec.add_actuator(name=f"{jname}_vel", target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_velocity(kv=ACTUATOR_KV)
        act.ctrlrange = [-VELOCITY_RANGE, VELOCITY_RANGE]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    spec.option.timestep = 0.005
    spec.meshdir = ""
    spec.modelname = "icub_arms"
    return spec


def _exact(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _restore_precision(xml: str, spec: mujoco.MjSpec) -> str:
    """MuJoCo writes 6 significant digits; put back the exact frames, joint axes and sites.

    Body poses, joint axes/ranges, the fingertip sites and the eye set where the fingertips and the
    camera are, so they are written with full double precision (tests compare with the URDF).
    """
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    for el in root.iter("body"):
        body = spec.body(el.get("name"))
        el.set("pos", _exact(body.pos))
        el.set("quat", _exact(body.quat))
    for el in root.iter("site"):
        el.set("pos", _exact(spec.site(el.get("name")).pos))
    for el in root.iter("camera"):
        el.set("pos", _exact(spec.camera(el.get("name")).pos))
    for el in root.iter("joint"):
        joint = spec.joint(el.get("name"))
        el.set("axis", _exact(joint.axis))
        el.set("range", _exact(joint.range))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def build_xml() -> str:
    spec = build_spec()
    spec.compile()
    return _restore_precision(spec.to_xml(), spec)


def load_model(path: Path | None = None, fuse_static: bool = False) -> mujoco.MjModel:
    """The committed reduced model (or another MJCF file).

    fuse_static: let MuJoCo's compiler merge every body without a joint into its parent (the locked
    torso, neck, head, wrists and hands), with their geoms, sites and camera moved along: the same
    kinematics (tested to 1e-12 m) with a kinematic tree 4 bodies deep instead of 12, which is what
    MJX's per-level kernels pay for on a GPU. The committed file keeps every body.
    """
    path = Path(path) if path is not None else ASSET
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such model file (generate it: python -m imjax.robots.icub_arms)")
    if not fuse_static:
        return mujoco.MjModel.from_xml_path(str(path))
    spec = mujoco.MjSpec.from_file(str(path))
    spec.compiler.fusestatic = True
    return spec.compile()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=ASSET, help=f"where to write the MJCF (default {ASSET})")
    args = parser.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(build_xml())
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
