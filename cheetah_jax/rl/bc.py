"""Behaviour cloning of SB3 policies on planned demonstrations (the warm start).

Demonstrations are real Brax transitions ``(s_t, a_t, r_t, s_{t+1}, done_t)`` stored as ``.npz``
(``obs`` (T, 17), ``actions`` (T, 6), ``rewards`` (T), ``next_obs`` (T, 17), ``dones`` (T)).

Normalisation. The policy sees ``VecNormalize``-normalised inputs ``z = clip((s - mu) / sqrt(var + eps))``.
Before cloning, ``mu`` and ``var`` are set from the demonstration observations (``var`` floored so that
dimensions the gait hardly moves do not blow up off the demonstration), and the return statistics
from the demonstrations' reward stream (``R <- gamma R + r``, as ``VecNormalize`` does), so the clone
is trained on exactly the inputs and reward scale that RL fine-tuning then starts from.

Actor (PPO). Maximise the likelihood ``log N(a_t; mu_theta(z_t), sigma^2)`` through
``policy.evaluate_actions`` with ``log sigma`` held at a chosen value (a free ``log sigma`` would shrink
to the residual and leave PPO no exploration); after cloning ``log sigma`` is set to that value.

Critic (PPO). Regress ``V(z_t)`` on the demonstrations' discounted normalised returns
``G_t = r~_t + gamma G_{t+1}``, with the tail after a segment's last step bootstrapped by
``G_T = mean(r~) / (1 - gamma)`` (the demonstrations are periodic gaits that would continue).

Input noise (``obs_noise`` = sigma > 0). Every batch's normalised inputs are perturbed, ``z + sigma eps`` with
``eps ~ N(0, I)`` drawn afresh, and the actor fitted to the unperturbed labels: the clone is asked to act as the
expert near its labelled states too (a penalty on its slope, Bishop 1995). On DAgger's 11,000 labelled steps of
the 9 m/s gait it did not help (``results/clone_fits_dagger_fresh3``: fresh clones, 3 seeds each, 10 episodes
per clone): 1,396 without noise against 1,568, 1,432 and 1,116 with sigma 0.05, 0.1 and 0.2 at 30 epochs, and
2,325 against 1,855 with 0.1 at 300 epochs. The longer fit is what helped (30, 100, 300 epochs: 1,396, 2,104,
2,325).

Fitting. Adam over up to ``epochs`` passes of shuffled batches, the step size constant or decayed to zero on a
cosine (``lr_schedule``). With ``holdout`` > 0 the last share of every segment is kept out of the fit and the
deterministic action's squared error on it measured after every epoch; with ``patience`` > 0 the fit stops once
that error has not improved for ``patience`` epochs and keeps the best epoch's weights (early stopping: on
DAgger's one-draw MPC labels 1,000 epochs drove to ~600 where 300 drove to 2,400-3,100,
``results/clone_fits_dagger_long_fits``). Measured on DAgger's 20,000 labels of the 9 m/s gait
(``results/clone_fits_stopping``, 2 fit seeds each): stopped at epochs 44-52, 2,554 and no fall; 300 epochs at a
constant step 2,659; 300 on the cosine 2,912. Held-out action error is no proxy for closed-loop return here.

Actor (SAC). The squashed mean ``tanh(mu_theta(z_t))`` regressed on ``a_t`` by squared error, plus a
squared error pulling the state-dependent ``log sigma`` head to the chosen value. (The likelihood of the
tanh-squashed Gaussian is dominated by the saturated demonstration actions, ``atanh(+-1) -> inf``: cloned
that way, the actor reached a held-out MSE of 0.006 and a closed-loop return of -24; by squared error
0.0005 and 1518, against the demonstrations' 1608.) In the ``clone`` condition the replay buffer is prefilled
with the raw demonstration transitions (SB3 normalises samples with ``VecNormalize``); what the ``dapg`` and
``rlpd`` conditions add after cloning is :mod:`cheetah_jax.rl.demo_rl`.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecNormalize

from cheetah_jax.config import ConfigError


LR_SCHEDULES = ("constant", "cosine")


class Demos(NamedTuple):
    obs: np.ndarray  # (T, obs_dim)
    actions: np.ndarray  # (T, act_dim)
    rewards: np.ndarray  # (T,)
    next_obs: np.ndarray  # (T, obs_dim)
    ends: np.ndarray  # (T,) bool: last step of a recorded segment (file end, recorded done or truncation)


@dataclasses.dataclass(frozen=True)
class BCConfig:
    epochs: int = 50  # passes over the demonstration steps
    batch_size: int = 256  # demonstration steps per gradient step
    learning_rate: float = 1e-3  # Adam step size for the clone
    log_std: float = -1.0  # log sigma held during cloning and kept for fine-tuning
    critic: bool = True  # PPO: regress the value function on demonstration returns
    var_floor: float = 1e-2  # lower bound on the normalisation variance per observation dimension
    holdout: float = 0.2  # fraction of steps (the last of each file) kept out of training for validation
    seed: int = 0  # shuffling and input-noise seed
    obs_noise: float = 0.0  # std of the noise added to the actor's normalised inputs in every batch (0: none)
    patience: int = 0  # > 0: stop once the held-out action error has not improved for this many epochs, and keep
    # the best epoch's weights (needs holdout > 0; epochs is then the most); 0: all epochs
    lr_schedule: str = "constant"  # "constant", or "cosine": the step size decays to 0 over the epochs

    def validate(self) -> None:
        for name in ("epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"bc.{name} = {getattr(self, name)} is impossible: it must be >= 1")
        if not self.obs_noise >= 0.0:
            raise ConfigError(f"bc.obs_noise = {self.obs_noise}: a standard deviation in normalised units, >= 0")
        if not 0.0 <= self.holdout < 1.0:
            raise ConfigError(f"bc.holdout = {self.holdout}: the share of each segment held out, in [0, 1)")
        if self.patience < 0:
            raise ConfigError(f"bc.patience = {self.patience}: a number of epochs, >= 0 (0: no early stopping)")
        if self.patience and not self.holdout:
            raise ConfigError(f"bc.patience = {self.patience} stops on held-out steps, but bc.holdout = 0 holds none "
                              "out: set bc.holdout (e.g. 0.2), or patience = 0")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ConfigError(f"bc.lr_schedule = '{self.lr_schedule}': one of {', '.join(LR_SCHEDULES)}")


def load_demos(paths: list[str | Path]) -> Demos:
    """Concatenate demonstration files; each file end also ends a segment."""
    if not paths:
        raise ValueError("no demonstration files given")
    parts = []
    for path in paths:
        with np.load(path) as data:
            missing = {"obs", "actions", "rewards", "next_obs", "dones"} - set(data.files)
            if missing:
                raise ValueError(f"{path}: demonstration file lacks {sorted(missing)}")
            ends = data["dones"].astype(bool) | (data["truncations"].astype(bool) if "truncations" in data else False)
            ends[-1] = True
            parts.append(
                Demos(
                    data["obs"].astype(np.float32),
                    np.clip(data["actions"], -1.0, 1.0).astype(np.float32),
                    data["rewards"].astype(np.float32),
                    data["next_obs"].astype(np.float32),
                    ends,
                )
            )
    return Demos(*(np.concatenate(field) for field in zip(*parts)))


def segments(ends: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` index ranges of the recorded segments (``ends`` marks each one's last step)."""
    stops = np.flatnonzero(ends) + 1
    return list(zip(np.concatenate([[0], stops[:-1]]).tolist(), stops.tolist()))


def split_holdout(demos: Demos, fraction: float) -> tuple[Demos, Demos]:
    """Train/validation split keeping the last ``fraction`` of every segment for validation."""
    is_val = np.zeros(len(demos.rewards), dtype=bool)
    for start, stop in segments(demos.ends):
        is_val[stop - int(round(fraction * (stop - start))) : stop] = True
    parts = []
    for mask in (~is_val, is_val):
        index = np.flatnonzero(mask)
        ends = np.zeros(len(index), dtype=bool)  # a cut segment ends where it was cut
        ends[np.flatnonzero(np.diff(index) > 1)] = True
        ends[-1:] = True
        parts.append(Demos(*(field[mask] for field in demos[:-1]), ends | demos.ends[mask]))
    return parts[0], parts[1]


def discounted_returns(rewards: np.ndarray, ends: np.ndarray, gamma: float) -> np.ndarray:
    """``G_t = r_t + gamma G_{t+1}`` within segments, tail ``G_T = mean(r_segment) / (1 - gamma)``."""
    returns = np.empty(len(rewards), dtype=np.float64)
    for start, stop in segments(ends):
        tail = float(np.mean(rewards[start:stop])) / (1.0 - gamma)
        for t in range(stop - 1, start - 1, -1):
            tail = rewards[t] + gamma * tail
            returns[t] = tail
    return returns.astype(np.float32)


def init_normalization(vec_normalize: VecNormalize, demos: Demos, var_floor: float) -> None:
    """Set ``VecNormalize``'s observation and return statistics from the demonstrations."""
    obs = np.concatenate([demos.obs, demos.next_obs])
    vec_normalize.obs_rms.mean = obs.mean(axis=0).astype(np.float64)
    vec_normalize.obs_rms.var = np.maximum(obs.var(axis=0), var_floor).astype(np.float64)
    vec_normalize.obs_rms.count = float(len(obs))
    running = np.zeros(len(demos.rewards))
    for start, stop in segments(demos.ends):
        ret = 0.0
        for t in range(start, stop):
            ret = ret * vec_normalize.gamma + demos.rewards[t]
            running[t] = ret
    vec_normalize.ret_rms.mean = float(running.mean())
    vec_normalize.ret_rms.var = float(running.var())
    vec_normalize.ret_rms.count = float(len(running))


class FrozenRunningMeanStd(RunningMeanStd):
    """Observation statistics that no longer move: a clone's inputs stay normalised as they were when it was fit.
    (``VecNormalize`` updates its running statistics with every training step; the states a warm start's
    exploring rollouts visit shift them, and with them what the cloned network sees.)"""

    def update(self, arr: np.ndarray) -> None:
        pass


def _obs_stats_as(vec_normalize: VecNormalize, kind: type[RunningMeanStd]) -> None:
    """Give ``vec_normalize`` observation statistics of class ``kind`` holding the values it has now."""
    old = vec_normalize.obs_rms
    new = kind(shape=old.mean.shape)
    new.mean, new.var, new.count = old.mean.copy(), old.var.copy(), old.count
    vec_normalize.obs_rms = new


def freeze_obs_stats(vec_normalize: VecNormalize) -> None:
    """Keep ``vec_normalize``'s observation statistics as they are for the rest of the run (rewards still scale)."""
    _obs_stats_as(vec_normalize, FrozenRunningMeanStd)


def unfreeze_obs_stats(vec_normalize: VecNormalize) -> None:
    """Let frozen observation statistics (:func:`freeze_obs_stats`) move again from where they are."""
    if isinstance(vec_normalize.obs_rms, FrozenRunningMeanStd):
        _obs_stats_as(vec_normalize, RunningMeanStd)


def _batches(n: int, batch_size: int, rng: np.random.Generator):
    order = rng.permutation(n)
    for start in range(0, n, batch_size):
        yield order[start : start + batch_size]


def _actor_inputs(obs: th.Tensor, noise: float, generator: th.Generator) -> th.Tensor:
    """A batch's normalised inputs as the actor is fitted on them: perturbed by ``noise`` (module docstring)."""
    if noise == 0.0:
        return obs
    return obs + noise * th.randn(obs.shape, generator=generator, dtype=obs.dtype)


def action_error(model: PPO | SAC, vec_normalize: VecNormalize, demos: Demos) -> float:
    """Mean squared error between the deterministic policy action and the demonstration action."""
    actions, _ = model.predict(vec_normalize.normalize_obs(demos.obs), deterministic=True)
    return float(np.mean((np.clip(actions, -1.0, 1.0) - demos.actions) ** 2))


def value_parameters(policy) -> list[th.nn.Parameter]:
    """A PPO policy's value-function parameters: its own layers and head (SB3's MlpPolicy shares none with the
    actor)."""
    return [*policy.mlp_extractor.value_net.parameters(), *policy.value_net.parameters()]


def _fit_epochs(cfg: BCConfig, optimizer: th.optim.Optimizer, epoch: Callable[[], dict[str, float]],
                network: th.nn.Module, held_out_error: Callable[[], float] | None) -> dict:
    """Up to ``cfg.epochs`` calls of ``epoch`` (one pass over the batches; its mean losses go to the history), the
    step size following ``cfg.lr_schedule``. With ``held_out_error``, the error on the held-out steps after every
    epoch (``held_out_mse``), and with ``cfg.patience`` the fit stops once that error has not improved for
    ``patience`` epochs and ``network`` gets back the best epoch's weights (``best_epoch``, counted from 1)."""
    schedule = (th.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=cfg.epochs)
                if cfg.lr_schedule == "cosine" else None)
    history: dict = {}
    best_error, best_epoch, best_weights = np.inf, 0, None
    for n in range(1, cfg.epochs + 1):
        for name, value in epoch().items():
            history.setdefault(name, []).append(value)
        if schedule is not None:
            schedule.step()
        if held_out_error is None:
            continue
        error = held_out_error()
        history.setdefault("held_out_mse", []).append(error)
        if error < best_error:
            best_error, best_epoch = error, n
            if cfg.patience:
                best_weights = copy.deepcopy(network.state_dict())
        elif cfg.patience and n - best_epoch >= cfg.patience:
            break
    if best_weights is not None:
        network.load_state_dict(best_weights)
        history["best_epoch"] = best_epoch
    return history


def epoch_kept(history: dict) -> int:
    """The epoch (from 1) whose weights a fit of this history ended with: the best held-out one, or the last."""
    return history.get("best_epoch", len(history["actor_nll" if "actor_nll" in history else "actor_mse"]))


def _held_out_error(held_out: Demos | None, vec_normalize: VecNormalize, mean_action: Callable) -> Callable | None:
    """The action error on ``held_out`` of ``mean_action(normalised obs) -> deterministic action`` (None: none)."""
    if held_out is None or not len(held_out.rewards):
        return None
    obs = th.as_tensor(vec_normalize.normalize_obs(held_out.obs), dtype=th.float32)
    actions = th.as_tensor(held_out.actions)

    def error() -> float:
        with th.no_grad():
            return float(th.mean((th.clamp(mean_action(obs), -1.0, 1.0) - actions) ** 2))

    return error


def clone_ppo(model: PPO, vec_normalize: VecNormalize, demos: Demos, cfg: BCConfig,
              held_out: Demos | None = None) -> dict:
    """Behaviour-clone a PPO policy (actor by likelihood, critic on returns) on ``demos``, ``held_out`` measured
    (and stopped on, with ``cfg.patience``) after every epoch; returns a history dict."""
    policy = model.policy
    obs = th.as_tensor(vec_normalize.normalize_obs(demos.obs), dtype=th.float32)
    actions = th.as_tensor(demos.actions)
    rewards = vec_normalize.normalize_reward(demos.rewards.astype(np.float64)).astype(np.float32)
    returns = th.as_tensor(discounted_returns(rewards, demos.ends, model.gamma))
    with th.no_grad():
        policy.log_std.fill_(cfg.log_std)
    policy.log_std.requires_grad_(False)
    params = [p for p in policy.parameters() if p.requires_grad]
    if not cfg.critic:
        value = {id(p) for p in value_parameters(policy)}
        params = [p for p in params if id(p) not in value]
    optimizer = th.optim.Adam(params, lr=cfg.learning_rate)
    rng = np.random.default_rng(cfg.seed)
    generator = th.Generator().manual_seed(cfg.seed)

    def epoch() -> dict[str, float]:
        policy.set_training_mode(True)
        nll_sum, mse_sum = 0.0, 0.0
        for idx in _batches(len(obs), cfg.batch_size, rng):
            _, log_prob, _ = policy.evaluate_actions(_actor_inputs(obs[idx], cfg.obs_noise, generator), actions[idx])
            actor_loss = -log_prob.mean()
            values = policy.predict_values(obs[idx])  # the critic on the unperturbed inputs
            critic_loss = th.mean((values.flatten() - returns[idx]) ** 2)
            loss = actor_loss + (critic_loss if cfg.critic else 0.0)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            nll_sum += actor_loss.item() * len(idx)
            mse_sum += critic_loss.item() * len(idx)
        policy.set_training_mode(False)
        return {"actor_nll": nll_sum / len(obs), "critic_mse": mse_sum / len(obs)}

    mean_action = lambda z: policy.get_distribution(z).distribution.mean  # noqa: E731
    history = _fit_epochs(cfg, optimizer, epoch, policy, _held_out_error(held_out, vec_normalize, mean_action))
    policy.log_std.requires_grad_(True)
    return history


def adopt_ppo(model: PPO, vec_normalize: VecNormalize, clone: PPO, clone_stats: VecNormalize, log_std: float) -> None:
    """Start ``model`` from an already cloned PPO policy (a DAgger run's): its weights and its VecNormalize
    statistics, with ``log sigma`` set to ``log_std`` (PPO's initial exploration, not the clone's). Raises
    ValueError when the two networks differ."""
    theirs, ours = clone.policy.state_dict(), model.policy.state_dict()
    shapes = {name: tuple(tensor.shape) for name, tensor in theirs.items()}
    if shapes != {name: tuple(tensor.shape) for name, tensor in ours.items()}:
        raise ValueError(f"the clone's network ({shapes.get('mlp_extractor.policy_net.0.weight')} first layer) "
                         "differs from the learner's")
    model.policy.load_state_dict(theirs)
    with th.no_grad():
        model.policy.log_std.fill_(log_std)
    vec_normalize.obs_rms = copy.deepcopy(clone_stats.obs_rms)
    vec_normalize.ret_rms = copy.deepcopy(clone_stats.ret_rms)


def clone_sac(model: SAC, vec_normalize: VecNormalize, demos: Demos, cfg: BCConfig,
              held_out: Demos | None = None) -> dict:
    """Behaviour-clone SAC's actor (squashed mean regressed on the actions, log sigma head pulled to a value),
    ``held_out`` measured (and stopped on, with ``cfg.patience``) after every epoch."""
    actor = model.actor
    obs = th.as_tensor(vec_normalize.normalize_obs(demos.obs), dtype=th.float32)
    actions = th.as_tensor(demos.actions)
    optimizer = th.optim.Adam(actor.parameters(), lr=cfg.learning_rate)
    rng = np.random.default_rng(cfg.seed)
    generator = th.Generator().manual_seed(cfg.seed)

    def epoch() -> dict[str, float]:
        actor.set_training_mode(True)
        mse_sum = 0.0
        for idx in _batches(len(obs), cfg.batch_size, rng):
            mean, log_std, _ = actor.get_action_dist_params(_actor_inputs(obs[idx], cfg.obs_noise, generator))
            actor_loss = th.mean((th.tanh(mean) - actions[idx]) ** 2)
            loss = actor_loss + th.mean((log_std - cfg.log_std) ** 2)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            mse_sum += actor_loss.item() * len(idx)
        actor.set_training_mode(False)
        return {"actor_mse": mse_sum / len(obs)}

    mean_action = lambda z: th.tanh(actor.get_action_dist_params(z)[0])  # noqa: E731
    return _fit_epochs(cfg, optimizer, epoch, actor, _held_out_error(held_out, vec_normalize, mean_action))


def add_transitions(buffer: ReplayBuffer, demos: Demos) -> int:
    """Add the raw demonstration transitions to an SB3 replay buffer, ``buffer.n_envs`` at a time (segment ends are
    truncations, not terminals); returns how many were added (a whole number of rows)."""
    n_envs = buffer.n_envs
    count = (len(demos.rewards) // n_envs) * n_envs
    not_done = np.zeros(n_envs, dtype=bool)
    for start in range(0, count, n_envs):
        stop = start + n_envs
        buffer.add(
            demos.obs[start:stop],
            demos.next_obs[start:stop],
            demos.actions[start:stop],
            demos.rewards[start:stop],
            not_done,
            [{} for _ in range(n_envs)],
        )
    return count
