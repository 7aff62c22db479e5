"""Quality of a tracked (or baseline) episode: return, speed, tracking errors, falls.

Tracking errors are root-mean-square over the T steps, comparing the state after step k with the
reference at time (k + 1) dt:
  body_y, body_theta   the body point r = o + R(pitch) com_offset (height) and theta = -rooty;
  body_x_drift         x(T) - x(0) minus the planned advance (m; the reference is not re-anchored);
  feet                 contact point (foot tip minus one capsule radius) relative to the torso
                       origin, world axes, per leg: the leg's shape, independent of body drift;
  joints               the six joint angles (rad).
Over time (`window_metrics`), per window of WINDOW_STEPS steps: return, mean forward speed against the
reference's, pitch rms error, and how far the torso origin is behind the reference's at the window's end: when a
tracker loses its reference, and what it does after.
A fall is a step whose torso pitch exceeds FALL_PITCH in magnitude (the cheetah turning onto its
back or nose) or whose torso origin drops below FALL_HEIGHT (lying on the ground; standing with zero
action it rests at 0.57 m).
"""

from __future__ import annotations

import numpy as np

from cheetah_jax import kinematics as kin
from cheetah_jax.brax_bridge.retarget import Reference

FALL_PITCH = 1.0  # rad
FALL_HEIGHT = 0.25  # m, torso origin above the floor
WINDOW_STEPS = 100  # env steps per window of `window_metrics` (5 s)


def contact_points(qpos: np.ndarray, model: kin.CheetahModel) -> np.ndarray:
    """Feet contact points relative to the torso origin, world axes: (T, 2 legs, 2)."""
    pitch = qpos[:, 2]
    tips = [kin.rotate(pitch, kin.foot_tip(leg, qpos[:, list(leg.qpos_index)])) for leg in model.legs]
    return np.stack(tips, axis=1) - np.array([0.0, model.foot_radius])


def falls(qpos: np.ndarray, model: kin.CheetahModel) -> np.ndarray:
    """Boolean (T,) per state: fallen by the module's criterion."""
    height = qpos[:, 1] + model.torso_height
    return (np.abs(qpos[:, 2]) > FALL_PITCH) | (height < FALL_HEIGHT)


def episode_metrics(rewards, qpos, dt: float, model: kin.CheetahModel | None = None) -> dict:
    """Return, mean forward speed and falls of one episode (qpos (T+1, 9), rewards (T,))."""
    model = model or kin.load_model()
    rewards, qpos = np.asarray(rewards, float), np.asarray(qpos, float)
    fallen = falls(qpos, model)
    return {
        "return": float(rewards.sum()),
        "mean_speed": float((qpos[-1, 0] - qpos[0, 0]) / (len(rewards) * dt)),
        "fell": bool(fallen.any()),
        "first_fall_step": int(np.argmax(fallen)) if fallen.any() else None,
        "min_torso_height": float((qpos[:, 1] + model.torso_height).min()),
        "max_abs_pitch": float(np.abs(qpos[:, 2]).max()),
    }


def tracking_metrics(qpos, ref: Reference, model: kin.CheetahModel | None = None) -> dict:
    """RMS tracking errors of the states after each step against the reference (module docstring)."""
    model = model or kin.load_model()
    states = np.asarray(qpos, float)
    qpos, want = states[1:], ref.qpos[1:]

    def rms(e):
        return float(np.sqrt(np.mean(np.square(e))))

    body_y = qpos[:, 1] + model.torso_height + kin.rotate(qpos[:, 2], np.broadcast_to(model.com_offset, (len(qpos), 2)))[:, 1]
    feet_err = contact_points(qpos, model) - contact_points(want, model)
    advance = (states[-1, 0] - states[0, 0]) - (ref.qpos[-1, 0] - ref.qpos[0, 0])
    return {
        "plan_speed": ref.plan_speed,
        "body_y_rms": rms(body_y - ref.body[1:, 1]),
        "body_theta_rms": rms(-qpos[:, 2] - ref.body[1:, 2]),
        "body_x_drift": float(advance),
        "feet_rms": {leg.name: rms(feet_err[:, i]) for i, leg in enumerate(model.legs)},
        "joints_rms": rms(qpos[:, kin.N_ROOT :] - want[:, kin.N_ROOT :]),
    }


def window_metrics(rewards, qpos, qvel, ref: Reference, window: int = WINDOW_STEPS, phase=None) -> list[dict]:
    """The episode (rewards (T,), states qpos, qvel (T+1, 9)) in windows of ``window`` steps against the reference
    (module docstring); the last window may be shorter. With ``phase`` (T,), the target each step followed (a
    tracker that reads its phase off the state, on a reference that does not repeat), each window also gives
    ``phase_lead_steps``: how many steps its last followed target is ahead of the clock's (negative: behind)."""
    rewards, qpos, qvel = np.asarray(rewards, float), np.asarray(qpos, float), np.asarray(qvel, float)
    rows = []
    for start in range(0, len(rewards), window):
        steps = slice(start + 1, min(start + window, len(rewards)) + 1)  # the states after the window's steps
        pitch_error = qpos[steps, 2] - ref.qpos[steps, 2]
        rows.append({"first_step": start, "return": float(rewards[start:start + window].sum()),
                     "mean_speed": float(qvel[steps, 0].mean()), "reference_speed": float(ref.qvel[steps, 0].mean()),
                     "pitch_rms": float(np.sqrt(np.mean(np.square(pitch_error)))),
                     "behind_m": float(ref.qpos[steps.stop - 1, 0] - qpos[steps.stop - 1, 0])})
        if phase is not None:
            rows[-1]["phase_lead_steps"] = int(phase[steps.stop - 2]) - (steps.stop - 2)
    return rows
