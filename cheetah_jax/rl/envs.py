"""``halfcheetah_v5``: Brax's half-cheetah task on Gymnasium's ``HalfCheetah-v5`` model, registered with Brax.

Brax's stock ``halfcheetah`` model lets the torso and shins pass through the floor (``contype="0"`` on every geom
but head, thighs and feet) and runs 4 contact-solver iterations; policies trained on it run at 16-19 m/s there and
at ~2 m/s in MuJoCo. This environment keeps everything of the task (observation ``q[1:] ++ qd`` of 17 values,
6 actions in [-1, 1], reward ``v_x - 0.1 |a|^2``, dt = 5 x 0.01 s, reset noise U(+-0.1) on q and N(0, 0.1^2) on qd,
no termination) and swaps the model for the one installed with Gymnasium
(``gymnasium/envs/mujoco/assets/half_cheetah.xml``: every geom collides, MuJoCo's default solver), on the backend
and solver settings chosen by measurement in ``benchmarks/env_transfer.py`` (``results/envs/README.md``).

``import cheetah_jax.rl`` registers it: ``brax.envs.get_environment("halfcheetah_v5")``.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import jax
import jax.numpy as jnp
import mujoco
from brax import envs
from brax.envs.base import PipelineEnv, State
from brax.envs.half_cheetah import Halfcheetah
from brax.io import mjcf

ENV_NAME = "halfcheetah_v5"
GYMNASIUM_XML = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "half_cheetah.xml"
BACKEND = "mjx"  # generalized goes NaN under trained policies on this model (results/envs/README.md)
# Newton solver limits: 4/4 gave the same returns as MuJoCo's defaults 100/50 and 1.85x the throughput; 1/1 lost
# 18 % of the return (results/envs/README.md).
SOLVER_ITERATIONS = 4
SOLVER_LS_ITERATIONS = 4
BRAX_ENVS = ("halfcheetah", ENV_NAME)  # the stock model and this one
BACKENDS = ("mjx", "generalized")  # the two that model the joint springs (spring/positional collapse the legs)


def gymnasium_model(iterations: int = SOLVER_ITERATIONS, ls_iterations: int = SOLVER_LS_ITERATIONS) -> mujoco.MjModel:
    """Gymnasium's half-cheetah ``MjModel`` with the given constraint-solver (and line-search) iteration limits."""
    if iterations < 1 or ls_iterations < 1:
        raise ValueError(f"solver iterations ({iterations}, {ls_iterations}) must be >= 1")
    model = mujoco.MjModel.from_xml_path(str(GYMNASIUM_XML))
    model.opt.iterations = iterations
    model.opt.ls_iterations = ls_iterations
    return model


class HalfcheetahV5(Halfcheetah):
    """Brax's ``Halfcheetah`` task (reset, step, reward, observation: inherited) on Gymnasium's ``HalfCheetah-v5`` model."""

    def __init__(self, backend: str = BACKEND, iterations: int = SOLVER_ITERATIONS,
                 ls_iterations: int = SOLVER_LS_ITERATIONS, forward_reward_weight: float = 1.0,
                 ctrl_cost_weight: float = 0.1, reset_noise_scale: float = 0.1, **kwargs):
        if backend not in BACKENDS:
            raise ValueError(f"backend '{backend}' does not model the joint springs: choose one of {list(BACKENDS)}")
        sys = mjcf.load_model(gymnasium_model(iterations, ls_iterations))
        PipelineEnv.__init__(self, sys=sys, backend=backend, n_frames=kwargs.pop("n_frames", 5), **kwargs)
        self._forward_reward_weight = forward_reward_weight
        self._ctrl_cost_weight = ctrl_cost_weight
        self._reset_noise_scale = reset_noise_scale
        self._exclude_current_positions_from_observation = True

    def step(self, state: State, action: jax.Array) -> State:
        """Brax's half-cheetah step, the action cast to the simulation's float type (float64 under jax_enable_x64)."""
        return super().step(state, jnp.asarray(action, state.pipeline_state.ctrl.dtype))


envs.register_environment(ENV_NAME, HalfcheetahV5)
