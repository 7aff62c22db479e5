"""Demonstrations: plans -> tracked Brax episodes -> .npz + JSON, with a quality table.

For every plan a demos config names: retarget it to the env's dt (`retarget`), tune the controller
gains by random search (`tuning`), record the episodes from the seeded starts with the PD + feed-forward
tracker (`tracking`, `[demos] tracker = "pd"`) or model-predictive tracking around it (`mpc`,
`tracker = "mpc"`, options in `[mpc]`), in the Brax env `[demos] env` (`halfcheetah`, the default, or
`halfcheetah_v5`: Gymnasium's HalfCheetah-v5 model on mjx), and
write `<output>/<name>/demo.npz` (obs, actions, rewards, next_obs, dones, truncations, the full
states qpos/qvel (T+1, 9), the reference qpos_ref/qvel_ref (T, 9) the step targeted) with
`demo.json` (plan source, gains, seed, return, speeds, tracking errors, reach report, provenance).
Zero-action and random-action episodes from the same start are the baselines of
`<output>/quality.json` and `quality.md`. A `[[plan]]` may carry its own `mpc = { key = value }` keys
over `[mpc]` (each distinct setting compiles its own tracker).

A `[[plan]]` may name a `policy` (an SB3 PPO `.zip` with its VecNormalize `.pkl`) instead of a plan `file`: the
reference is then the policy's own deterministic rollout in the env from the first episode's reset (seed
`demos.seed`; `retarget.reference_from_states`), a motion known to be physically achievable there. Tracking it
with the same tracker tells whether the tracker or the plan limits a demonstration (`demo.json`'s `plan.rollout`
holds the policy's own return over the same steps). Such a reference plans no contacts or forces, so it needs
`tune = false` and no force or pitch feed-back in `[controller]` (one-line errors otherwise).

Replay: every transition is one `env.step` from the recorded state. One step of the physics from the
recorded (qpos, qvel) with the recorded action gives the recorded next state and observation on both
backends; on mjx (`halfcheetah_v5`) the reward differences body positions that mjx keeps one substep
behind qpos, so the recorded rewards are reproduced by replaying an episode's actions from its first
state (tests/test_brax_bridge.py checks both), not from (qpos, qvel) alone.
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax import kinematics as kin
from cheetah_jax.brax_bridge import mpc, quality, retarget, tracking, tuning
from cheetah_jax.config import ConfigError, apply_overrides, load_section, load_toml

START_KINDS = ("reset", "reference")
TRACKERS = ("pd", "mpc")


@dataclasses.dataclass(frozen=True)
class DemoRunOptions:
    output: str = "results/demos"  # directory of the demonstrations and the quality table
    steps: int = 1000  # env steps per episode (Brax half-cheetah episodes are 1000 steps)
    seed: int = 0  # episode i starts from the env reset with PRNG seed seed + i (baselines too)
    episodes: int = 4  # tracked episodes recorded per plan
    start: str = "reset"  # "reset": seeded standard Brax reset; "reference": the reference's first state
    tune: bool = True  # random search over gains (see [tuning]); False records the [controller] gains
    env: str = tracking.ENV_NAME  # Brax env the demos are recorded in: "halfcheetah" (stock) or "halfcheetah_v5"
    tracker: str = "pd"  # "pd": PD + feed-forward (tracking); "mpc": MPPI around it (mpc, options in [mpc])

    def validate(self) -> None:
        if self.env not in tracking.ENVS:
            raise ConfigError(f"demos.env = '{self.env}': choose one of {list(tracking.ENVS)}")
        if self.tracker not in TRACKERS:
            raise ConfigError(f"demos.tracker = '{self.tracker}': choose one of {list(TRACKERS)}")
        if self.steps < 2:
            raise ConfigError(f"demos.steps = {self.steps}: use at least 2 steps (1000 is a Brax episode)")
        if self.episodes < 1:
            raise ConfigError(f"demos.episodes = {self.episodes}: record at least 1 episode per plan")
        if self.start not in START_KINDS:
            raise ConfigError(f"demos.start = '{self.start}': choose one of {list(START_KINDS)}")


@dataclasses.dataclass(frozen=True)
class ControllerOptions:
    kp: tuple[float, ...] = (120.0, 90.0, 60.0, 120.0, 60.0, 30.0)  # N m/rad, action order
    kd: tuple[float, ...] = (6.0, 4.5, 3.0, 6.0, 3.0, 1.5)  # N m s/rad
    spring_ff: float = 1.0  # scale of the spring + damping feed-forward
    force_ff: float = 0.0  # scale of the planned-force feed-forward -J^T F
    kp_pitch: float = 0.0  # N m/rad on stance hips
    kd_pitch: float = 0.0  # N m s/rad on stance hips

    def validate(self) -> None:
        if len(self.kp) != 6 or len(self.kd) != 6:
            raise ConfigError("controller.kp and controller.kd need 6 values each (bthigh ... ffoot)")

    def gains(self) -> tracking.Gains:
        return tracking.Gains.make(self.kp, self.kd, self.spring_ff, self.force_ff, self.kp_pitch, self.kd_pitch)


@dataclasses.dataclass(frozen=True)
class PlanSource:
    name: str = ""  # demo name, the directory under demos.output
    file: str = ""  # plan.json written by `cheetah-jax plan`
    policy: str = ""  # instead of a plan: an SB3 PPO policy .zip whose rollout is the reference (module docstring)
    made_by: str = ""  # the command that made the plan file or policy (recorded in the metadata)

    def validate(self) -> None:
        if not self.name or "/" in self.name:
            raise ConfigError(f"[[plan]] name = '{self.name}': give each plan a non-empty directory name")
        if self.file and self.policy:
            raise ConfigError(f"[[plan]] '{self.name}' names both a file and a policy: give one reference")
        if not self.file and not self.policy:
            raise ConfigError(f"[[plan]] '{self.name}' has no file: name the plan.json that `cheetah-jax plan` wrote "
                              "(or a policy .zip whose rollout to track)")


@dataclasses.dataclass(frozen=True)
class DemosConfig:
    demos: DemoRunOptions
    controller: ControllerOptions
    tuning: tuning.TuningOptions
    plans: tuple[PlanSource, ...]
    mpc: mpc.MPCOptions = mpc.MPCOptions()
    plan_mpc: tuple[mpc.MPCOptions, ...] = ()  # per plan: [mpc] with the plan's own [plan.mpc] keys over it
    dagger: object = None  # [dagger]: cheetah_jax.rl.dagger.DaggerOptions (`cheetah-jax demos CONFIG --dagger`)

    def mpc_for(self, index: int) -> mpc.MPCOptions:
        return self.plan_mpc[index] if self.plan_mpc else self.mpc


def load_demos_config(path: str | Path, overrides=()) -> DemosConfig:
    """Read a demos config; `overrides` like "demos.episodes=2" as for plan configs."""
    raw = apply_overrides(load_toml(path), overrides)
    unknown = set(raw) - {"demos", "controller", "tuning", "mpc", "plan", "dagger"}
    if unknown:
        raise ConfigError(f"{path}: unknown section(s) {sorted(unknown)}; "
                          "use [demos], [controller], [tuning], [mpc], [[plan]], [dagger]")
    raw_plans = [dict(p) for p in raw.get("plan", [])]
    own_mpc = [p.pop("mpc", {}) for p in raw_plans]
    plans = tuple(load_section(PlanSource, p, f"plan[{i}]") for i, p in enumerate(raw_plans))
    if not plans:
        raise ConfigError(f"{path}: no [[plan]] entries: name at least one plan file")
    base_mpc = raw.get("mpc", {})
    for i, extra in enumerate(own_mpc):
        if not isinstance(extra, dict):
            raise ConfigError(f"plan[{i}].mpc must be a table of [mpc] keys, got {type(extra).__name__}")
    plan_mpc = tuple(load_section(mpc.MPCOptions, {**base_mpc, **extra}, f"plan[{i}].mpc")
                     for i, extra in enumerate(own_mpc))
    controller = load_section(ControllerOptions, raw.get("controller", {}), "controller")
    run_options = load_section(DemoRunOptions, raw.get("demos", {}), "demos")
    for source in plans:
        if source.policy and run_options.tune:
            raise ConfigError(f"[[plan]] '{source.name}' tracks a policy's rollout: set demos.tune = false (tuning "
                              "searches a plan's phase)")
        if source.policy and (controller.force_ff or controller.kp_pitch or controller.kd_pitch):
            raise ConfigError(f"[[plan]] '{source.name}' tracks a policy's rollout, which plans no forces or "
                              "contacts: set controller.force_ff, kp_pitch and kd_pitch to 0")
    dagger = None
    if "dagger" in raw:
        from cheetah_jax.rl.dagger import DaggerOptions

        dagger = load_section(DaggerOptions, raw["dagger"], "dagger")
        if dagger.demo not in [p.name for p in plans]:
            raise ConfigError(f"dagger.demo = '{dagger.demo}' is no [[plan]] of {path}: choose one of "
                              f"{[p.name for p in plans]}")
    return DemosConfig(
        dagger=dagger,
        demos=run_options,
        controller=controller,
        tuning=load_section(tuning.TuningOptions, raw.get("tuning", {}), "tuning"),
        plans=plans,
        mpc=load_section(mpc.MPCOptions, base_mpc, "mpc"),
        plan_mpc=plan_mpc,
    )


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    from cheetah_jax.io import atomic_write_bytes

    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return atomic_write_bytes(path, buffer.getvalue())


def demo_arrays(out: tracking.Rollout, ref: retarget.Reference) -> dict[str, np.ndarray]:
    """Episodes (E, T, ...) flattened to (E T, ...) transitions; states before/after each step; its target by the
    clock (qpos_ref, qvel_ref) and, from the MPC tracker, the index of the target it followed (`phase`)."""
    episodes, steps = out.rewards.shape

    def flat(a):
        a = np.asarray(a)
        return a.reshape((episodes * steps,) + a.shape[2:])

    truncations = np.zeros((episodes, steps), np.float32)
    truncations[:, -1] = 1.0  # every episode ends by the time limit
    qpos, qvel = np.asarray(out.qpos), np.asarray(out.qvel)
    return {
        "obs": flat(out.obs), "actions": flat(out.actions), "rewards": flat(out.rewards),
        "next_obs": flat(out.next_obs), "dones": flat(out.dones), "truncations": truncations.ravel(),
        "qpos": flat(qpos[:, :-1]), "qvel": flat(qvel[:, :-1]),
        "next_qpos": flat(qpos[:, 1:]), "next_qvel": flat(qvel[:, 1:]),
        "qpos_ref": np.tile(ref.qpos[1:], (episodes, 1)).astype(np.float32),
        "qvel_ref": np.tile(ref.qvel[1:], (episodes, 1)).astype(np.float32),
        **({} if out.phase is None else {"phase": flat(out.phase).astype(np.int32)}),
    }


class DemoRecorder:
    """One env and its jitted rollouts, shared by every plan of a run; episode i starts from seed + i.
    With tracker "mpc" episode i draws its sampling noise from PRNG seed mpc.seed + i."""

    def __init__(self, steps: int, seed: int, episodes: int, start: str, env: str = tracking.ENV_NAME,
                 tracker: str = "pd", mpc_options: mpc.MPCOptions | None = None):
        self.env_name, self.tracker = env, tracker
        self.env = tracking.make_env(env)
        self.backend = str(self.env.backend)
        self.dt = float(self.env.dt)
        self.steps, self.start = steps, start
        self.seeds = [seed + i for i in range(episodes)]
        self.keys = jnp.stack([jax.random.PRNGKey(s) for s in self.seeds])
        self.track = tracking.make_tracker(self.env)
        self._track_all = jax.jit(jax.vmap(self.track, in_axes=(None, None, 0)))
        self._open_loop_all = jax.jit(jax.vmap(tracking.make_open_loop(self.env)))
        # jitted: run op by op, a reset of the mjx model compiles thousands of tiny programs (two minutes)
        self._resets = jax.jit(jax.vmap(lambda key: tracking.initial_state(self.env, key)))
        self._resets_at = jax.jit(jax.vmap(lambda key, q0, qd0: tracking.initial_state(self.env, key, q0, qd0),
                                           in_axes=(0, None, None)))
        self.model = tracking.load_model(env)
        self.mpc_options = mpc_options or mpc.MPCOptions()
        if tracker == "mpc":
            run = mpc.make_mpc_tracker(self.env, self.mpc_options, steps, self.model.torso_height)
            self._mpc_all = jax.jit(jax.vmap(run, in_axes=(None, None, 0, 0, None)))
            self.mpc_keys = jnp.stack([jax.random.PRNGKey(self.mpc_options.seed + i) for i in range(episodes)])

    @property
    def lookahead(self) -> int:
        """Reference steps past the recorded ones that the tracker reads (MPC horizon)."""
        return self.mpc_options.horizon_pad if self.tracker == "mpc" else 0

    def reference(self, plan_traj: retarget.PlanTrajectory, start_step: int = 0, extra: int = 0) -> retarget.Reference:
        return retarget.retarget(plan_traj, self.steps + extra, self.dt, self.model, start_step)

    def initial_states(self, ref: retarget.Reference | None = None):
        """Batched start states: seeded resets, or the reference's first state plus the same reset noise."""
        if self.start == "reference" and ref is not None:
            return self._resets_at(self.keys, jnp.asarray(ref.qpos[0], float), jnp.asarray(ref.qvel[0], float))
        return self._resets(self.keys)

    def record(self, ref: retarget.Reference, gains: tracking.Gains,
               lookahead: retarget.Reference | None = None, cycle: int = 0) -> tracking.Rollout:
        """Episodes tracking `ref` (steps + 1 samples); the MPC reads `lookahead` (the same reference extended
        by `self.lookahead` steps; default: `ref` with its last sample repeated); `cycle`: the reference's period
        in env steps (0: not periodic), where `mpc.phase = "state"` wraps its phase."""
        if self.tracker == "pd":
            return self._track_all(gains, tracking.targets(ref, self.model), self.initial_states(ref))
        tgt = tracking.targets(lookahead if lookahead is not None else ref, self.model)
        need = self.steps + self.lookahead
        if tgt.qpos.shape[0] < need:
            tgt = jax.tree.map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], need - a.shape[0], 0)]), tgt)
        return self._mpc_all(gains, tgt, self.initial_states(ref), self.mpc_keys, jnp.asarray(cycle, jnp.int32))

    def baselines(self) -> dict[str, tracking.Rollout]:
        shape = (self.keys.shape[0], self.steps, 6)
        rand = jax.random.uniform(jax.random.fold_in(self.keys[0], 1), shape, minval=-1.0, maxval=1.0)
        return {name: self._open_loop_all(a, self.initial_states())
                for name, a in (("zero_action", jnp.zeros(shape)), ("random_action", rand))}


def summarize(out: tracking.Rollout, dt: float, model: kin.CheetahModel, ref: retarget.Reference | None = None,
              cycle: int = 0) -> dict:
    """Per-episode metrics and their summary (mean return and speed, worst return, any fall); the windows give the
    phase's lead on the clock where the tracker read it off the state of a reference that does not repeat
    (``cycle`` 0)."""
    rewards, qpos, qvel = np.asarray(out.rewards), np.asarray(out.qpos), np.asarray(out.qvel)
    phases = np.asarray(out.phase) if out.phase is not None and cycle == 0 else [None] * len(rewards)
    episodes = [quality.episode_metrics(r, q, dt, model) for r, q in zip(rewards, qpos)]
    if ref is not None:
        for metrics, r, q, qd, phase in zip(episodes, rewards, qpos, qvel, phases):
            metrics["tracking"] = quality.tracking_metrics(q, ref, model)
            metrics["windows"] = quality.window_metrics(r, q, qd, ref, phase=phase)
    returns = [e["return"] for e in episodes]
    return {
        "return": float(np.mean(returns)), "return_min": float(np.min(returns)), "return_std": float(np.std(returns)),
        "mean_speed": float(np.mean([e["mean_speed"] for e in episodes])),
        "fell": any(e["fell"] for e in episodes), "falls": sum(e["fell"] for e in episodes),
        "episodes": episodes,
    }


@dataclasses.dataclass(frozen=True)
class TrackedReference:
    """What a demonstration tracks and how it was chosen."""

    ref: retarget.Reference  # steps + 1 samples
    ahead: retarget.Reference | None  # the same extended by the MPC's look-ahead (None: no look-ahead)
    gains: tracking.Gains
    offset_steps: int  # the reference's first sample, in env steps from the plan's start
    tuning: dict | None  # the gain search's summary, if it ran
    origin: dict  # where the reference came from (demo.json's "plan")
    cycle_steps: int = 0  # the reference's period in env steps (0: not periodic at the env's step)


def plan_reference(recorder: DemoRecorder, source: PlanSource, cfg: DemosConfig) -> TrackedReference:
    """The plan file's reference, retargeted to the env (gains tuned when `demos.tune`)."""
    from cheetah_jax.plan import load_plan
    from cheetah_jax.verify import verify

    plan = load_plan(source.file)
    if not verify(plan).ok:
        raise ConfigError(f"plan '{source.file}' fails the verifier (status {plan.status}): make a feasible plan first")
    traj = retarget.trajectory_from_plan(plan)
    gains, offset, tuning_summary = cfg.controller.gains(), 0, None
    if cfg.demos.tune:
        # a reference start puts the robot on the reference: its phase is then not free
        cycle = traj.cycle_steps(recorder.dt) if recorder.start == "reset" else 1
        choice = tuning.tune(recorder.track, gains, lambda j: recorder.reference(traj, j), cycle,
                             recorder.initial_states(recorder.reference(traj)), cfg.tuning, recorder.model)
        gains, offset = choice.gains, choice.offset_steps
        tuning_summary = {"options": dataclasses.asdict(cfg.tuning),
                          "stage1_returns": [r["return"] for r in choice.stage1],
                          "stage1_falls": sum(r["fell"] for r in choice.stage1),
                          "finalists": [{k: f[k] for k in ("candidate", "offset_steps", "score")} for f in choice.stage2]}
    origin = {"file": source.file, "made_by": source.made_by, "status": plan.status, "objective": plan.objective,
              "solver": plan.solver.name, "task": plan.config["task"], "periodic": traj.periodic,
              "cycle_duration_s": traj.duration, "cycle_steps": traj.period_steps(recorder.dt), "speed": traj.mean_speed}
    return TrackedReference(recorder.reference(traj, offset),
                            recorder.reference(traj, offset, recorder.lookahead) if recorder.lookahead else None,
                            gains, offset, tuning_summary, origin, traj.period_steps(recorder.dt))


def policy_reference(recorder: DemoRecorder, source: PlanSource, cfg: DemosConfig) -> TrackedReference:
    """The deterministic rollout of the PPO policy `source.policy` from the first episode's reset, as a reference
    (module docstring); `origin["rollout"]` holds the policy's own return, speed and falls over the recorded steps."""
    from stable_baselines3 import PPO

    from cheetah_jax.rl.evaluate import load_policy
    from cheetah_jax.rl.jax_policy import jax_policy, policy_action

    model, stats = load_policy(source.policy)
    if not isinstance(model, PPO):
        raise ConfigError(f"[[plan]] '{source.name}': policy '{source.policy}' is a {type(model).__name__} policy; "
                          "a reference rollout runs a PPO MlpPolicy (cheetah_jax.rl.jax_policy)")
    if stats is None:
        raise ConfigError(f"[[plan]] '{source.name}': policy '{source.policy}' has no VecNormalize statistics "
                          f"beside it ({Path(source.policy).with_suffix('.pkl')})")
    samples = recorder.steps + recorder.lookahead
    rollout = tracking.make_policy_rollout(recorder.env, policy_action, samples)
    start = jax.tree.map(lambda a: a[0], recorder.initial_states())  # the first episode's seeded reset
    out = jax.tree.map(np.asarray, rollout(jax_policy(model, stats), start))
    recorded = slice(0, recorder.steps + 1)
    ref = retarget.reference_from_states(out.qpos[recorded], out.qvel[recorded], recorder.dt, recorder.model)
    ahead = retarget.reference_from_states(out.qpos, out.qvel, recorder.dt, recorder.model)
    own = quality.episode_metrics(out.rewards[: recorder.steps], out.qpos[recorded], recorder.dt, recorder.model)
    origin = {"policy": source.policy, "made_by": source.made_by, "periodic": False, "speed": ref.plan_speed,
              "rollout": {"seed": recorder.seeds[0], "steps": recorder.steps, **own}}
    return TrackedReference(ref, ahead if recorder.lookahead else None, cfg.controller.gains(), 0, None, origin)


def make_demo(recorder: DemoRecorder, source: PlanSource, cfg: DemosConfig, provenance: dict | None = None) -> dict:
    """Retarget (or roll out), tune, record and save one plan's (or policy's) demonstrations; returns their metadata.
    `provenance` (default: taken now) should be taken when the run starts, before the tree can change."""
    from cheetah_jax.io import provenance as current_provenance
    from cheetah_jax.io import write_json

    tracked = (policy_reference if source.policy else plan_reference)(recorder, source, cfg)
    ref, gains = tracked.ref, tracked.gains
    out = recorder.record(ref, gains, tracked.ahead, tracked.cycle_steps)
    out_dir = Path(cfg.demos.output) / source.name
    save_npz(out_dir / "demo.npz", demo_arrays(out, ref))
    plot_tracking(out_dir / "tracking.png", out, ref, source.name)
    plot_course(out_dir / "course.png", out, ref, source.name, recorder.model)
    meta = {
        "name": source.name,
        "plan": tracked.origin,
        "env": {"name": recorder.env_name, "backend": recorder.backend, "dt": recorder.dt, "steps": recorder.steps},
        "tracker": {"kind": recorder.tracker,
                    "mpc": dataclasses.asdict(recorder.mpc_options) if recorder.tracker == "mpc" else None},
        "seeds": recorder.seeds,
        "start": recorder.start,
        "controller": gains.to_dict(),
        "reference_start_step": tracked.offset_steps,
        "tuning": tracked.tuning,
        "reach": retarget.reach_report(ref),
        "fall_criterion": {"abs_pitch_above_rad": quality.FALL_PITCH, "torso_height_below_m": quality.FALL_HEIGHT},
        "npz_layout": "episodes concatenated along axis 0; truncations mark each episode's last step",
        "config": dataclasses.asdict(cfg),
        **summarize(out, recorder.dt, recorder.model, ref, tracked.cycle_steps),
        "provenance": provenance or current_provenance(),
    }
    write_json(out_dir / "demo.json", meta)
    return meta


def plot_tracking(path: Path, out: tracking.Rollout, ref: retarget.Reference, title: str) -> Path:
    """Joint angles, torso height and pitch of the first episode against the reference (first 3 cycles' worth)."""
    import matplotlib.pyplot as plt

    from cheetah_jax.plots import save_figure

    qpos = np.asarray(out.qpos[0])
    shown = min(len(qpos), 60)
    t = np.arange(shown) * ref.dt
    names = ["torso height (m)", "pitch rooty (rad)", "bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot"]
    fig, axes = plt.subplots(4, 2, figsize=(10, 9), sharex=True)
    for i, ax in enumerate(axes.T.ravel()):
        j = i + 1
        offset = kin.load_model().torso_height if j == 1 else 0.0
        ax.plot(t, ref.qpos[:shown, j] + offset, "k--", label="reference")
        ax.plot(t, qpos[:shown, j] + offset, "C0", label="Brax")
        ax.set_title(names[i], fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"{title}: tracking, episode 0 (first {shown} steps)")
    fig.tight_layout()
    return save_figure(fig, path, dpi=90)


def plot_course(path: Path, out: tracking.Rollout, ref: retarget.Reference, title: str,
                model: kin.CheetahModel) -> Path:
    """Forward speed (20-step moving means, or over the whole episode if it is shorter) and pitch of every episode
    over its whole length against the reference, each episode's first fall marked: where a tracker loses its
    reference."""
    import matplotlib.pyplot as plt

    from cheetah_jax.plots import save_figure

    qpos, qvel = np.asarray(out.qpos), np.asarray(out.qvel)
    steps = qpos.shape[1]
    smooth = min(20, steps)
    t = np.arange(steps) * ref.dt

    def moving_mean(v):
        return np.convolve(v[:steps], np.ones(smooth) / smooth, mode="valid")

    fig, (speed, pitch) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    t_smooth = t[smooth - 1:]
    speed.plot(t_smooth, moving_mean(ref.qvel[:, 0]), "k--", label="reference")
    pitch.plot(t, ref.qpos[:steps, 2], "k--", lw=0.8, label="reference")
    for e in range(qpos.shape[0]):
        color = f"C{e}"
        speed.plot(t_smooth, moving_mean(qvel[e, :, 0]), color, label=f"episode {e}")
        pitch.plot(t, qpos[e, :, 2], color, lw=0.8, label=f"episode {e}")
        fallen = quality.falls(qpos[e], model)
        if fallen.any():
            for ax in (speed, pitch):
                ax.axvline(t[np.argmax(fallen)], color=color, ls=":", lw=1.5)
    speed.set_ylabel(f"forward speed (m/s, {smooth}-step mean)")
    pitch.set_ylabel("pitch rooty (rad)")
    pitch.set_xlabel("time (s); dotted: an episode's first fall")
    for ax in (speed, pitch):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    fig.suptitle(f"{title}: forward speed and pitch over the episodes")
    fig.tight_layout()
    return save_figure(fig, path, dpi=90)


def quality_table(rows: list[dict]) -> str:
    """Markdown table of the episodes (demos and baselines); errors are means over the episodes."""
    head = ("| episode | plan speed m/s | mean speed m/s | return (mean / min) | falls | body y rms m | "
            "theta rms rad | back foot rms m | front foot rms m | joints rms rad |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]

    def mean(episodes, key, leg=None):
        values = [e["tracking"][key] if leg is None else e["tracking"][key][leg] for e in episodes if "tracking" in e]
        return f"{np.mean(values):.3f}" if values else "-"

    for r in rows:
        eps = r["episodes"]
        plan_speed = "-" if r.get("plan_speed") is None else f"{r['plan_speed']:.2f}"
        lines.append(
            f"| {r['name']} | {plan_speed} | {r['mean_speed']:.2f} | {r['return']:.1f} / {r['return_min']:.1f} | "
            f"{r['falls']}/{len(eps)} | {mean(eps, 'body_y_rms')} | {mean(eps, 'body_theta_rms')} | "
            f"{mean(eps, 'feet_rms', 'back')} | {mean(eps, 'feet_rms', 'front')} | {mean(eps, 'joints_rms')} |"
        )
    return "\n".join(lines) + "\n"


def finished_demo(cfg: DemosConfig, source: PlanSource) -> dict | None:
    """The metadata of ``source``'s demonstration if a run with the same recipe for it recorded it already (an
    interrupted run then resumes at the next plan, and a [[plan]] added to the config records only itself), else
    None."""
    import json

    path = Path(cfg.demos.output) / source.name / "demo.json"
    if not path.is_file():
        return None
    meta = json.loads(path.read_text())
    saved = dict(meta.get("config", {}))
    if "plans" in saved:  # completed with today's defaults: a demo saved before a [[plan]] key existed (policy)
        saved["plans"] = [{**dataclasses.asdict(PlanSource()), **p} for p in saved["plans"]]
    mpc_defaults = dataclasses.asdict(mpc.MPCOptions())  # and before an [mpc] key existed (phase, ...)
    if "mpc" in saved:
        saved["mpc"] = {**mpc_defaults, **saved["mpc"]}
    if "plan_mpc" in saved:
        saved["plan_mpc"] = [{**mpc_defaults, **o} for o in saved["plan_mpc"]]
    same = demo_recipe(json.loads(json.dumps(dataclasses.asdict(cfg))), source.name) == demo_recipe(saved, source.name)
    if same:
        print(f"{source.name}: recorded already with this recipe ({path}), kept", flush=True)
    return meta if same else None


def demo_recipe(config: dict, name: str) -> dict | None:
    """What the demonstration ``name`` of a demos config (as a dict) depends on: the run options, controller and
    tuning, its own [[plan]] entry and the MPC options it is tracked with; not the other plans. None if the config
    has no plan of that name."""
    names = [plan["name"] for plan in config.get("plans", [])]
    if name not in names:
        return None
    index = names.index(name)
    tracker = config["plan_mpc"][index] if config.get("plan_mpc") else config.get("mpc")
    return {"demos": config.get("demos"), "controller": config.get("controller"), "tuning": config.get("tuning"),
            "plan": config["plans"][index], "mpc": tracker}


def run(cfg: DemosConfig, config_path: str) -> list[dict]:
    """Every demo of the config plus the baselines (a demo this config recorded already is kept); writes the
    quality table."""
    from cheetah_jax.io import atomic_write_text, provenance, write_json

    started = provenance()
    recorders: dict[mpc.MPCOptions, DemoRecorder] = {}  # one per distinct MPC setting (each compiles its own)

    def recorder_for(options: mpc.MPCOptions) -> DemoRecorder:
        key = options if cfg.demos.tracker == "mpc" else cfg.mpc
        if key not in recorders:
            recorders[key] = DemoRecorder(cfg.demos.steps, cfg.demos.seed, cfg.demos.episodes, cfg.demos.start,
                                          cfg.demos.env, cfg.demos.tracker, key)
        return recorders[key]

    rows = []
    for i, source in enumerate(cfg.plans):
        recorder = recorder_for(cfg.mpc_for(i))
        meta = finished_demo(cfg, source) or make_demo(recorder, source, cfg, started)
        print(f"{source.name}: return {meta['return']:.1f} (min {meta['return_min']:.1f}), speed "
              f"{meta['mean_speed']:.2f} m/s (plan {meta['plan']['speed']:.2f}), falls {meta['falls']}", flush=True)
        rows.append({"name": source.name, "plan_speed": meta["plan"]["speed"],
                     **{k: meta[k] for k in ("return", "return_min", "return_std", "mean_speed", "fell", "falls",
                                             "episodes")}})
    for name, out in recorder.baselines().items():
        rows.append({"name": name, **summarize(out, recorder.dt, recorder.model)})
    out_dir = Path(cfg.demos.output)
    write_json(out_dir / "quality.json", {"config_file": config_path, "config": dataclasses.asdict(cfg),
                                          "rows": rows, "provenance": started})
    atomic_write_text(out_dir / "quality.md", quality_table(rows))
    return rows


def expert_targets(cfg, index: int, start_step: int = 0):
    """The targets DAgger's expert (:mod:`cheetah_jax.rl.dagger`) labels against for ``cfg.plans[index]``, as its
    demonstration was recorded: a plan's first cycle from ``start_step`` and a horizon past it (a periodic plan
    repeats, so one cycle holds every phase), or a policy's whole rollout with the MPC's look-ahead (:func:`policy_reference`: the same rollout, from the
    same reset; it does not repeat, so the expert's phase search sees all of it)."""
    from cheetah_jax.plan import load_plan

    source, mpc_options = cfg.plans[index], cfg.mpc_for(index)
    model_kin = tracking.load_model(cfg.demos.env)
    if source.policy:
        recorder = DemoRecorder(cfg.demos.steps, cfg.demos.seed, 1, cfg.demos.start, cfg.demos.env, "mpc",
                                mpc_options)
        return tracking.targets(policy_reference(recorder, source, cfg).ahead, model_kin)
    dt = float(tracking.make_env(cfg.demos.env).dt)
    traj = retarget.trajectory_from_plan(load_plan(source.file))
    ref = retarget.retarget(traj, traj.cycle_steps(dt) + mpc_options.horizon + 3, dt, model_kin, start_step)
    return tracking.targets(ref, model_kin)
