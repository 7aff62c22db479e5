"""The half-cheetah's MJCF read with ``mujoco`` at q = 0: which model file an environment uses, and the rigid-body
numbers the planner's robot is derived from (:mod:`cheetah_jax.robot` states how).

m = total mass; I = composite pitch inertia of all bodies about the composite CoM (parallel-axis theorem); the
composite CoM's position from the torso origin in the torso frame; the thigh joint anchors (hips); each foot's
contact point, the lower tip of its foot capsule one radius below the tip centre. Planar: x forward, y up.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import importlib.util
from pathlib import Path

import numpy as np

from cheetah_jax.config import ConfigError
from cheetah_jax.io import silence_fd

_FEET = {"front": ("fthigh", "ffoot"), "hind": ("bthigh", "bfoot")}


#: Where each RL environment's MJCF lives: (package, path inside it). Both models have the same bodies, masses and
#: geometry (they differ in which geoms collide and in the contact solver), so they give the same robot numbers.
MODEL_XML = {"halfcheetah": ("brax", "envs/assets/half_cheetah.xml"),
             "halfcheetah_v5": ("gymnasium", "envs/mujoco/assets/half_cheetah.xml")}


def model_xml(model: str = "halfcheetah") -> Path:
    """The MJCF of the RL environment ``model``, located without importing its package (slow and noisy)."""
    package, inside = MODEL_XML[model]
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError(f"{package} is not installed: install the project (pip install -e .) or set robot.mjcf")
    return Path(next(iter(spec.submodule_search_locations))) / inside


def brax_half_cheetah_xml() -> Path:
    """Brax's half-cheetah MJCF (the stock ``halfcheetah`` environment's)."""
    return model_xml("halfcheetah")


@dataclasses.dataclass(frozen=True)
class MjcfGeometry:
    """Values read off the compiled model at q = 0 (planar: (x, z) becomes (x, y))."""

    mass: float
    pitch_inertia: float
    gravity: float
    friction: float
    com_offset: tuple[float, float]
    hip: dict[str, tuple[float, float]]  # torso frame, from the torso origin
    contact_point: dict[str, tuple[float, float]]  # torso frame, from the torso origin, q = 0


@functools.lru_cache(maxsize=4)
def mjcf_geometry(path: str | None = None) -> MjcfGeometry:
    """The numbers of the MJCF at ``path`` (default Brax's half-cheetah), read once per file content and MuJoCo
    version across processes (:func:`cheetah_jax.compilation.kept`): a second plan command neither imports MuJoCo
    nor compiles the model."""
    from cheetah_jax.compilation import kept

    xml = Path(path) if path else brax_half_cheetah_xml()
    key = ("mjcf geometry", hashlib.sha256(xml.read_bytes()).hexdigest(), importlib.metadata.version("mujoco"))
    return kept(key, lambda: _read_geometry(xml), "the MJCF's rigid-body numbers")


def _read_geometry(xml: Path) -> MjcfGeometry:
    import mujoco

    with silence_fd(2):  # the MJCF's deprecated `settotalmass` makes MuJoCo print a warning at compile time
        model = mujoco.MjModel.from_xml_path(str(xml))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    torso = model.body("torso").id
    origin = data.xpos[torso][[0, 2]]
    bodies = range(1, model.nbody)
    mass = float(sum(model.body_mass[b] for b in bodies))
    com = sum(model.body_mass[b] * data.xipos[b] for b in bodies) / mass
    inertia = 0.0
    for b in bodies:
        rot = data.ximat[b].reshape(3, 3)
        inertia_world = rot @ np.diag(model.body_inertia[b]) @ rot.T
        arm = data.xipos[b] - com
        inertia += inertia_world[1, 1] + model.body_mass[b] * (arm[0] ** 2 + arm[2] ** 2)
    hips, contacts = {}, {}
    for foot, (thigh, foot_geom) in _FEET.items():
        hips[foot] = tuple(float(v) for v in data.xanchor[model.joint(thigh).id][[0, 2]] - origin)
        gid = model.geom(foot_geom).id
        radius, half_length = model.geom_size[gid][:2]
        axis = data.geom_xmat[gid].reshape(3, 3)[:, 2]
        ends = [data.geom_xpos[gid] + s * half_length * axis for s in (1.0, -1.0)]
        tip = min(ends, key=lambda p: p[2]) - np.array([0.0, 0.0, radius])
        contacts[foot] = tuple(float(v) for v in tip[[0, 2]] - origin)
    floor = model.geom("floor").id
    return MjcfGeometry(
        mass=mass,
        pitch_inertia=float(inertia),
        gravity=float(-model.opt.gravity[2]),
        friction=float(model.geom_friction[floor][0]),
        com_offset=tuple(float(v) for v in com[[0, 2]] - origin),
        hip=hips,
        contact_point=contacts,
    )
