"""Condition ``imitate``: RL whose training reward also pays for following the plan's reference (DeepMimic-style).

No tracker and no demonstration run: the reference comes from the plan alone. One cycle of the periodic plan is
retargeted to Brax coordinates at the env's ``dt`` (:func:`cheetah_jax.brax_bridge.retarget.retarget`), giving
``C`` reference poses ``p_c = (rootz, rooty, 6 joint angles)`` (``qpos[1:]``, the first 8 observation entries of
the half-cheetah). The training reward of a step that lands in observation ``s'`` is

    r = r_task + w(t) * exp(-k * min_c sum_j W_j (s'_j - p_{c,j})^2),

the DeepMimic pose term (``k = 2``) against the reference pose of the phase the robot is nearest to: the policy
sees no clock, so the phase is read from the pose itself (the closest of the cycle's poses), and the same policy
runs unchanged in ``halfcheetah_v5`` and MuJoCo. ``W`` weighs height (m), pitch (rad) and the joints (rad):
``w_height``, ``w_pitch`` and ``w_joints`` per coordinate. Speed is left to the task reward (the plan may be slower
than what RL reaches; a pose is matched whatever the pace).

The weight decays linearly to zero, ``w(t) = weight * max(0, 1 - t / decay_steps)`` with ``t`` the env steps so
far (all envs together), so from ``decay_steps`` on the learner optimises the task reward alone, as scratch does.
Evaluations always use the task reward (the evaluation env is unwrapped), and the term's weight and mean pose
reward are logged (``imitate/weight``, ``imitate/pose_reward``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from cheetah_jax.config import ConfigError

POSE_SIZE = 8  # observation entries 0..7: rootz, rooty, 6 joint angles (= qpos[1:])
POSE_SHARPNESS = 2.0  # DeepMimic's pose reward exp(-2 sum (q - q_ref)^2)


@dataclasses.dataclass(frozen=True)
class ImitateConfig:
    plan: str = ""  # the plan file whose reference is followed (a periodic plan, e.g. results/demos/v5/plans/v2.50.json)
    weight: float = 1.0  # initial weight of the pose term (the task reward is about 1 per step at 1 m/s)
    decay_steps: int = 200_000  # env steps over which the weight falls linearly to zero
    w_height: float = 1.0  # weight of the torso height error (m^-2)
    w_pitch: float = 1.0  # weight of the pitch error (rad^-2)
    w_joints: float = 1.0  # weight of each joint-angle error (rad^-2)

    def validate(self) -> None:
        if self.weight < 0 or self.decay_steps < 1 or min(self.w_height, self.w_pitch, self.w_joints) < 0:
            raise ConfigError(f"warmstart.imitate = {self} is impossible: it needs weight >= 0, decay_steps >= 1 "
                              "and non-negative pose weights")

    def weight_at(self, timesteps: int) -> float:
        return self.weight * max(0.0, 1.0 - timesteps / self.decay_steps)

    @property
    def coordinate_weights(self) -> np.ndarray:
        return np.array([self.w_height, self.w_pitch] + [self.w_joints] * (POSE_SIZE - 2))


def reference_poses(plan_file: str, env_name: str) -> np.ndarray:
    """One cycle of the plan's reference as poses ``(C, 8)``: rootz, rooty and the joints at each env step."""
    from cheetah_jax.brax_bridge import retarget, tracking
    from cheetah_jax.plan import load_plan

    try:
        plan = load_plan(plan_file)
    except FileNotFoundError:
        raise ConfigError(f"warmstart.imitate.plan = '{plan_file}' does not exist: give a plan file "
                          "(cheetah-jax plan ... writes one; results/demos/v5/plans/ holds the gait table's)") from None
    traj = retarget.trajectory_from_plan(plan)
    if not traj.periodic:
        raise ConfigError(f"warmstart.imitate.plan = '{plan_file}' is not periodic: imitate follows a gait cycle, "
                          "give a periodic plan")
    env = tracking.make_env(env_name)
    dt = float(env.dt)
    steps = traj.cycle_steps(dt)
    reference = retarget.retarget(traj, steps - 1, dt, tracking.load_model(env_name))
    return reference.qpos[:, 1:].astype(np.float32)


def pose_reward(obs: np.ndarray, poses: np.ndarray, coordinate_weights: np.ndarray) -> np.ndarray:
    """``exp(-k min_c sum_j W_j (obs_j - poses_cj)^2)`` per row of ``obs`` (n, >= 8)."""
    error = obs[:, None, :POSE_SIZE] - poses[None]
    distance = np.min(np.sum(coordinate_weights * error**2, axis=-1), axis=1)
    return np.exp(-POSE_SHARPNESS * distance)


class ImitationReward(VecEnvWrapper):
    """Adds ``w(t) * pose_reward`` to every step's reward (module docstring); ``timesteps`` counts env steps and is
    set from the model's own count when a run resumes."""

    def __init__(self, venv: VecEnv, poses: np.ndarray, cfg: ImitateConfig, timesteps: int = 0):
        super().__init__(venv)
        self.poses, self.cfg, self.timesteps = poses, cfg, timesteps
        self.last_weight, self.last_pose_reward = cfg.weight_at(timesteps), 0.0

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        landed = obs.copy()  # where each step landed: a truncated episode's last observation, not the next reset's
        for i in np.flatnonzero(dones):
            landed[i] = infos[i]["terminal_observation"]
        self.last_weight = self.cfg.weight_at(self.timesteps)
        pose = pose_reward(landed, self.poses, self.cfg.coordinate_weights)
        self.last_pose_reward = float(pose.mean())
        self.timesteps += self.num_envs
        return obs, (rewards + self.last_weight * pose).astype(np.float32), dones, infos
