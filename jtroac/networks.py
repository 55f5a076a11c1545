"""Tanh-Gaussian actor and a critic ensemble held as one network (one fused call for all its Q's):
two members by default, the paper's twin critics."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # the official OAC / rlkit clamp
NUM_CRITICS = 2  # the paper's twin critics; --critics sets another ensemble size


class MLP(nn.Module):
    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x):
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.out)(x)


class Actor(nn.Module):
    """Returns the pre-tanh Gaussian's mean and std."""

    hidden: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs):
        out = MLP(self.hidden, 2 * self.action_size)(obs)
        mu, log_std = jnp.split(out, 2, axis=-1)
        log_std = jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)
        return mu, jnp.exp(log_std)


class Critic(nn.Module):
    """Q(s, a) for `size` independently initialised networks: output [..., size]."""

    hidden: Sequence[int]
    size: int = NUM_CRITICS

    @nn.compact
    def __call__(self, obs, action):
        ensemble = nn.vmap(
            MLP,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=-1,
            axis_size=self.size,
        )
        x = jnp.concatenate([obs, action], axis=-1)
        return ensemble(self.hidden, 1)(x)[..., 0, :]


def tanh_gaussian_sample(key, mu, std):
    """A reparameterised sample tanh(mu + std * eps) and its log-density (rlkit's TanhNormal),
    with the exact log-Jacobian where rlkit computes log(1 - tanh^2 + 1e-6): that one stops at
    about 13.8 nats per dimension once tanh saturates, the bang-bang regime (README, item 6)."""
    eps = jax.random.normal(key, mu.shape, mu.dtype)
    pre_tanh = mu + std * eps
    log_prob = jnp.sum(-0.5 * eps**2 - jnp.log(std) - 0.5 * jnp.log(2 * jnp.pi), axis=-1)
    # log|d tanh(u)/du| = 2 (log 2 - u - softplus(-2u)), numerically stable
    log_det = jnp.sum(2.0 * (jnp.log(2.0) - pre_tanh - jax.nn.softplus(-2.0 * pre_tanh)), axis=-1)
    return jnp.tanh(pre_tanh), log_prob - log_det


def ensemble_spread(q: jax.Array) -> jax.Array:
    """The ensemble's standard deviation over the last axis (of the members themselves, ddof 0).
    Two members: |Q1 - Q2| / 2, computed as such, so that the paper's twin critics keep their
    exact rule."""
    if q.shape[-1] == 2:
        return jnp.abs(q[..., 0] - q[..., 1]) / 2.0
    return jnp.std(q, axis=-1)


def confidence_bound(q: jax.Array, beta: jax.Array) -> jax.Array:
    """mean + beta * std over the ensemble (the last axis). Two critics: mean + beta |Q1 - Q2| / 2,
    so beta_LB = -1 is min(Q1, Q2) (clipped double Q), and beta_UB gives Eq. 1."""
    return jnp.mean(q, axis=-1) + beta * ensemble_spread(q)
