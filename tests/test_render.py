"""The GIF renderer: ground under the robot wherever it runs, the physics model left untouched."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from etils import epath  # noqa: E402
from PIL import Image  # noqa: E402

from cheetah_jax import render  # noqa: E402


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(epath.resource_path("brax") / "envs/assets/half_cheetah.xml"))


def test_floor_follows_the_robot_far_beyond_the_plane_and_the_model_is_unchanged(model, tmp_path):
    floor_before = model.geom_pos.copy()
    qpos = np.zeros((3, model.nq))
    qpos[:, 0] = [0.0, 500.0, 1000.0]  # the MJCF's plane ends at 40 m
    frames = render.render_frames(model, qpos, dt=10.0, height=96, width=128)
    assert [f.shape for f in frames] == [(96, 128, 3)] * 3
    for frame in frames:  # the checker floor fills the bottom of the picture: dark and light squares
        bottom = frame[-24:].mean(axis=2)
        assert bottom.min() < 60 and bottom.max() > 180
    np.testing.assert_array_equal(model.geom_pos, floor_before)
    path = render.write_gif(tmp_path / "x.gif", frames, 0.1)
    assert Image.open(path).n_frames == 3


def test_bad_trajectory_shape_is_refused(model):
    with pytest.raises(ValueError, match="expected"):
        render.render_frames(model, np.zeros((2, 3)), dt=0.1)
