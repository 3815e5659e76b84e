"""The chapter-6 eye's event map (models.md §5.1), batched in JAX from the camera model.

The right-eye camera (320 × 240 pixels, vertical field of view icub_arms.EYE_FOVY_DEG, looking along −z
of its frame) sees the spheres; the arms are ignored. A sphere that lights up changes the pixels it covers,
so the event map of a step, down-sampled to 80 × 60, is 1 on every map pixel at least half of whose 4 × 4
block of image pixels is covered by a sphere that changed, 0 elsewhere [D] (a block that a sphere only grazes
stays 0, so two spheres side by side in the image never share a map pixel). A pixel is covered when the ray through
its centre meets the sphere in front of the eye (the pinhole model of robots/icub_eye.project). MuJoCo's
renderer is the reference (tests/test_vision.py: lit minus unlit render, down-sampled).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from imjax.robots import icub_arms, icub_eye

IMAGE = icub_arms.EYE_RESOLUTION  # (width, height) of the eye's image
DOWNSAMPLE = 4  # image pixels per map pixel, in each direction
BLOCK_FRACTION = 0.5  # [D] a map pixel is set when at least this share of its block's image pixels is covered
MAP_SHAPE = (IMAGE[1] // DOWNSAMPLE, IMAGE[0] // DOWNSAMPLE)  # (rows, columns) = (60, 80)


class Camera(NamedTuple):
    position: jnp.ndarray  # [3] world
    orientation: jnp.ndarray  # [3, 3] columns: image right, image up, backwards (MuJoCo's cam_xmat)
    fovy_deg: float = icub_arms.EYE_FOVY_DEG


def eye_camera(neck: dict | None = None) -> Camera:
    """The right eye of the reduced iCub with the head turned by fixed neck angles (degrees; default
    icub_eye.VISION_NECK_DEG, the [D] that brings every sphere into view, §5.1)."""
    model = icub_eye.with_neck(icub_arms.load_model(), **(icub_eye.VISION_NECK_DEG if neck is None else neck))
    position, orientation = icub_eye.eye_pose(model)
    return Camera(jnp.asarray(position, jnp.float32), jnp.asarray(orientation, jnp.float32))


def pixel_rays(camera: Camera, resolution=IMAGE) -> jnp.ndarray:
    """[height, width, 3] unit world directions of the rays through the image's pixel centres (row 0 at
    the top)."""
    width, height = resolution
    f = (height / 2) / np.tan(np.radians(camera.fovy_deg) / 2)
    u = np.arange(width) + 0.5 - width / 2
    v = height / 2 - (np.arange(height) + 0.5)
    local = np.stack(np.broadcast_arrays(u[None, :], v[:, None], -f), axis=-1)  # camera frame
    local = local / np.linalg.norm(local, axis=-1, keepdims=True)
    return jnp.asarray(local, jnp.float32) @ jnp.asarray(camera.orientation, jnp.float32).T


def covered(camera: Camera, centres: jnp.ndarray, radius, rays: jnp.ndarray) -> jnp.ndarray:
    """[n_spheres, height, width] bool: the pixel's ray meets the sphere in front of the eye, before any
    other sphere (a sphere hides what lies behind it; the arms are ignored)."""
    to_centre = jnp.asarray(centres, jnp.float32) - jnp.asarray(camera.position, jnp.float32)  # [n, 3]
    t = jnp.einsum("hwk,nk->nhw", rays, to_centre)  # distance along the ray to the point nearest the centre
    miss2 = jnp.sum(to_centre**2, axis=-1)[:, None, None] - t**2  # squared distance of the ray from the centre
    hit = (t > 0) & (miss2 <= radius * radius)
    depth = jnp.where(hit, t - jnp.sqrt(jnp.maximum(radius * radius - miss2, 0.0)), jnp.inf)  # the first surface
    return hit & (depth <= jnp.min(depth, axis=0, keepdims=True))


def downsample(image_mask: jnp.ndarray) -> jnp.ndarray:
    """[..., 60, 80] bool: at least BLOCK_FRACTION of the map pixel's 4 × 4 block is set."""
    h, w = image_mask.shape[-2:]
    blocks = image_mask.reshape(image_mask.shape[:-2] + (h // DOWNSAMPLE, DOWNSAMPLE, w // DOWNSAMPLE, DOWNSAMPLE))
    return jnp.mean(blocks, axis=(-3, -1)) >= BLOCK_FRACTION


def sphere_maps(camera: Camera, centres, radius, resolution=IMAGE) -> jnp.ndarray:
    """[n_spheres, 60, 80] bool: each sphere's pixels in the down-sampled map (the event map of its
    lighting up alone). Fixed camera and spheres: computed once per layout, then looked up per step."""
    return downsample(covered(camera, centres, radius, pixel_rays(camera, resolution)))


def event_map(maps: jnp.ndarray, changed: jnp.ndarray) -> jnp.ndarray:
    """[60, 80] float32 binary: the pixels of the spheres whose state changed this step (§5.1)."""
    return jnp.any(maps & jnp.asarray(changed, bool)[:, None, None], axis=0).astype(jnp.float32)
