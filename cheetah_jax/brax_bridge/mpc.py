"""Model-predictive tracking of a plan reference: sampling-based MPC (MPPI) over vmapped Brax rollouts.

The tracker plans residual actions on top of the PD + feed-forward law of `tracking` (`tracking.control`):
the action of step k is

    a_k = clip(pd(q_k, qd_k; target_k) + u_k, -1, 1)

where `pd` is the joint PD + feed-forward action with the `Gains` given and `u` (H, 6) a residual sequence
over a receding horizon of H steps. Every `replan` env steps, from the current (real) env state s:

  1. draw M candidate sequences u^i = U + eps^i, eps^i ~ N(0, sigma^2) per step and action, i.i.d. or,
     with `noise_correlation` rho > 0, AR(1) in time (eps_h = rho eps_{h-1} + sqrt(1 - rho^2) sigma n_h,
     n_h ~ N(0, 1): smoother perturbations that persist over several steps), with two candidates fixed:
     eps^0 = 0 (the current plan U) and u^1 = 0 (plain PD + feed-forward);
  2. roll every candidate out for H steps in the env itself (one `jax.vmap` over candidates of a `lax.scan`,
     the feedback law closed at every step, so the candidates are feedback policies, not open-loop torques),
     with the cost
         J^i = sum_{h<H} [ -w_reward r_h                               (the env's own reward: progress, effort)
                          + w_joints |q_j,h - q*_j,h|^2                (six joint angles against the reference)
                          + w_pitch (p_h - p*_h)^2 + w_height (z_h - z*_h)^2
                          + w_speed (vx_h - vx*_h)^2
                          + w_fall [|p_h| > 1 or torso below 0.25 m] ] (the fall criterion of `quality`)
              - w_terminal_speed vx_H                                  (forward speed at the horizon's end: a
                                                                        crude value of the state left behind)
  3. MPPI update: w_i = softmax(-(J^i - min J) / (temperature * (std J + 1e-6))), U <- sum_i w_i u^i
     (`iterations` times, each with fresh noise around the updated U); with `elite = true` U is instead
     the best candidate's sequence (argmin J), which can only lower the predicted cost;
  4. apply the first `replan` actions of U with the feedback law in the env and record those transitions,
     then shift U by `replan` steps (zeros appended).

The reference window of a re-plan starts at step k of the targets (target k: the reference at time (k+1) dt).
With `phase = "clock"` (the default) k is the clock, r * replan in round r. With `phase = "state"` k is read off
the state (`reference_phase`): after the previous window's start k' the clock expects e = k' + replan, and

    k = 1 + argmin_{j in J} d(j),  d(j) = |q[1:] - q*_j[1:]|^2 + dt^2 |qd - qd*_j|^2   (`nearest_phase`)
    J = {e - 1 - phase_behind, ..., e - 1 + phase_ahead}

(the state is taken to be target j's, so what follows starts at j + 1; every coordinate but the forward
position, which the cost does not use either). A periodic reference of C env steps (the tracker's `cycle`
argument > 0) wraps: k is taken mod C (targets k and k + C are the same up to the forward position), so a
search window of C steps or more searches every phase. Any other reference (a policy's rollout) is searched only
around e, clipped to its ends, so the phase can slip ahead or behind the clock but cannot jump across the episode;
its first window starts at step 0 (the episode starts at the reference's first state, which is no target).
A robot knocked out of step then re-plans toward the part of the reference that matches its state instead of one
it can no longer reach.

The rollouts run in the very environment that records the demonstrations, so the predicted costs are
those of the real transitions; the recorded transitions are plain `env.step` calls from the true state
(one-step replay reproduces them). The whole episode -- planning and recording -- is one jitted
`lax.scan` over replanning rounds; `make_mpc_tracker(...)(gains, targets, state0, key)` returns a
`tracking.Rollout` like the PD tracker's, so the demos code records either. Targets must extend H steps
past the recorded steps (`horizon_pad`).

The same update labels a learner's states for DAgger (`make_mpc_labeller`): the learner drives, and at every state
it visits the MPC re-plans and its first action is the label; the reference window starts at the phase nearest
to the state (`nearest_phase`) rather than at the clock's step.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from cheetah_jax import kinematics as kin
from cheetah_jax.brax_bridge import quality
from cheetah_jax.brax_bridge.tracking import Gains, Rollout, Targets, control


PHASE_SOURCES = ("clock", "state")  # where a re-plan's reference window starts (module docstring)


@dataclasses.dataclass(frozen=True)
class MPCOptions:
    horizon: int = 10  # H: env steps of each candidate rollout (0.05 s each)
    samples: int = 32  # M: candidates per update (2 of them fixed: the current plan and plain PD)
    replan: int = 2  # env steps applied between re-plans
    iterations: int = 1  # MPPI updates per re-plan
    noise: float = 0.3  # sigma of the residual's sampling noise, action units
    noise_correlation: float = 0.0  # AR(1) coefficient of the noise along the horizon (0: i.i.d. per step)
    temperature: float = 0.1  # MPPI temperature, in units of the candidates' cost standard deviation
    elite: bool = False  # true: take the best candidate instead of the MPPI average
    w_reward: float = 1.0  # weight of the env reward (forward velocity - 0.1 |a|^2) per step
    w_joints: float = 1.0  # per rad^2 of joint-angle error
    w_pitch: float = 1.0  # per rad^2 of torso pitch error
    w_height: float = 1.0  # per m^2 of torso height error
    w_speed: float = 0.0  # per (m/s)^2 of forward-velocity error (0: progress only through the reward)
    w_fall: float = 100.0  # per step of a fallen state (quality's criterion)
    w_terminal_speed: float = 0.0  # per m/s of forward velocity at the end of the horizon
    phase: str = "clock"  # reference window at the clock's step ("clock") or at the state's nearest phase ("state")
    phase_behind: int = 3  # phase = "state": reference steps searched behind the clock's expected step
    phase_ahead: int = 3  # phase = "state": reference steps searched ahead of it
    seed: int = 0  # PRNG seed of the sampling noise (episode i uses seed + i)

    def validate(self) -> None:
        from cheetah_jax.config import ConfigError

        if self.horizon < 1 or self.replan < 1 or self.iterations < 1:
            raise ConfigError(f"mpc.horizon, mpc.replan, mpc.iterations must be >= 1 (got {self.horizon}, "
                              f"{self.replan}, {self.iterations})")
        if self.replan > self.horizon:
            raise ConfigError(f"mpc.replan = {self.replan} exceeds mpc.horizon = {self.horizon}: "
                              "the applied steps must lie inside the planned horizon")
        if self.samples < 3:
            raise ConfigError(f"mpc.samples = {self.samples}: use at least 3 (two candidates are fixed)")
        if not 0.0 <= self.noise_correlation < 1.0:
            raise ConfigError(f"mpc.noise_correlation = {self.noise_correlation}: use 0 <= rho < 1")
        if self.noise < 0 or self.temperature <= 0:
            raise ConfigError(f"mpc.noise = {self.noise} must be >= 0 and mpc.temperature = {self.temperature} > 0")
        if min(self.w_joints, self.w_pitch, self.w_height, self.w_speed, self.w_fall) < 0:
            raise ConfigError("mpc weights w_joints, w_pitch, w_height, w_speed, w_fall must be >= 0")
        if self.phase not in PHASE_SOURCES:
            raise ConfigError(f"mpc.phase = '{self.phase}': choose one of {list(PHASE_SOURCES)}")
        if self.phase_behind < 0 or self.phase_ahead < 0:
            raise ConfigError(f"mpc.phase_behind = {self.phase_behind} and mpc.phase_ahead = {self.phase_ahead} "
                              "must be >= 0 (reference steps searched around the clock's)")

    @property
    def horizon_pad(self) -> int:
        """Extra reference steps beyond the recorded ones that the last plans look ahead."""
        return self.horizon + self.replan


def step_cost(options: MPCOptions, torso_height: float, reward, q, qd, target: Targets):
    """Stage cost of the state (q, qd) after a step that earned `reward` (module docstring, step 2)."""
    joints = jnp.sum(jnp.square(q[kin.N_ROOT:] - target.qpos[kin.N_ROOT:]))
    fallen = (jnp.abs(q[2]) > quality.FALL_PITCH) | (q[1] + torso_height < quality.FALL_HEIGHT)
    return (-options.w_reward * reward + options.w_joints * joints
            + options.w_pitch * jnp.square(q[2] - target.qpos[2])
            + options.w_height * jnp.square(q[1] - target.qpos[1])
            + options.w_speed * jnp.square(qd[0] - target.qvel[0])
            + options.w_fall * fallen)


class _Carry(NamedTuple):
    state: object  # env state
    plan: jax.Array  # (H, 6) residual sequence
    key: jax.Array
    phase: jax.Array  # () int: the reference step the last window started at


def _window(tgt: Targets, start, length: int) -> Targets:
    return jax.tree.map(lambda a: jax.lax.dynamic_slice_in_dim(a, start, length), tgt)


def make_planner(env, options: MPCOptions, torso_height: float):
    """The two pieces every MPC use shares: ``act(gains, state, target_k, u_k)``, the feedback law plus a residual,
    and ``update(gains, state, window, plan, key) -> (plan, costs)``, one MPPI update of the residual sequence
    from ``state`` over the reference ``window`` (module docstring, steps 1-3)."""
    gear = jnp.asarray(env.sys.actuator.gear, float)
    H, M = options.horizon, options.samples

    def act(gains, state, tgt_k, u):
        ps = state.pipeline_state
        return jnp.clip(control(gains, gear, ps.q, ps.qd, tgt_k) + u, -1.0, 1.0)

    def candidate_cost(gains, state, window: Targets, u):
        def body(s, inputs):
            tgt_k, u_k = inputs
            nxt = env.step(s, act(gains, s, tgt_k, u_k))
            ps = nxt.pipeline_state
            return nxt, step_cost(options, torso_height, nxt.reward, ps.q, ps.qd, tgt_k)

        last, costs = jax.lax.scan(body, state, (window, u))
        return jnp.sum(costs) - options.w_terminal_speed * last.pipeline_state.qd[0]

    def update(gains, state, window, plan, key):
        eps = options.noise * jax.random.normal(key, (M, H, 6))
        rho = options.noise_correlation
        if rho > 0:
            def ar1(prev, n):
                nxt = rho * prev + jnp.sqrt(1.0 - rho**2) * n
                return nxt, nxt
            tail = jax.lax.scan(ar1, eps[:, 0], jnp.swapaxes(eps[:, 1:], 0, 1))[1]  # (H - 1, M, 6)
            eps = jnp.concatenate([eps[:, :1], jnp.swapaxes(tail, 0, 1)], axis=1)
        eps = eps.at[0].set(0.0).at[1].set(-plan)  # keep the current plan and plain PD among the candidates
        cands = plan[None] + eps
        costs = jax.vmap(candidate_cost, in_axes=(None, None, None, 0))(gains, state, window, cands)
        costs = jnp.where(jnp.isfinite(costs), costs, jnp.inf)
        if options.elite:
            return cands[jnp.argmin(costs)], costs
        best = jnp.min(costs)
        finite = jnp.isfinite(costs)
        spread = jnp.std(jnp.where(finite, costs, best)) + 1e-6
        weights = jax.nn.softmax(jnp.where(finite, -(costs - best) / (options.temperature * spread), -jnp.inf))
        return jnp.einsum("i,ihj->hj", weights, cands), costs

    return act, update


def nearest_phase(tgt: Targets, q, qd, candidates, dt: float):
    """The reference step k whose target follows the state (q, qd) most closely: with j = argmin over the target
    indices ``candidates`` (an int array) of |q[1:] - q*_j[1:]|^2 + dt^2 |qd - qd*_j|^2 (all but the forward
    position: a periodic reference repeats), the state is taken to be target j's, so the window of what follows
    starts at k = j + 1."""
    pose = jnp.sum(jnp.square(tgt.qpos[candidates, 1:] - q[1:]), axis=-1)
    rates = jnp.sum(jnp.square(tgt.qvel[candidates] - qd), axis=-1)
    return candidates[jnp.argmin(pose + dt**2 * rates)] + 1


def reference_phase(tgt: Targets, q, qd, expected, behind: int, ahead: int, cycle, horizon: int, dt: float):
    """The tracker's window start with ``phase = "state"`` (module docstring): the :func:`nearest_phase` of (q, qd)
    among the targets from ``behind`` steps before to ``ahead`` steps after the clock's ``expected`` window start,
    taken mod ``cycle`` when it is > 0 (a periodic reference), else kept where a ``horizon``-step window fits."""
    offsets = jnp.arange(-behind, ahead + 1)
    last = tgt.qpos.shape[0] - horizon - 1  # the last target a window of `horizon` steps can follow
    periodic = cycle > 0
    candidates = jnp.where(periodic, jnp.mod(expected - 1 + offsets, jnp.maximum(cycle, 1)),
                           jnp.clip(expected - 1 + offsets, 0, last))
    k = nearest_phase(tgt, q, qd, candidates, dt)
    return jnp.where(periodic, jnp.mod(k, jnp.maximum(cycle, 1)), k)


def make_mpc_tracker(env, options: MPCOptions, steps: int, torso_height: float):
    """jit(rollout(gains, targets, state0, key, cycle=0) -> Rollout of `steps` steps) (module docstring); ``cycle``:
    the reference's period in env steps (0: not periodic), used by ``options.phase = "state"`` only. The Rollout's
    ``phase`` holds the target each recorded step followed. `targets` needs at least steps + options.horizon_pad
    rows."""
    act, update = make_planner(env, options, torso_height)
    H, m = options.horizon, options.replan
    rounds = -(-steps // m)
    dt = float(env.dt)

    def rollout(gains: Gains, tgt: Targets, state0, key, cycle=0) -> Rollout:
        def one_round(carry: _Carry, r):
            k = r * m
            if options.phase == "state":
                ps = carry.state.pipeline_state
                k = reference_phase(tgt, ps.q, ps.qd, carry.phase + m, options.phase_behind,
                                    options.phase_ahead, cycle, H, dt)
                k = jnp.where((r == 0) & (cycle <= 0), 0, k)  # a rollout reference starts where the episode does
            window = _window(tgt, k, H)
            plan, key = carry.plan, carry.key
            for _ in range(options.iterations):
                key, sub = jax.random.split(key)
                plan, _ = update(gains, carry.state, window, plan, sub)

            def apply(s, inputs):
                tgt_k, u_k = inputs
                ps = s.pipeline_state
                action = act(gains, s, tgt_k, u_k)
                nxt = env.step(s, action)
                return nxt, (s.obs, action, nxt.reward, nxt.obs, nxt.done, ps.q, ps.qd)

            state, rec = jax.lax.scan(apply, carry.state, (_window(tgt, k, m), plan[:m]))
            shifted = jnp.concatenate([plan[m:], jnp.zeros((m, 6), plan.dtype)])
            followed = k + jnp.arange(m)
            return (_Carry(state, shifted, key, jnp.asarray(k, jnp.int32)),
                    (rec, followed, state.pipeline_state.q, state.pipeline_state.qd))

        plan0 = jnp.zeros((H, 6), jnp.asarray(state0.obs).dtype)
        carry0 = _Carry(state0, plan0, key, jnp.asarray(-m, jnp.int32))  # round 0 expects step 0
        _, (rec, followed, q_last, qd_last) = jax.lax.scan(one_round, carry0, jnp.arange(rounds))
        flat = [a.reshape((rounds * m,) + a.shape[2:]) for a in rec]
        obs, actions, rewards, next_obs, dones, q, qd = (a[:steps] for a in flat)
        if rounds * m > steps:  # the state after the last recorded step: inside the last round
            q_end, qd_end = flat[5][steps], flat[6][steps]
        else:
            q_end, qd_end = q_last[-1], qd_last[-1]
        qpos = jnp.concatenate([q, q_end[None]])
        qvel = jnp.concatenate([qd, qd_end[None]])
        return Rollout(obs, actions, rewards, next_obs, dones, qpos, qvel, followed.reshape(-1)[:steps])

    return jax.jit(rollout)


class Labels(NamedTuple):
    """A learner's episode labelled by the MPC: the states it visited and what the expert would have done there."""

    obs: jax.Array  # (T, 17) observation of each visited state
    labels: jax.Array  # (T, 6) the MPC's action at that state (the expert label)
    actions: jax.Array  # (T, 6) the action executed there (the learner's, or with probability beta the label)
    rewards: jax.Array  # (T,) reward of the executed step
    next_obs: jax.Array  # (T, 17)
    phase: jax.Array  # (T,) the reference step the MPC's window started at


def mean_of_draws(refine, key, draws: int):
    """The mean of ``draws`` independent results ``refine(key_d)``, their keys split from ``key``."""
    return jnp.mean(jax.vmap(refine)(jax.random.split(key, draws)), axis=0)


def make_mpc_labeller(env, options: MPCOptions, steps: int, torso_height: float, learner, draws: int = 1,
                      carry_plan: bool = True):
    """jit(label(gains, targets, state0, key, params, beta) -> Labels of `steps` steps): DAgger's expert.

    From ``state0`` the learner ``learner(params, obs) -> action`` drives the env; at every visited state the MPC
    re-plans (``update``, ``options.iterations`` times) over the reference window that starts at the state's
    :func:`nearest_phase` (the learner keeps no clock, so the expert reads the phase off the state) and its first
    action is the label. With ``draws`` > 1 the re-plan is made that many times from the same state and warm plan
    with independent noise, and the plans are averaged (:func:`mean_of_draws`): a sampling MPC's label is a random
    variable, and the mean of d draws has 1/d of its variance (at d times the simulation). With probability
    ``beta`` a step executes the label instead (DAgger's mixture). The residual plan is shifted by one step after
    each, as in the tracker; with ``carry_plan`` false every step re-plans from zero residuals (plain PD) instead, so
    that the label depends on the state alone and not on the plan the steps before left. ``targets`` needs at least
    ``options.horizon + 2`` rows; the phase is searched among all but the last ``horizon + 1``."""
    act, update = make_planner(env, options, torso_height)
    H = options.horizon
    dt = float(env.dt)

    def refine(gains, state, window, plan, key):
        for _ in range(options.iterations):
            key, sub = jax.random.split(key)
            plan, _ = update(gains, state, window, plan, sub)
        return plan, key

    def label(gains: Gains, tgt: Targets, state0, key, params, beta) -> Labels:
        candidates = tgt.qpos.shape[0] - H - 1

        def step(carry, _):
            state, plan, key = carry
            ps = state.pipeline_state
            k = nearest_phase(tgt, ps.q, ps.qd, jnp.arange(candidates), dt)
            window = _window(tgt, k, H)
            if draws == 1:
                plan, key = refine(gains, state, window, plan, key)
            else:
                key, sub = jax.random.split(key)
                plan = mean_of_draws(lambda d: refine(gains, state, window, plan, d)[0], sub, draws)
            key, coin = jax.random.split(key)
            expert = act(gains, state, jax.tree.map(lambda a: a[0], window), plan[0])
            executed = jnp.where(jax.random.bernoulli(coin, beta), expert, learner(params, state.obs))
            nxt = env.step(state, executed)
            shifted = (jnp.concatenate([plan[1:], jnp.zeros((1, 6), plan.dtype)]) if carry_plan
                       else jnp.zeros_like(plan))
            return (nxt, shifted, key), Labels(state.obs, expert, executed, nxt.reward, nxt.obs, k)

        plan0 = jnp.zeros((H, 6), jnp.asarray(state0.obs).dtype)
        return jax.lax.scan(step, (state0, plan0, key), None, length=steps)[1]

    return jax.jit(label)
