"""Draw a half-cheetah trajectory (a sequence of ``qpos``) with MuJoCo's renderer, on a floor that never ends.

MuJoCo must be imported with ``MUJOCO_GL=egl`` (no display): importing this module or ``cheetah_jax.rl`` first sets
that default. The drawing reads the physics model's ``MjModel`` and never changes it (nor the simulation). Each frame
  1. sets ``qpos`` and runs ``mj_forward`` (kinematics only) on its own ``MjData``,
  2. moves the drawn floor plane (``data.geom_xpos``, after the kinematics) under the robot, by a whole number of
     checker tiles so the pattern stays fixed in the world (the plane is finite, 40 m in the MJCF; a fast policy
     runs ~950 m in 1,000 steps),
  3. adds distance markers to the scene: a thin post every metre behind the robot, a taller red one every 5 m,
     labelled with its distance (the posts alias at speed: 1.6 m per frame at 16 m/s; the labels and caption do not),
  4. renders from the model's tracking camera, without shadows (they cost ~6x the time with software OpenGL;
     the floor's reflection stays), and writes ``x``, the speed over the last second and the time on the image.
:func:`write_gif` writes the frames as an animated GIF, atomically.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Sequence

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; read when MuJoCo is first imported
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw  # noqa: E402

from cheetah_jax.io import atomic_write_bytes  # noqa: E402

MINOR_MARKER_M = 1.0  # spacing of the small distance posts
MAJOR_EVERY = 5  # every 5th post is a tall red one
MARKER_Y = 0.6  # posts stand behind the robot (the camera looks along +y)
SPEED_WINDOW_S = 1.0  # the caption's speed: distance over the last second
MARKER_RANGE_M = 4.0  # posts are drawn this far either side of the robot (the view spans about +-1.5 m)


def _floor_geom(model: mujoco.MjModel) -> int:
    """Index of the model's (first) plane geom."""
    planes = np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)
    if planes.size == 0:
        raise ValueError("the model has no plane geom to draw as the floor")
    return int(planes[0])


def _tile_period(model: mujoco.MjModel, floor: int) -> float:
    """Length along x after which the floor's texture repeats (its whole extent if it has no material)."""
    extent = 2.0 * float(model.geom_size[floor, 0])
    material = model.geom_matid[floor]
    if material < 0:
        return extent
    repeat = float(model.mat_texrepeat[material, 0])
    return 1.0 / repeat if model.mat_texuniform[material] else extent / repeat


def _add_post(scene: mujoco.MjvScene, x: float, height: float, rgba: Sequence[float]) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_BOX,
                        np.array([0.015, 0.015, height / 2]), np.array([x, MARKER_Y, height / 2]),
                        np.eye(3).ravel(), np.asarray(rgba, dtype=np.float32))
    scene.ngeom += 1


def _add_markers(scene: mujoco.MjvScene, x_robot: float) -> None:
    first = int(np.floor((x_robot - MARKER_RANGE_M) / MINOR_MARKER_M))
    last = int(np.ceil((x_robot + MARKER_RANGE_M) / MINOR_MARKER_M))
    for k in range(first, last + 1):
        if k % MAJOR_EVERY == 0:
            _add_post(scene, k * MINOR_MARKER_M, 0.5, (0.85, 0.1, 0.1, 1.0))
        else:
            _add_post(scene, k * MINOR_MARKER_M, 0.2, (0.1, 0.1, 0.1, 1.0))


def _annotate(frame: np.ndarray, text: str, labels: list[tuple[float, float, str]]) -> np.ndarray:
    """The frame with a caption bar on top and each ``(u, v, text)`` label written at pixel ``(u, v)``."""
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    for u, v, label in labels:
        if 0 <= u < image.width and 14 <= v < image.height:
            left, top = u - 3 * len(label), v - 13
            draw.rectangle((left - 2, top, left + 6 * len(label) + 1, top + 11), fill=(255, 255, 255))
            draw.text((left, top), label, fill=(200, 0, 0))
    draw.rectangle((0, 0, image.width, 14), fill=(255, 255, 255))
    draw.text((4, 2), text, fill=(0, 0, 0))
    return np.asarray(image)


def _major_post_labels(model: mujoco.MjModel, data: mujoco.MjData, camera: int, x_robot: float, height: int,
                       width: int) -> list[tuple[float, float, str]]:
    """Pixel positions of the tops of the tall posts (pinhole projection through the camera) and their distance."""
    position, axes = data.cam_xpos[camera], data.cam_xmat[camera].reshape(3, 3)  # columns: right, up, backward
    focal = 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[camera]) / 2)
    spacing = MINOR_MARKER_M * MAJOR_EVERY
    labels = []
    first, last = np.floor((x_robot - MARKER_RANGE_M) / spacing), np.ceil((x_robot + MARKER_RANGE_M) / spacing)
    for k in range(int(first), int(last) + 1):
        right, up, back = axes.T @ (np.array([k * spacing, MARKER_Y, 0.5]) - position)
        if back < 0:  # in front of the camera
            labels.append((width / 2 + focal * right / -back, height / 2 - focal * up / -back, f"{k * spacing:.0f} m"))
    return labels


def render_frames(model: mujoco.MjModel, qpos: np.ndarray, dt: float, height: int = 240, width: int = 320,
                  camera: str = "track") -> list[np.ndarray]:
    """RGB frames (``height x width x 3`` uint8) of the trajectory ``qpos`` (``T x nq``, one row per ``dt`` seconds).

    ``qpos[:, 0]`` is the torso's forward position (the half-cheetah's ``rootx``); the caption shows it, the speed
    ``(x_t - x_{t-w}) / (w dt)`` over the last ``SPEED_WINDOW_S`` and the time.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"qpos has shape {qpos.shape}: expected (T, {model.nq})")
    camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if camera_id < 0:
        raise ValueError(f"the model has no camera '{camera}'")
    window = max(1, round(SPEED_WINDOW_S / dt))
    floor = _floor_geom(model)
    period = _tile_period(model, floor)
    floor_x0 = float(model.geom_pos[floor, 0])
    data = mujoco.MjData(model)
    frames = []
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        for t, q in enumerate(qpos):
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            x = float(q[0])
            data.geom_xpos[floor, 0] = floor_x0 + period * np.round(x / period)
            renderer.update_scene(data, camera=camera)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0  # shadows cost ~85 % of a software-GL frame
            _add_markers(renderer.scene, x)
            back = max(0, t - window)
            speed = (x - qpos[back, 0]) / ((t - back) * dt) if t else 0.0
            labels = _major_post_labels(model, data, camera_id, x, height, width)
            frames.append(_annotate(renderer.render(), f"x {x:6.1f} m  v {speed:5.2f} m/s  t {t * dt:4.1f} s", labels))
    return frames


def write_gif(path: str | Path, frames: Sequence[np.ndarray], frame_duration_s: float) -> Path:
    """Write ``frames`` as a looping animated GIF, ``frame_duration_s`` seconds per frame, atomically."""
    if not frames:
        raise ValueError("no frames to write")
    images = [Image.fromarray(frame) for frame in frames]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:],
                   duration=round(1000 * frame_duration_s), loop=0)
    return atomic_write_bytes(path, buffer.getvalue())
