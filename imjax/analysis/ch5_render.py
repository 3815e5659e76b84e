"""Render the chapter-5 scene (models.md §4.1): the reduced iCub and the 4 spheres, from the right eye
camera and from outside, one PNG each (MuJoCo's renderer; needs an OpenGL context, e.g. MUJOCO_GL=egl).

Usage: python -m imjax.analysis.ch5_render RUN_DIR  (writes RUN_DIR/figures/scene_eye.png, scene_outside.png)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import mujoco

from imjax.envs import icub_reach
from imjax.robots import icub_arms

SPHERE_RGBA = ((0.9, 0.2, 0.2, 1), (0.9, 0.7, 0.1, 1), (0.2, 0.7, 0.2, 1), (0.2, 0.4, 0.9, 1))


def scene_model(centres=icub_reach.SPHERE_CENTRES, radius=icub_reach.SPHERE_RADIUS) -> mujoco.MjModel:
    """The robot model with the spheres added as (non-colliding) geoms, a floor-less lit scene."""
    spec = mujoco.MjSpec.from_file(str(icub_arms.ASSET))
    for i, c in enumerate(centres):
        spec.worldbody.add_geom(name=f"sphere_{i + 1}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[radius, 0, 0],
                                pos=list(c), rgba=list(SPHERE_RGBA[i % 4]), contype=0, conaffinity=0)
    spec.worldbody.add_light(pos=[-1.0, 0.0, 1.5], dir=[0.6, 0.0, -1.0])
    return spec.compile()


def render(out_dir: Path, qpos=None) -> list[Path]:
    import matplotlib.pyplot as plt

    model = scene_model()
    data = mujoco.MjData(model)
    data.qpos[:] = qpos if qpos is not None else (model.jnt_range[:, 0] + model.jnt_range[:, 1]) / 2
    mujoco.mj_forward(model, data)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    w, h = icub_arms.EYE_RESOLUTION
    with mujoco.Renderer(model, h, w) as r:
        r.update_scene(data, camera="right_eye")
        paths.append(out_dir / "scene_eye.png")
        plt.imsave(paths[-1], r.render())
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [-0.2, 0.0, 0.2]
    cam.distance, cam.azimuth, cam.elevation = 1.4, 25.0, -15.0  # in front of the robot (it faces -x)
    with mujoco.Renderer(model, 480, 640) as r:
        r.update_scene(data, camera=cam)
        paths.append(out_dir / "scene_outside.png")
        plt.imsave(paths[-1], r.render())
    return paths


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path)
    args = parser.parse_args(argv)
    try:
        paths = render(args.run_dir / "figures")
    except Exception as e:  # no OpenGL context: say so instead of a GL traceback
        raise SystemExit(f"ch5_render: could not render ({type(e).__name__}: {e}); MuJoCo's renderer needs an "
                         "OpenGL context, e.g. MUJOCO_GL=egl on a machine with a GPU driver") from e
    for p in paths:
        print(f"wrote {p}")


if __name__ == "__main__":
    main()
