"""Random search over controller gains and the reference's phase, in vmapped batches of Brax rollouts.

A candidate is a `Gains` drawn around the base (joint gains scaled by s_p, derivative gains by s_d,
both log-uniform; feed-forward scales and pitch gains uniform in their ranges) and, for a periodic
plan, a phase offset: the reference starts at time j dt into its cycle, j uniform in
[0, cycle / dt), so that the gait can begin where it suits the start state. The base gains with
offset 0 are always candidate 0, so tuning never returns something worse than the base.

Stage 1 runs every candidate from the first episode's start state; stage 2 re-runs the `finalists`
best of stage 1 from every episode's start state and keeps the best by its mean score. The score is
the episode return (objective "return") or minus the summed RMS error of the feet relative to the
body (objective "tracking"); an episode that falls (`quality.falls`) scores -inf.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from cheetah_jax import kinematics as kin
from cheetah_jax.brax_bridge import quality
from cheetah_jax.brax_bridge.retarget import Reference
from cheetah_jax.brax_bridge.tracking import Gains, targets

OBJECTIVES = ("return", "tracking")


@dataclasses.dataclass(frozen=True)
class TuningOptions:
    candidates: int = 64  # candidates tried in stage 1, base included
    batch: int = 32  # rollouts per vmapped call
    finalists: int = 4  # best of stage 1 re-run from every episode's start state
    seed: int = 0  # numpy seed of the candidate draw
    objective: str = "return"  # "return": highest episode return; "tracking": least feet RMS error
    phase_offset: bool = True  # also draw where in its cycle a periodic reference starts
    kp_scale: tuple[float, float] = (0.4, 2.5)  # log-uniform multiplier of the base kp
    kd_scale: tuple[float, float] = (0.3, 3.0)  # log-uniform multiplier of the base kd
    spring_ff: tuple[float, float] = (0.0, 1.0)
    force_ff: tuple[float, float] = (0.0, 2.0)  # above 1 makes up for the legs the plan treats as massless
    kp_pitch: tuple[float, float] = (-150.0, 150.0)  # N m / rad
    kd_pitch: tuple[float, float] = (-15.0, 15.0)  # N m s / rad

    def validate(self) -> None:
        from cheetah_jax.config import ConfigError

        if self.objective not in OBJECTIVES:
            raise ConfigError(f"tuning.objective = '{self.objective}': choose one of {list(OBJECTIVES)}")
        if self.candidates < 1 or self.batch < 1 or self.finalists < 1:
            raise ConfigError("tuning.candidates, tuning.batch and tuning.finalists must be >= 1")
        if min(self.kp_scale + self.kd_scale) <= 0:
            raise ConfigError("tuning.kp_scale and tuning.kd_scale must be positive (log-uniform ranges)")


class Choice(NamedTuple):
    gains: Gains
    offset_steps: int  # the reference starts offset_steps * dt into its cycle
    stage1: list[dict]  # every candidate's episode metrics from the first start state
    stage2: list[dict]  # the finalists: candidate index, mean score, per-episode metrics


def draw_candidates(base: Gains, options: TuningOptions, cycle_steps: int) -> tuple[Gains, np.ndarray]:
    """`options.candidates` gain sets stacked on a leading axis and their phase offsets; row 0 is the base."""
    rng = np.random.default_rng(options.seed)
    n = options.candidates - 1

    def log_uniform(lo_hi):
        return np.exp(rng.uniform(np.log(lo_hi[0]), np.log(lo_hi[1]), n))

    kp = np.asarray(base.kp) * log_uniform(options.kp_scale)[:, None]
    kd = np.asarray(base.kd) * log_uniform(options.kd_scale)[:, None]
    drawn = [kp, kd] + [rng.uniform(*getattr(options, k), n) for k in ("spring_ff", "force_ff", "kp_pitch", "kd_pitch")]
    gains = Gains(*(jnp.concatenate([jnp.asarray(b)[None], jnp.asarray(d, float)]) for b, d in zip(base, drawn)))
    offsets = rng.integers(0, cycle_steps, n) if options.phase_offset and cycle_steps > 1 else np.zeros(n, int)
    return gains, np.concatenate([[0], offsets]).astype(int)


def tune(track, base: Gains, reference_at: Callable[[int], Reference], cycle_steps: int, states0,
         options: TuningOptions, model: kin.CheetahModel | None = None) -> Choice:
    """Best gains and phase offset (module docstring); `reference_at(j)` is the reference started j steps in,
    `states0` the batched start states of the episodes (the first is stage 1's)."""
    model = model or kin.load_model()
    gains, offsets = draw_candidates(base, options, cycle_steps)
    refs = {int(j): reference_at(int(j)) for j in np.unique(offsets)}
    tgts = {j: targets(ref, model) for j, ref in refs.items()}
    batched = jax.jit(jax.vmap(track))
    n_episodes = jax.tree.leaves(states0)[0].shape[0]

    def run(rows):
        """Metrics of (candidate, episode) rows, in calls of exactly `options.batch` rows (one compile)."""
        results = []
        for start in tqdm(range(0, len(rows), options.batch), desc="tuning", leave=False):
            chunk = rows[start : start + options.batch]
            padded = chunk + [chunk[-1]] * (options.batch - len(chunk))
            cand = np.array([c for c, _ in padded])
            tgt = jax.tree.map(lambda *a: jnp.stack(a), *(tgts[int(offsets[c])] for c in cand))
            state = jax.tree.map(lambda a: a[np.array([e for _, e in padded])], states0)
            out = batched(jax.tree.map(lambda a: a[cand], gains), tgt, state)
            rewards, qpos = np.asarray(out.rewards), np.asarray(out.qpos)
            for k, (c, _) in enumerate(chunk):
                ref = refs[int(offsets[c])]
                results.append({**quality.episode_metrics(rewards[k], qpos[k], ref.dt, model),
                                "tracking": quality.tracking_metrics(qpos[k], ref, model)})
        return results

    stage1 = run([(c, 0) for c in range(options.candidates)])
    scores = np.array([_score(r, options.objective) for r in stage1])
    finalists = [int(i) for i in np.argsort(-scores, kind="stable")[: options.finalists]]
    rows = [(c, e) for c in finalists for e in range(n_episodes)]
    results = run(rows)
    stage2 = []
    for k, c in enumerate(finalists):
        episodes = results[k * n_episodes : (k + 1) * n_episodes]
        stage2.append({"candidate": c, "offset_steps": int(offsets[c]), "episodes": episodes,
                       "score": float(np.mean([_score(r, options.objective) for r in episodes]))})
    best = max(stage2, key=lambda f: f["score"])["candidate"]
    return Choice(jax.tree.map(lambda a: a[best], gains), int(offsets[best]), stage1, stage2)


def _score(result: dict, objective: str) -> float:
    if result["fell"]:
        return -np.inf
    if objective == "return":
        return result["return"]
    return -sum(result["tracking"]["feet_rms"].values())
