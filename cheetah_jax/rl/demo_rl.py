"""RL that keeps the demonstrations after the clone: DAPG for PPO; RLPD-style demo batches, critic pre-training for SAC.

Behaviour cloning (:mod:`cheetah_jax.rl.bc`) only initialises the networks; the study's conditions ``dapg`` and
``rlpd`` keep the demonstrations ``D = {(s_t, a_t, r_t, s_{t+1})}`` in the learning itself. Every demonstration
input is normalised as the policy sees its own: ``z = VecNormalize(s)`` with the running statistics of the moment.

PPO, DAPG-style (Rajeswaran et al. 2018; mjrl: ``lambda0 = 1``, ``lambda1 = 0.95``). PPO update ``k`` (one
rollout, ``n_epochs`` passes of minibatches; ``k = 0`` for the first after cloning) minimises, on every minibatch,

    L = L_PPO + lambda_k * L_BC,    lambda_k = lambda0 * lambda1^k,
    L_BC = -(1/B) sum_{i in batch} log N(a_i; mu_theta(z_i), sg(sigma)^2),

``B`` demonstration steps drawn uniformly with replacement, anew for every minibatch, by the term's own NumPy
generator. ``sg`` stops the gradient: the term pulls the mean towards the demonstrations and leaves ``log sigma``
to PPO, as the clone holds ``log sigma`` fixed (a free one shrinks to the cloning residual and leaves no
exploration). The term's weight is absolute (mjrl scales it by the batch's largest advantage; SB3 PPO normalises
advantages to unit std, so ``lambda0 = 1`` is of that order). Implementation: SB3's ``PPO.train`` builds its loss
inline and, per minibatch, calls ``optimizer.zero_grad(); loss.backward(); clip_grad_norm_; optimizer.step()``.
:class:`DAPG` wraps ``zero_grad`` for the duration of ``train`` so that it also back-propagates
``lambda_k L_BC``: ``.grad`` then holds ``grad(lambda_k L_BC) + grad(L_PPO)`` before clipping, which is the clipped
gradient of ``L`` without copying ``train``. The term (demonstrations, ``k``, generator) is :class:`DemoTerm`,
kept out of SB3's ``.zip`` (the published policy is a plain PPO file) and saved in ``checkpoint.pkl``.

SAC, RLPD-style (Ball et al. 2023). (a) Critic pre-training: before online learning, ``critic_steps`` gradient
steps of SAC's own soft TD loss on demonstration batches, with the cloned actor ``pi`` and the entropy weight
``alpha`` held fixed,

    y = r + gamma * (min_j Q'_j(z', a') - alpha log pi(a'|z')),  a' ~ pi(.|z'),
    L_Q = 1/2 sum_j mean (Q_j(z, a) - y)^2,   Q' <- (1 - tau_pre) Q' + tau_pre Q,

(demonstration segment ends are truncations, so every step bootstraps). With SAC's ``tau = 0.005`` the target
would move too slowly to propagate returns over ``1 / (1 - gamma)`` steps in a few thousand steps, hence its own
``critic_tau``. (b) Demo share: :class:`DemoMixReplayBuffer` keeps the demonstrations in a buffer of their own,
never overwritten by online data, and every sampled batch of ``n`` holds exactly ``round(demo_ratio * n)``
demonstration transitions (first) and ``n - round(demo_ratio * n)`` online ones, each part uniform over its
buffer. Both buffers use NumPy's global generator, as SB3's own does, and travel in ``checkpoint.pkl``. With
``demo_decay_steps = N > 0`` the share decays linearly with the online transitions taken in so far (``t``, all envs
together: SAC stores every env step, so ``t`` is the run's env step count), ``demo_ratio * max(0, 1 - t / N)``:
demonstrations that help early stop holding the learner at their own return once it has data of its own
(``N = 0``: the share is held for the whole run). The share of the moment is logged with every evaluation.

SAC, RLPD as published (condition ``rlpd_paper``; Ball et al. 2023). No cloning and no pre-training: SAC from
scratch whose every batch is half demonstrations (``DemoMixReplayBuffer`` with ``demo_ratio = 1/2``, "symmetric
sampling") from the first step on, LayerNorm after every hidden layer of the critics (:class:`LayerNormSACPolicy`:
it bounds ``Q`` on actions the data never took, without a conservative penalty), and more critic updates per env
step (``warmstart.rlpd_paper.gradient_steps`` replaces ``sac.gradient_steps``). The paper's ensemble of 10 critics
with a random pair in the target is left out: at UTD 20 it is 100x the updates this 2-core machine affords.

SAC, critic warm-up (condition ``warmup``). Critics that have never seen the clone's own data pull its actor off
the demonstration in the first updates (the study's early dip). So for the first ``steps`` env steps the cloned
actor collects data and only the critics learn: :class:`CriticWarmupSAC` sets the actor's and the entropy weight's
Adam step sizes to 0 while ``num_timesteps <= actor_frozen_until`` (Adam moves a parameter by ``lr x m / (sqrt(v) +
eps)``, so nothing moves; the moments still accumulate), then joint SAC updates follow. ``behaviour_noise = s``
adds ``N(0, s^2)`` to every (scaled, clipped) action the frozen clone takes, so the critics' data holds actions off
its distribution. ``warmstart.critic_layer_norm``
gives this condition (or any SAC one) ``rlpd_paper``'s LayerNorm critics. With ``warmstart.warmup.actor_bc = w_0 > 0``
the actor then learns with a cloning term on the labelled steps (TD3+BC, Fujimoto & Gu 2021, with a weight that
fades): every actor gradient step minimises

    L_pi + w_t * mean_B |Q(z, a)| * (1/B) sum_{i in B} ||pi_det(z_i) - a_i||^2,   w_t = w_0 max(0, 1 - (t - T) / N),

``pi_det`` the squashed mean action, ``a`` the label (in SAC's [-1, 1] scale), ``B`` a fresh batch of
``actor_bc_batch`` labelled steps, ``T`` the warm-up's steps, ``N = actor_bc_decay_steps`` (0: held); the scale
``mean |Q|`` (no gradient) makes ``w`` TD3+BC's ``1 / alpha``. With ``actor_bc_q_filter`` a labelled step counts
only where the critics prefer its label to the actor's action, ``min_j Q_j(z, a) > min_j Q_j(z, pi_det(z))`` (the
Q-filter of Nair et al. 2018): the term lets go of a state once the critics rate the policy above the label there,
so it fades by itself as the policy improves (the sum still divided by B). As for DAPG, :class:`CriticWarmupSAC`
wraps the actor optimizer's ``zero_grad`` during ``train`` to back-propagate the term (:class:`ActorCloningTerm`,
saved in ``checkpoint.pkl``).

PPO, value warm-up (condition ``warmup``). A clone adopted from a DAgger run comes with an untrained value net, and
PPO's first advantages from it are noise that moves the cloned actor as much as any signal. So for the first
``steps`` env steps :class:`CriticWarmupPPO` trains the value net alone on the clone's own rollouts: the actor's
parameters (``log sigma`` included) take no gradient in those updates (PPO's one Adam skips a parameter without
one), then PPO's joint updates follow.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.utils import polyak_update

from cheetah_jax.config import ConfigError
from cheetah_jax.rl import bc


@dataclasses.dataclass(frozen=True)
class DAPGConfig:
    lambda0: float = 1.0  # initial weight of the behaviour-cloning term
    lambda1: float = 0.95  # its decay per PPO update: lambda_k = lambda0 * lambda1**k
    batch_size: int = 256  # demonstration steps per PPO minibatch

    def validate(self) -> None:
        if self.lambda0 < 0 or not 0 <= self.lambda1 <= 1 or self.batch_size < 1:
            raise ConfigError(f"warmstart.dapg = {self} is impossible: it needs lambda0 >= 0, 0 <= lambda1 <= 1, "
                              "batch_size >= 1")


@dataclasses.dataclass(frozen=True)
class RLPDConfig:
    demo_ratio: float = 0.5  # share of every SAC batch drawn from the demonstrations
    demo_decay_steps: int = 0  # env steps over which that share falls linearly to 0 (0: held for the whole run)
    critic_steps: int = 10_000  # critic pre-training gradient steps on the demonstrations (0: none)
    critic_tau: float = 0.05  # target smoothing during critic pre-training

    def validate(self) -> None:
        if (not 0 <= self.demo_ratio < 1 or self.demo_decay_steps < 0 or self.critic_steps < 0
                or not 0 < self.critic_tau <= 1):
            raise ConfigError(f"warmstart.rlpd = {self} is impossible: it needs 0 <= demo_ratio < 1, "
                              "demo_decay_steps >= 0, critic_steps >= 0, 0 < critic_tau <= 1")


@dataclasses.dataclass(frozen=True)
class RLPDPaperConfig:
    demo_ratio: float = 0.5  # share of every batch from the demonstrations (the paper's symmetric sampling)
    demo_decay_steps: int = 0  # env steps over which that share falls linearly to 0 (0: the paper's, held)
    gradient_steps: int = 8  # SAC gradient steps per vector step of 8 envs: UTD 1 (the other conditions: 0.5)

    def validate(self) -> None:
        if not 0 < self.demo_ratio < 1 or self.demo_decay_steps < 0 or self.gradient_steps < 1:
            raise ConfigError(f"warmstart.rlpd_paper = {self} is impossible: it needs 0 < demo_ratio < 1, "
                              "demo_decay_steps >= 0 and gradient_steps >= 1")


@dataclasses.dataclass(frozen=True)
class WarmupConfig:
    steps: int = 10_000  # env steps of critic-only updates after the clone (SAC: actor and entropy weight frozen;
    # PPO: the actor and log sigma frozen, the value net alone learning)
    actor_bc: float = 0.0  # SAC: w_0, the weight of the actor's cloning term once it learns (module docstring;
    # TD3+BC's 1 / alpha, 0.4 there); 0: none
    actor_bc_decay_steps: int = 0  # env steps after the warm-up over which w falls linearly to 0 (0: held)
    actor_bc_batch: int = 256  # labelled steps per gradient step of the term
    behaviour_noise: float = 0.0  # SAC: std of Gaussian noise on the frozen clone's actions (SAC's [-1, 1] scale)
    # during the warm-up, so that the critics see actions off the clone's narrow distribution; 0: none
    actor_bc_q_filter: bool = False  # SAC: the cloning term only on labelled steps whose label the critics rate
    # above the actor's action (module docstring)

    def validate(self) -> None:
        if (self.steps < 0 or self.actor_bc < 0 or self.actor_bc_decay_steps < 0 or self.actor_bc_batch < 1
                or self.behaviour_noise < 0):
            raise ConfigError(f"warmstart.warmup = {self} is impossible: it needs steps >= 0, actor_bc >= 0, "
                              "actor_bc_decay_steps >= 0, actor_bc_batch >= 1 and behaviour_noise >= 0")


# ------------------------------------------------------------------------------------------------ PPO
@dataclasses.dataclass
class DemoTerm:
    """The DAPG term's data and state: raw demonstration observations and actions, update count, sampler."""

    obs: np.ndarray
    actions: np.ndarray
    cfg: DAPGConfig
    rng: np.random.Generator
    updates: int = 0  # k: PPO updates done with the term

    @classmethod
    def create(cls, demos: bc.Demos, cfg: DAPGConfig, seed: int) -> DemoTerm:
        return cls(demos.obs, demos.actions, cfg, np.random.default_rng(seed))

    @property
    def weight(self) -> float:
        return self.cfg.lambda0 * self.cfg.lambda1 ** self.updates

    def sample(self) -> tuple[np.ndarray, np.ndarray]:
        index = self.rng.integers(len(self.obs), size=self.cfg.batch_size)
        return self.obs[index], self.actions[index]


@contextlib.contextmanager
def added_gradient(optimizer: th.optim.Optimizer, term: Callable[[], tuple[th.Tensor, float]]):
    """While the block runs, every ``optimizer.zero_grad()`` is followed by ``term()[0].backward()``, so the next
    ``backward`` and ``step`` of the wrapped training code use the gradient of its loss plus the term's (the
    module docstring's DAPG and SAC cloning terms). Yields the list of ``term()[1]`` values, one per call."""
    zero_grad, logged = optimizer.zero_grad, []

    def zero_grad_then_term_gradient(set_to_none: bool = True) -> None:
        zero_grad(set_to_none)
        loss, value = term()
        loss.backward()
        logged.append(value)

    optimizer.zero_grad = zero_grad_then_term_gradient
    try:
        yield logged
    finally:
        del optimizer.zero_grad


class DAPG(PPO):
    """PPO whose every minibatch gradient also holds ``lambda_k * grad L_BC`` (see the module docstring)."""

    demo_term: DemoTerm | None = None

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "demo_term"]

    def demo_nll(self) -> th.Tensor:
        """``L_BC`` on a fresh demonstration minibatch, through the current normalisation, sigma not trained."""
        obs, actions = self.demo_term.sample()
        z = th.as_tensor(self.get_vec_normalize_env().normalize_obs(obs), dtype=th.float32)
        gaussian = self.policy.get_distribution(z).distribution
        detached = th.distributions.Normal(gaussian.mean, gaussian.stddev.detach())
        return -detached.log_prob(th.as_tensor(actions)).sum(dim=-1).mean()

    def train(self) -> None:
        term = self.demo_term
        weight = term.weight

        def weighted_nll() -> tuple[th.Tensor, float]:
            nll = self.demo_nll()
            return weight * nll, nll.item()

        with added_gradient(self.policy.optimizer, weighted_nll) as nlls:
            super().train()
        term.updates += 1
        self.logger.record("train/bc_weight", weight)
        self.logger.record("train/bc_nll", float(np.mean(nlls)))


# ------------------------------------------------------------------------------------------------ SAC
class DemoMixReplayBuffer(ReplayBuffer):
    """SB3's replay buffer for the online transitions, plus the demonstrations in a buffer of their own; every
    batch holds ``round(demo_share * n)`` demonstration transitions, then online ones (the share: module docstring)."""

    demo_decay_steps: int = 0  # class defaults: a buffer pickled before the decay existed holds its share
    online_transitions: int = 0

    def __init__(self, *args, demo_ratio: float = 0.5, demo_decay_steps: int = 0, **kwargs):
        super().__init__(*args, **kwargs)
        self.demo_ratio, self.demo_decay_steps = demo_ratio, demo_decay_steps
        self.online_transitions = 0  # taken in by add(), all envs together
        self.demos: ReplayBuffer | None = None

    @property
    def demo_share(self) -> float:
        """The share of the next batch drawn from the demonstrations."""
        if not self.demo_decay_steps:
            return self.demo_ratio
        return self.demo_ratio * max(0.0, 1.0 - self.online_transitions / self.demo_decay_steps)

    def add(self, *args, **kwargs) -> None:
        super().add(*args, **kwargs)
        self.online_transitions += self.n_envs

    def set_demonstrations(self, demos: bc.Demos) -> int:
        """Hold the raw demonstration transitions (SB3 normalises samples with ``VecNormalize``); returns how many."""
        self.demos = ReplayBuffer(len(demos.rewards), self.observation_space, self.action_space, self.device, n_envs=1)
        return bc.add_transitions(self.demos, demos)

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:
        n_demo = round(self.demo_share * batch_size)
        if n_demo == 0:  # the share has decayed: online data alone
            return super().sample(batch_size, env)
        demo, online = self.demos.sample(n_demo, env), super().sample(batch_size - n_demo, env)
        return ReplayBufferSamples(*(None if d is None else th.cat([d, o]) for d, o in zip(demo, online)))


class LayerNormCritic(ContinuousCritic):
    """SB3's twin Q networks with a LayerNorm after every hidden linear layer (before its activation)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        first = self.q_networks[0]
        layers = [m for m in first if isinstance(m, th.nn.Linear)]
        activation = type(next(m for m in first if not isinstance(m, th.nn.Linear)))
        net_arch = [layer.out_features for layer in layers[:-1]]
        self.q_networks = []
        for idx in range(self.n_critics):
            q_net = th.nn.Sequential(*create_mlp(layers[0].in_features, 1, net_arch, activation,
                                                 post_linear_modules=[th.nn.LayerNorm]))
            self.add_module(f"qf{idx}", q_net)  # replaces SB3's network of the same name
            self.q_networks.append(q_net)


class LayerNormSACPolicy(SACPolicy):
    """SAC's MLP policy whose critics (and their targets) are :class:`LayerNormCritic`."""

    def make_critic(self, features_extractor=None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormCritic(**critic_kwargs).to(self.device)


def _entropy_weight(model: SAC) -> th.Tensor:
    return th.exp(model.log_ent_coef.detach()) if model.ent_coef_optimizer is not None else model.ent_coef_tensor


def critic_loss(model: SAC, data: ReplayBufferSamples) -> th.Tensor:
    """SAC's soft TD loss ``L_Q`` of its critics on ``data`` (targets from the actor and target critics)."""
    with th.no_grad():
        next_actions, next_log_prob = model.actor.action_log_prob(data.next_observations)
        next_qs = th.cat(model.critic_target(data.next_observations, next_actions), dim=1)
        next_q = next_qs.min(dim=1, keepdim=True).values
        next_q = next_q - _entropy_weight(model) * next_log_prob.reshape(-1, 1)
        target = data.rewards + (1 - data.dones) * model.gamma * next_q
    return 0.5 * sum(F.mse_loss(q, target) for q in model.critic(data.observations, data.actions))


def demo_critic_fit(model: SAC, demos: ReplayBuffer) -> dict:
    """``L_Q`` and the mean of ``min_j Q_j(z, a)`` over every demonstration transition (a diagnostic: no update).
    In the transient the TD loss can grow while ``Q`` rises towards its fixed point, ``~ r / (1 - gamma)``."""
    data = demos._get_samples(np.arange(demos.size()), model.get_vec_normalize_env())
    with th.no_grad():
        q = th.min(th.cat(model.critic(data.observations, data.actions), dim=1), dim=1).values
        return {"td_loss": float(critic_loss(model, data)), "q_mean": float(q.mean())}


def pretrain_critic(model: SAC, cfg: RLPDConfig) -> dict:
    """Fit SAC's critics on the demonstrations of its :class:`DemoMixReplayBuffer` (actor and alpha fixed)."""
    demos, env = model.replay_buffer.demos, model.get_vec_normalize_env()
    before = demo_critic_fit(model, demos)
    model.policy.set_training_mode(True)
    for _ in range(cfg.critic_steps):
        loss = critic_loss(model, demos.sample(model.batch_size, env))
        model.critic.optimizer.zero_grad()
        loss.backward()
        model.critic.optimizer.step()
        polyak_update(model.critic.parameters(), model.critic_target.parameters(), cfg.critic_tau)
        polyak_update(model.batch_norm_stats, model.batch_norm_stats_target, 1.0)
    model.policy.set_training_mode(False)
    return {"steps": cfg.critic_steps, "before": before, "after": demo_critic_fit(model, demos)}


class CriticWarmupPPO(PPO):
    """PPO whose actor stays frozen, the value net alone learning, until ``actor_frozen_until`` env steps (module
    docstring)."""

    actor_frozen_until: int = 0

    def train(self) -> None:
        if self.num_timesteps > self.actor_frozen_until:  # the updates after the first `steps` env steps
            return super().train()
        value = {id(p) for p in bc.value_parameters(self.policy)}
        actor = [p for p in self.policy.parameters() if id(p) not in value]
        for parameter in actor:
            parameter.requires_grad_(False)
        try:
            super().train()
        finally:
            for parameter in actor:
                parameter.requires_grad_(True)


@dataclasses.dataclass
class ActorCloningTerm:
    """The SAC actor's cloning term (condition warmup): raw labelled observations and actions, weight, sampler."""

    obs: np.ndarray
    actions: np.ndarray
    cfg: WarmupConfig
    rng: np.random.Generator

    @classmethod
    def create(cls, demos: bc.Demos, cfg: WarmupConfig, seed: int) -> ActorCloningTerm:
        return cls(demos.obs, demos.actions, cfg, np.random.default_rng(seed))

    def weight(self, env_steps: int) -> float:
        """``w_t = w_0 max(0, 1 - (t - steps) / decay_steps)`` after the warm-up's ``steps`` (held if 0)."""
        if self.cfg.actor_bc_decay_steps == 0:
            return self.cfg.actor_bc
        return self.cfg.actor_bc * max(0.0, 1.0 - (env_steps - self.cfg.steps) / self.cfg.actor_bc_decay_steps)

    def sample(self) -> tuple[np.ndarray, np.ndarray]:
        index = self.rng.integers(len(self.obs), size=self.cfg.actor_bc_batch)
        return self.obs[index], self.actions[index]


class CriticWarmupSAC(SAC):
    """SAC whose actor and entropy weight stay frozen until ``actor_frozen_until`` env steps, and whose actor then
    learns with the cloning term ``actor_term`` if one is set (module docstring)."""

    actor_frozen_until: int = 0
    actor_term: ActorCloningTerm | None = None
    behaviour_noise: float = 0.0  # std of the noise on the frozen clone's actions (WarmupConfig.behaviour_noise)
    actor_bc_kept: tuple[float, ...] = ()  # per cloning-term call of the last ``train``: the fraction of labels kept

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "actor_term", "actor_bc_kept"]

    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1):
        """SB3's exploration step, with N(0, behaviour_noise^2) added to every scaled action while the actor is
        frozen (NumPy's global generator, which the checkpoint restores)."""
        if self.behaviour_noise > 0 and self.num_timesteps < self.actor_frozen_until:
            shape = (n_envs, *self.action_space.shape)
            action_noise = NormalActionNoise(np.zeros(shape), np.full(shape, self.behaviour_noise))
        return super()._sample_action(learning_starts, action_noise, n_envs)

    def actor_cloning_loss(self) -> tuple[th.Tensor, float]:
        """``mean|Q(z, a)| * mean ||pi_det(z) - a||^2`` on a fresh labelled batch (the scale takes no gradient), and
        the squared error alone."""
        obs, actions = self.actor_term.sample()
        z = th.as_tensor(self.get_vec_normalize_env().normalize_obs(obs), dtype=th.float32)
        labels = th.as_tensor(self.policy.scale_action(actions), dtype=th.float32)
        policy_actions = self.actor(z, deterministic=True)
        with th.no_grad():
            q_labels = th.cat(self.critic(z, labels), dim=1)
            scale = q_labels.abs().mean()
            keep = th.ones(len(labels))
            if self.actor_term.cfg.actor_bc_q_filter:
                q_policy = th.cat(self.critic(z, policy_actions), dim=1)
                keep = (q_labels.min(dim=1).values > q_policy.min(dim=1).values).float()
        self.actor_bc_kept = (*self.actor_bc_kept, keep.mean().item())
        error = (keep * ((policy_actions - labels) ** 2).sum(dim=-1)).mean()
        return scale * error, error.item()

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        term, frozen = self.actor_term, self.num_timesteps <= self.actor_frozen_until
        weight = 0.0 if term is None or frozen else term.weight(self.num_timesteps)
        if weight == 0:
            return super().train(gradient_steps, batch_size)

        def weighted_term() -> tuple[th.Tensor, float]:
            loss, error = self.actor_cloning_loss()
            return weight * loss, error

        self.actor_bc_kept = ()
        with added_gradient(self.actor.optimizer, weighted_term) as errors:
            super().train(gradient_steps, batch_size)
        self.logger.record("train/actor_bc_weight", weight)
        self.logger.record("train/actor_bc_error", float(np.mean(errors)))
        self.logger.record("train/actor_bc_kept", float(np.mean(self.actor_bc_kept)))

    def _update_learning_rate(self, optimizers) -> None:
        super()._update_learning_rate(optimizers)
        if self.num_timesteps <= self.actor_frozen_until:  # the updates of the first `steps` env steps
            for optimizer in (self.actor.optimizer, self.ent_coef_optimizer):
                for group in (optimizer.param_groups if optimizer is not None else []):
                    group["lr"] = 0.0
