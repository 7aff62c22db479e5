"""Track a Brax reference with joint PD + feed-forward and record real Brax transitions.

Action of step k (targets are the reference at time (k + 1) dt, the state the step produces):

    tau = s (K q* + D qd*)                    spring and damping feed-forward (MJCF stiffness K,
                                              damping D: the torque that holds q* against them)
        + f (-J(q*)^T F*)                      planned ground force of stance legs (J: foot tip
                                              Jacobian, world frame; the motors push the foot so
                                              that the ground pushes back with F*)
        + Kp (q* - q) + Kd (qd* - qd)          joint PD
        + c_leg [kp_pitch (p - p*) + kd_pitch (w - w*)] on each stance hip (pitch p = rooty,
                                              w its rate; a stance hip torque turns the torso the
                                              other way, so it corrects pitch through the ground)
    a = clip(tau / gear, -1, 1)

The feed-forward torques depend on the reference only and are precomputed (`feedforward`); the
rollout is one `lax.scan` over env steps, jitted, and vmaps over `Gains` for tuning.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax import kinematics as kin
from cheetah_jax.brax_bridge.retarget import Reference

ENV_NAME = "halfcheetah"  # the default: Brax's stock half-cheetah
BACKEND = "generalized"
ENVS = ("halfcheetah", "halfcheetah_v5")  # stock Brax model; Gymnasium's HalfCheetah-v5 model (cheetah_jax.rl.envs)
HIP_ACTIONS = (0, 3)  # bthigh, fthigh in the action vector


def make_env(env_name: str = ENV_NAME):
    """The Brax half-cheetah `env_name` (standard reward, dt = 0.05 s): the stock one on the generalized backend,
    or `halfcheetah_v5` on the backend and solver settings it registers with (mjx)."""
    import brax.envs

    if env_name not in ENVS:
        raise ValueError(f"env '{env_name}': choose one of {list(ENVS)}")
    if env_name == ENV_NAME:
        return brax.envs.get_environment(ENV_NAME, backend=BACKEND)
    import cheetah_jax.rl  # noqa: F401  (registers halfcheetah_v5)

    return brax.envs.get_environment(env_name)


def load_model(env_name: str = ENV_NAME) -> kin.CheetahModel:
    """Kinematics of the env's own MJCF (the stock model's is `kin.load_model()`)."""
    if env_name == ENV_NAME:
        return kin.load_model()
    from cheetah_jax.mjcf import model_xml

    return kin.load_model(str(model_xml(env_name)))


class Gains(NamedTuple):
    """Controller gains (a pytree; stack leaves to vmap over gain sets)."""

    kp: jax.Array  # (6,) N m / rad
    kd: jax.Array  # (6,) N m s / rad
    spring_ff: jax.Array  # () scale of the spring + damping feed-forward
    force_ff: jax.Array  # () scale of the planned-force feed-forward
    kp_pitch: jax.Array  # () N m / rad on stance hips
    kd_pitch: jax.Array  # () N m s / rad on stance hips

    @classmethod
    def make(cls, kp, kd, spring_ff=1.0, force_ff=1.0, kp_pitch=0.0, kd_pitch=0.0) -> "Gains":
        def vec(v):
            return jnp.broadcast_to(jnp.asarray(v, float), (6,))

        def sca(v):
            return jnp.asarray(v, float)

        return cls(vec(kp), vec(kd), sca(spring_ff), sca(force_ff), sca(kp_pitch), sca(kd_pitch))

    def to_dict(self) -> dict:
        return {k: np.asarray(v).tolist() for k, v in self._asdict().items()}


class Targets(NamedTuple):
    """Per-step controller inputs from the reference, index k = target of step k (time (k+1) dt)."""

    qpos: jax.Array  # (T, 9)
    qvel: jax.Array  # (T, 9)
    contact: jax.Array  # (T, 2) leg order (back, front)
    tau_spring: jax.Array  # (T, 6)
    tau_force: jax.Array  # (T, 6)


def feedforward(ref: Reference, model: kin.CheetahModel | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Spring/damping and planned-force feed-forward torques (T+1, 6) for every reference sample."""
    model = model or kin.load_model()
    joints, rates = ref.qpos[:, kin.N_ROOT :], ref.qvel[:, kin.N_ROOT :]
    tau_spring = model.stiffness * joints + model.damping * rates
    pitch = ref.qpos[:, 2]
    tau_force = []
    for i, leg in enumerate(model.legs):
        q_leg = ref.qpos[:, list(leg.qpos_index)]
        jac_world = kin.rotate(pitch[:, None], np.swapaxes(kin.tip_jacobian(leg, q_leg), -1, -2))  # (T+1, 3, 2)
        tau_force.append(-np.einsum("tjc,tc->tj", jac_world, ref.force[:, i]))
    return tau_spring, np.concatenate(tau_force, axis=-1)


def targets(ref: Reference, model: kin.CheetahModel | None = None) -> Targets:
    tau_spring, tau_force = feedforward(ref, model)
    step = slice(1, None)
    return Targets(
        *(jnp.asarray(a[step], float) for a in (ref.qpos, ref.qvel, ref.contact, tau_spring, tau_force))
    )


def control(gains: Gains, gear: jax.Array, q: jax.Array, qd: jax.Array, target: Targets) -> jax.Array:
    """Action for one step (see the module docstring); q, qd are the full generalized state (9,)."""
    joints, rates = q[kin.N_ROOT :], qd[kin.N_ROOT :]
    tau = (
        gains.spring_ff * target.tau_spring
        + gains.force_ff * target.tau_force
        + gains.kp * (target.qpos[kin.N_ROOT :] - joints)
        + gains.kd * (target.qvel[kin.N_ROOT :] - rates)
    )
    pitch_torque = gains.kp_pitch * (q[2] - target.qpos[2]) + gains.kd_pitch * (qd[2] - target.qvel[2])
    tau = tau.at[jnp.array(HIP_ACTIONS)].add(target.contact * pitch_torque)
    return jnp.clip(tau / gear, -1.0, 1.0)


class Rollout(NamedTuple):
    """Recorded transitions of one episode (T steps) and the full generalized states (T+1)."""

    obs: jax.Array  # (T, 17)
    actions: jax.Array  # (T, 6)
    rewards: jax.Array  # (T,)
    next_obs: jax.Array  # (T, 17)
    dones: jax.Array  # (T,) the env's own done flags (the half-cheetah never terminates)
    qpos: jax.Array  # (T+1, 9)
    qvel: jax.Array  # (T+1, 9)
    phase: jax.Array | None = None  # (T,) the target index each step followed (MPC tracker; None: target k at step k)


def initial_state(env, key: jax.Array, ref_qpos0=None, ref_qvel0=None):
    """Env state from a seeded standard reset, or from the reference's first sample when given."""
    state = env.reset(key)
    if ref_qpos0 is None:
        return state
    pipeline_state = env.pipeline_init(jnp.asarray(ref_qpos0, float), jnp.asarray(ref_qvel0, float))
    return state.replace(pipeline_state=pipeline_state, obs=env._get_obs(pipeline_state))


def _scan_actions(env, state, step_inputs, policy) -> Rollout:
    """One step per row of ``step_inputs`` with the action ``policy(env_state, row)``."""
    def step(state, inputs):
        ps = state.pipeline_state
        action = policy(state, inputs)
        nxt = env.step(state, action)
        return nxt, (state.obs, action, nxt.reward, nxt.obs, nxt.done, ps.q, ps.qd)

    last, (obs, actions, rewards, next_obs, dones, q, qd) = jax.lax.scan(step, state, step_inputs)
    qpos = jnp.concatenate([q, last.pipeline_state.q[None]])
    qvel = jnp.concatenate([qd, last.pipeline_state.qd[None]])
    return Rollout(obs, actions, rewards, next_obs, dones, qpos, qvel)


def make_tracker(env):
    """jit(rollout(gains, targets, state0) -> Rollout) tracking `targets` from `state0`."""
    gear = jnp.asarray(env.sys.actuator.gear, float)

    def rollout(gains: Gains, tgt: Targets, state0) -> Rollout:
        def pd(state, t):
            return control(gains, gear, state.pipeline_state.q, state.pipeline_state.qd, t)

        return _scan_actions(env, state0, tgt, pd)

    return jax.jit(rollout)


def make_open_loop(env):
    """jit(rollout(actions (T, 6), state0) -> Rollout) replaying fixed actions (baselines)."""

    def rollout(actions: jax.Array, state0) -> Rollout:
        return _scan_actions(env, state0, actions, lambda state, a: a)

    return jax.jit(rollout)


def make_policy_rollout(env, policy, steps: int):
    """jit(rollout(params, state0) -> Rollout of `steps` steps) of an observation policy ``policy(params, obs) ->
    action`` in closed loop (e.g. a trained RL policy, `cheetah_jax.rl.jax_policy.policy_action`)."""

    def rollout(params, state0) -> Rollout:
        return _scan_actions(env, state0, jnp.arange(steps), lambda state, _: policy(params, state.obs))

    return jax.jit(rollout)
