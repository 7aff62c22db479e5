"""Reinforcement learning in Brax: an SB3 VecEnv, behaviour cloning from planned demonstrations, DAPG and RLPD-style
warm starts that keep the demonstrations, training, evaluation.

Importing this package registers the Brax environment ``halfcheetah_v5`` (:mod:`cheetah_jax.rl.envs`) and, for
GIF rendering without a display, defaults ``MUJOCO_GL`` to ``egl`` before MuJoCo is first imported.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from cheetah_jax.rl import envs  # noqa: E402,F401  (registers halfcheetah_v5)
