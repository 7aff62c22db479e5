"""An SB3 PPO ``MlpPolicy``'s deterministic action as a JAX function, to run inside jitted rollouts.

    a = clip(W_L tanh(... tanh(W_1 z + b_1) ...) + b_L, -1, 1),   z = clip((s - mu) / sqrt(var + eps), -c, c)

on the VecNormalize statistics (mu, var, eps, c) saved beside the policy. The DAgger labeller runs its learner
with it and a demonstration may track a policy's rollout (``demos.policy_reference``); a test checks it against
``model.predict``.
"""

from __future__ import annotations

import numpy as np


def jax_policy(model, stats) -> dict:
    """The parameters of an SB3 PPO MlpPolicy and its VecNormalize statistics, for :func:`policy_action`."""
    import jax.numpy as jnp
    import torch as th

    layers = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, th.nn.Linear)]
    layers.append(model.policy.action_net)
    params = {"w": [jnp.asarray(m.weight.detach().numpy()) for m in layers],
              "b": [jnp.asarray(m.bias.detach().numpy()) for m in layers],
              "mean": jnp.asarray(stats.obs_rms.mean, jnp.float32),
              "scale": jnp.asarray(1.0 / np.sqrt(stats.obs_rms.var + stats.epsilon), jnp.float32),
              "clip": jnp.float32(stats.clip_obs)}
    return params


def policy_action(params: dict, obs):
    """The deterministic action of the policy :func:`jax_policy` read (module docstring)."""
    import jax.numpy as jnp

    x = jnp.clip((obs - params["mean"]) * params["scale"], -params["clip"], params["clip"])
    for w, b in zip(params["w"][:-1], params["b"][:-1]):
        x = jnp.tanh(x @ w.T + b)
    return jnp.clip(x @ params["w"][-1].T + params["b"][-1], -1.0, 1.0)
