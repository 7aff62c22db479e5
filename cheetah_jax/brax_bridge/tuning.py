"""Random search over controller gains, one vmapped batch of Brax rollouts at a time.

Candidates scale a base `Gains`: joint gains by s_p (log-uniform), derivative gains by s_d
(log-uniform), the feed-forward scales and the pitch gains uniform in their ranges. Each candidate
tracks the same reference from the same seeded start for the whole episode; the score is the
episode return (objective "return") or minus the summed RMS error of the feet relative to the body
(objective "tracking"), and a candidate that falls (`quality.falls`) scores -inf. The base gains are
always candidate 0, so tuning never returns something worse than the base.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from cheetah_jax.brax_bridge import kinematics as kin
from cheetah_jax.brax_bridge import quality
from cheetah_jax.brax_bridge.retarget import Reference
from cheetah_jax.brax_bridge.tracking import Gains, Targets

OBJECTIVES = ("return", "tracking")


@dataclasses.dataclass(frozen=True)
class TuningOptions:
    candidates: int = 64  # gain sets tried, base included
    batch: int = 32  # rollouts per vmapped call
    seed: int = 0  # numpy seed of the candidate draw
    objective: str = "return"  # "return": highest episode return; "tracking": least feet RMS error
    kp_scale: tuple[float, float] = (0.4, 2.5)  # log-uniform multiplier of the base kp
    kd_scale: tuple[float, float] = (0.3, 3.0)  # log-uniform multiplier of the base kd
    spring_ff: tuple[float, float] = (0.0, 1.0)
    force_ff: tuple[float, float] = (0.0, 1.0)
    kp_pitch: tuple[float, float] = (-150.0, 150.0)  # N m / rad
    kd_pitch: tuple[float, float] = (-15.0, 15.0)  # N m s / rad

    def validate(self) -> None:
        from cheetah_jax.config import ConfigError

        if self.objective not in OBJECTIVES:
            raise ConfigError(f"tuning.objective = '{self.objective}': choose one of {list(OBJECTIVES)}")
        if self.candidates < 1 or self.batch < 1:
            raise ConfigError("tuning.candidates and tuning.batch must be >= 1")
        if min(self.kp_scale + self.kd_scale) <= 0:
            raise ConfigError("tuning.kp_scale and tuning.kd_scale must be positive (log-uniform ranges)")


def draw_candidates(base: Gains, options: TuningOptions) -> Gains:
    """`options.candidates` gain sets stacked on a leading axis; row 0 is `base`."""
    rng = np.random.default_rng(options.seed)
    n = options.candidates - 1

    def log_uniform(lo_hi):
        return np.exp(rng.uniform(np.log(lo_hi[0]), np.log(lo_hi[1]), n))

    kp = np.asarray(base.kp) * log_uniform(options.kp_scale)[:, None]
    kd = np.asarray(base.kd) * log_uniform(options.kd_scale)[:, None]
    drawn = [kp, kd] + [rng.uniform(*getattr(options, k), n) for k in ("spring_ff", "force_ff", "kp_pitch", "kd_pitch")]
    return Gains(*(jnp.concatenate([jnp.asarray(b)[None], jnp.asarray(d, jnp.float32)]) for b, d in zip(base, drawn)))


def tune(track, base: Gains, ref: Reference, tgt: Targets, state0, options: TuningOptions,
         model: kin.CheetahModel | None = None) -> tuple[Gains, list[dict]]:
    """Best gains among non-falling candidates by `options.objective`, and every candidate's result."""
    model = model or kin.load_model()
    candidates = draw_candidates(base, options)
    batched = jax.jit(jax.vmap(track, in_axes=(0, None, None)))
    results = []
    for start in tqdm(range(0, options.candidates, options.batch), desc="tuning gains", leave=False):
        chunk = jax.tree.map(lambda a: a[start : start + options.batch], candidates)
        out = batched(chunk, tgt, state0)
        rewards, qpos = np.asarray(out.rewards), np.asarray(out.qpos)
        for r, q in zip(rewards, qpos):
            results.append({**quality.episode_metrics(r, q, ref.dt, model),
                            "tracking": quality.tracking_metrics(q, ref, model)})
    scores = [-np.inf if r["fell"] else _score(r, options.objective) for r in results]
    best = int(np.argmax(scores))
    return jax.tree.map(lambda a: a[best], candidates), results


def _score(result: dict, objective: str) -> float:
    if objective == "return":
        return result["return"]
    return -sum(result["tracking"]["feet_rms"].values())
