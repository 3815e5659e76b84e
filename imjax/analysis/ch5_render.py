"""Render the chapter-5 scene (models.md §4.1): the reduced iCub and the 4 spheres, from the right eye
camera and from outside, one PNG each (MuJoCo's renderer; needs an OpenGL context, e.g. MUJOCO_GL=egl).

Usage: python -m imjax.analysis.ch5_render RUN_DIR  (writes RUN_DIR/figures/scene_eye.png, scene_outside.png with
the spheres of RUN_DIR/config.toml, or of the symmetric layout where there is none)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import mujoco
import numpy as np

from imjax import config as cfgmod
from imjax.envs import icub_reach
from imjax.robots import icub_arms, icub_eye

SPHERE_RGBA = ((0.9, 0.2, 0.2, 1), (0.9, 0.7, 0.1, 1), (0.2, 0.7, 0.2, 1), (0.2, 0.4, 0.9, 1))


def scene_model(centres=icub_reach.SPHERE_CENTRES, radius=icub_reach.SPHERE_RADIUS) -> mujoco.MjModel:
    """The robot model with the spheres added as (non-colliding) geoms, a floor-less lit scene."""
    spec = mujoco.MjSpec.from_file(str(icub_arms.ASSET))
    for i, c in enumerate(centres):
        spec.worldbody.add_geom(name=f"sphere_{i + 1}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[radius, 0, 0],
                                pos=list(c), rgba=list(SPHERE_RGBA[i % 4]), contype=0, conaffinity=0)
    spec.worldbody.add_light(pos=[-1.0, 0.0, 1.5], dir=[0.6, 0.0, -1.0])
    return spec.compile()


def camera_of(glcam) -> tuple[np.ndarray, np.ndarray, float]:
    """A mono render's camera (mjvGLCamera, the average of the scene's two) as the (position, orientation:
    columns image right, image up, backwards, vertical field of view in degrees) of icub_eye.project: its
    frustum is symmetric, of half-height frustum_top at frustum_near, the width following the aspect."""
    fwd, up = np.asarray(glcam.forward, float), np.asarray(glcam.up, float)
    fovy = 2 * np.degrees(np.arctan(glcam.frustum_top / glcam.frustum_near))
    return np.asarray(glcam.pos, float), np.stack([np.cross(fwd, up), up, -fwd], axis=1), fovy


def _project(glcam, points, width: int, height: int):
    """Pixel coordinates of world points in the render, and whether each is in front of the camera."""
    position, orientation, fovy = camera_of(glcam)
    uv, depth = icub_eye.project(position, orientation, np.asarray(points), (width, height), fovy)
    return uv, depth > 0


def _label(ax, image, uv, front, texts, colour="white") -> None:
    h, w = image.shape[:2]
    for (u, v), ok, text in zip(uv, front, texts):
        if ok and 0 <= u < w and 0 <= v < h:
            ax.annotate(text, (u, v), xytext=(0, 9), textcoords="offset points", color=colour, fontsize=8,
                        weight="bold", ha="center", va="bottom",
                        bbox={"boxstyle": "round,pad=0.15", "fc": "black", "alpha": 0.55, "lw": 0})


def sphere_texts(centres) -> list[str]:
    """'1 (R)': each sphere's number and its side of the sagittal plane."""
    return [f"{i + 1} ({icub_reach.ARM_NAMES[icub_reach.same_side_arm(c)][0].upper()})" for i, c in enumerate(centres)]


def _shot(r, model, data, camera, out_path: Path, title: str, centres) -> Path:
    """Render one view, then the image with each sphere's number and side and each arm's hand labelled."""
    import matplotlib.pyplot as plt

    from imjax.analysis.run_info import save_figure

    r.update_scene(data, camera=camera)
    image = r.render()
    glcam = mujoco.mjv_averageCamera(r.scene.camera[0], r.scene.camera[1])  # a mono image: between the two eyes
    h, w = image.shape[:2]
    fig, ax = plt.subplots(figsize=(w / 100 + 0.4, h / 100 + 0.7))
    ax.imshow(image)
    _label(ax, image, *_project(glcam, centres, w, h), sphere_texts(centres))
    hands = [data.xpos[model.body(f"{side}_hand").id] for side in icub_arms.SIDES]
    _label(ax, image, *_project(glcam, hands, w, h), [f"{name} arm" for name in icub_reach.ARM_NAMES], "yellow")
    ax.set_axis_off()
    ax.set_title(title, fontsize=9)
    save_figure(fig, out_path, 100)
    return out_path


def render(out_dir: Path, qpos=None, centres=icub_reach.SPHERE_CENTRES, neck: dict | None = None,
           suffix: str = "") -> list[Path]:
    """scene_eye{suffix}.png (the right-eye camera, the head turned by neck = {"pitch": …, "yaw": …}
    degrees, zero by default) and scene_outside{suffix}.png (from in front and to the left), labelled."""
    neck = neck or {"pitch": 0.0, "yaw": 0.0}
    model = icub_eye.with_neck(scene_model(centres), **neck)
    data = mujoco.MjData(model)
    data.qpos[:] = qpos if qpos is not None else (model.jnt_range[:, 0] + model.jnt_range[:, 1]) / 2
    mujoco.mj_forward(model, data)
    out_dir.mkdir(parents=True, exist_ok=True)
    w, h = icub_arms.EYE_RESOLUTION
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [-0.2, 0.0, 0.2]
    cam.distance, cam.azimuth, cam.elevation = 1.4, 25.0, -15.0  # in front of the robot (it faces -x)
    with mujoco.Renderer(model, h, w) as r:
        eye = _shot(r, model, data, "right_eye", out_dir / f"scene_eye{suffix}.png",
                    f"right eye ({w} × {h}), neck pitch {neck['pitch']:g}°, yaw {neck['yaw']:g}°;\n"
                    "sphere number (side)", centres)
    with mujoco.Renderer(model, 480, 640) as r:
        outside = _shot(r, model, data, cam, out_dir / f"scene_outside{suffix}.png",
                        "from in front of the robot, to its left; sphere number (side)", centres)
    return [eye, outside]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path)
    args = parser.parse_args(argv)
    config = args.run_dir / "config.toml"  # a run directory: its own spheres (else the symmetric layout)
    world = cfgmod.read_toml(config).get("world", {}) if config.exists() else {}
    try:
        paths = render(args.run_dir / "figures", centres=world.get("sphere_centres", icub_reach.SPHERE_CENTRES))
    except Exception as e:  # no OpenGL context: say so instead of a GL traceback
        raise SystemExit(f"ch5_render: could not render ({type(e).__name__}: {e}); MuJoCo's renderer needs an "
                         "OpenGL context, e.g. MUJOCO_GL=egl on a machine with a GPU driver") from e
    for p in paths:
        print(f"wrote {p}")


if __name__ == "__main__":
    main()
