"""Demonstrations: plans -> tracked Brax episodes -> .npz + JSON, with a quality table.

For every plan a demos config names: retarget it to the env's dt (`retarget`), tune the controller
gains by random search (`tuning`), record the best episode from the seeded start (`tracking`), and
write `<output>/<name>/demo.npz` (obs, actions, rewards, next_obs, dones, truncations, the full
states qpos/qvel (T+1, 9), the reference qpos_ref/qvel_ref (T, 9) the step targeted) with
`demo.json` (plan source, gains, seed, return, speeds, tracking errors, reach report, provenance).
Zero-action and random-action episodes from the same start are the baselines of
`<output>/quality.json` and `quality.md`.
"""

from __future__ import annotations

import dataclasses
import io
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax.brax_bridge import kinematics as kin
from cheetah_jax.brax_bridge import quality, retarget, tracking, tuning
from cheetah_jax.config import ConfigError, load_section

START_KINDS = ("reset", "reference")


@dataclasses.dataclass(frozen=True)
class DemoRunOptions:
    output: str = "results/demos"  # directory of the demonstrations and the quality table
    steps: int = 1000  # env steps per episode (Brax half-cheetah episodes are 1000 steps)
    seed: int = 0  # PRNG seed of the env reset and of the random-action baseline
    start: str = "reset"  # "reset": seeded standard Brax reset; "reference": the reference's first state
    tune: bool = True  # random search over gains (see [tuning]); False records the [controller] gains

    def validate(self) -> None:
        if self.steps < 2:
            raise ConfigError(f"demos.steps = {self.steps}: use at least 2 steps (1000 is a Brax episode)")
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
    made_by: str = ""  # the command that made the plan file (recorded in the metadata)

    def validate(self) -> None:
        if not self.name or "/" in self.name:
            raise ConfigError(f"[[plan]] name = '{self.name}': give each plan a non-empty directory name")
        if not self.file:
            raise ConfigError(f"[[plan]] '{self.name}' has no file: name the plan.json that `cheetah-jax plan` wrote")


@dataclasses.dataclass(frozen=True)
class DemosConfig:
    demos: DemoRunOptions
    controller: ControllerOptions
    tuning: tuning.TuningOptions
    plans: tuple[PlanSource, ...]


def load_demos_config(path: str | Path) -> DemosConfig:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"demos config '{path}' does not exist: pass e.g. configs/demos.toml")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"demos config '{path}' is not valid TOML: {exc}") from None
    unknown = set(raw) - {"demos", "controller", "tuning", "plan"}
    if unknown:
        raise ConfigError(f"{path}: unknown section(s) {sorted(unknown)}; use [demos], [controller], [tuning], [[plan]]")
    plans = tuple(load_section(PlanSource, p, f"plan[{i}]") for i, p in enumerate(raw.get("plan", [])))
    if not plans:
        raise ConfigError(f"{path}: no [[plan]] entries: name at least one plan file")
    return DemosConfig(
        demos=load_section(DemoRunOptions, raw.get("demos", {}), "demos"),
        controller=load_section(ControllerOptions, raw.get("controller", {}), "controller"),
        tuning=load_section(tuning.TuningOptions, raw.get("tuning", {}), "tuning"),
        plans=plans,
    )


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    from cheetah_jax.io import atomic_write_bytes

    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return atomic_write_bytes(path, buffer.getvalue())


def demo_arrays(out: tracking.Rollout, ref: retarget.Reference) -> dict[str, np.ndarray]:
    steps = out.rewards.shape[0]
    truncations = np.zeros(steps, np.float32)
    truncations[-1] = 1.0  # the episode ends by the time limit
    return {
        "obs": np.asarray(out.obs), "actions": np.asarray(out.actions), "rewards": np.asarray(out.rewards),
        "next_obs": np.asarray(out.next_obs), "dones": np.asarray(out.dones), "truncations": truncations,
        "qpos": np.asarray(out.qpos), "qvel": np.asarray(out.qvel),
        "qpos_ref": ref.qpos[1:].astype(np.float32), "qvel_ref": ref.qvel[1:].astype(np.float32),
    }


class DemoRecorder:
    """One env and its jitted rollouts, shared by every plan of a run."""

    def __init__(self, steps: int, seed: int, start: str):
        self.env = tracking.make_env()
        self.dt = float(self.env.dt)
        self.steps, self.seed, self.start = steps, seed, start
        self.track = tracking.make_tracker(self.env)
        self.open_loop = tracking.make_open_loop(self.env)
        self.model = kin.load_model()

    def reference(self, plan_traj: retarget.PlanTrajectory) -> retarget.Reference:
        return retarget.retarget(plan_traj, self.steps, self.dt, self.model)

    def state0(self, ref: retarget.Reference | None = None):
        key = jax.random.PRNGKey(self.seed)
        if self.start == "reference" and ref is not None:
            return tracking.initial_state(self.env, key, ref.qpos[0], ref.qvel[0])
        return tracking.initial_state(self.env, key)

    def record(self, ref: retarget.Reference, gains: tracking.Gains) -> tracking.Rollout:
        return self.track(gains, tracking.targets(ref, self.model), self.state0(ref))

    def baselines(self) -> dict[str, tracking.Rollout]:
        zero = jnp.zeros((self.steps, 6))
        rand = jax.random.uniform(jax.random.PRNGKey(self.seed + 1), (self.steps, 6), minval=-1.0, maxval=1.0)
        return {name: self.open_loop(a, self.state0()) for name, a in (("zero_action", zero), ("random_action", rand))}


def make_demo(recorder: DemoRecorder, source: PlanSource, cfg: DemosConfig) -> dict:
    """Retarget, tune, record and save one plan's demonstration; returns its metadata."""
    from cheetah_jax.io import provenance, write_json
    from cheetah_jax.plan import load_plan
    from cheetah_jax.verify import verify

    plan = load_plan(source.file)
    check = verify(plan)
    if not check.ok:
        raise ConfigError(f"plan '{source.file}' fails the verifier (status {plan.status}): make a feasible plan first")
    traj = retarget.trajectory_from_plan(plan)
    ref = recorder.reference(traj)
    gains = cfg.controller.gains()
    if cfg.demos.tune:
        tgt = tracking.targets(ref, recorder.model)
        gains, _ = tuning.tune(recorder.track, gains, tgt, recorder.state0(ref), recorder.dt, cfg.tuning, recorder.model)
    out = recorder.record(ref, gains)
    out_dir = Path(cfg.demos.output) / source.name
    save_npz(out_dir / "demo.npz", demo_arrays(out, ref))
    meta = {
        "name": source.name,
        "plan": {"file": source.file, "made_by": source.made_by, "status": plan.status,
                 "objective": plan.objective, "solver": plan.solver.get("name"), "task": plan.config["task"],
                 "periodic": traj.periodic, "cycle_duration_s": traj.duration, "speed": traj.mean_speed},
        "env": {"name": tracking.ENV_NAME, "backend": tracking.BACKEND, "dt": recorder.dt, "steps": recorder.steps},
        "seed": cfg.demos.seed,
        "start": cfg.demos.start,
        "controller": gains.to_dict(),
        "tuned": cfg.demos.tune,
        "tuning": dataclasses.asdict(cfg.tuning) if cfg.demos.tune else None,
        **quality.episode_metrics(out.rewards, out.qpos, recorder.dt, recorder.model),
        "tracking": quality.tracking_metrics(out.qpos, ref, recorder.model),
        "reach": retarget.reach_report(ref),
        "fall_criterion": {"abs_pitch_above_rad": quality.FALL_PITCH, "torso_height_below_m": quality.FALL_HEIGHT},
        "provenance": provenance(),
    }
    write_json(out_dir / "demo.json", meta)
    return meta


def quality_table(rows: list[dict]) -> str:
    """Markdown table of the episodes (demos and baselines)."""
    head = ("| episode | plan speed m/s | mean speed m/s | return | fell | body y rms m | theta rms rad "
            "| back foot rms m | front foot rms m | joints rms rad |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]

    def f(v, spec=".3f"):
        return "-" if v is None else format(v, spec)

    for r in rows:
        t = r.get("tracking") or {}
        feet = t.get("feet_rms", {})
        lines.append(
            f"| {r['name']} | {f(t.get('plan_speed'), '.2f')} | {r['mean_speed']:.2f} | {r['return']:.1f} | "
            f"{'yes' if r['fell'] else 'no'} | {f(t.get('body_y_rms'))} | {f(t.get('body_theta_rms'))} | "
            f"{f(feet.get('back'))} | {f(feet.get('front'))} | {f(t.get('joints_rms'))} |"
        )
    return "\n".join(lines) + "\n"


def run(cfg: DemosConfig, config_path: str) -> list[dict]:
    """Every demo of the config plus the baselines; writes the quality table."""
    from cheetah_jax.io import atomic_write_text, provenance, write_json

    recorder = DemoRecorder(cfg.demos.steps, cfg.demos.seed, cfg.demos.start)
    rows = []
    for source in cfg.plans:
        meta = make_demo(recorder, source, cfg)
        print(f"{source.name}: return {meta['return']:.1f}, speed {meta['mean_speed']:.2f} m/s "
              f"(plan {meta['plan']['speed']:.2f}), fell {meta['fell']}", flush=True)
        rows.append({k: meta[k] for k in ("name", "return", "mean_speed", "fell", "first_fall_step", "tracking")})
    for name, out in recorder.baselines().items():
        rows.append({"name": name, **quality.episode_metrics(out.rewards, out.qpos, recorder.dt, recorder.model)})
    out_dir = Path(cfg.demos.output)
    write_json(out_dir / "quality.json", {"config": config_path, "seed": cfg.demos.seed, "start": cfg.demos.start,
                                          "steps": cfg.demos.steps, "episodes": rows, "provenance": provenance()})
    atomic_write_text(out_dir / "quality.md", quality_table(rows))
    return rows
