"""SAC's losses (Haarnoja et al. 2018/2019, as in the official OAC code), as pure functions of
their inputs. `jtroac.learner` composes them into one update step."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def critic_target(reward, terminated, next_q, next_log_prob, temperature, gamma, reward_scale):
    """r + gamma (1 - terminated) (next_q - temperature log pi(a'|s')), a' ~ pi(s'): next_q the
    target ensemble's Q_LB(s', a') [B, 1] for all critics, or each one's own target Q [B, N].
    Bootstrapped through a time limit; only a true termination stops it."""
    not_terminal = 1.0 - terminated.astype(jnp.float32)
    soft_value = next_q - temperature * next_log_prob
    return reward_scale * reward + gamma * not_terminal * soft_value


def critic_loss(q, target):
    """One mean squared TD error per critic, summed (rlkit's qf1_loss + qf2_loss): q [B, N], and
    target [B, N], one per member (a target shared by all broadcasts as [B, 1])."""
    return jnp.sum(jnp.mean((q - jax.lax.stop_gradient(target)) ** 2, axis=0))


def batch_correlation(x, y):
    """Pearson's correlation of x and y [B] over the batch; 0 where either is constant."""
    dx, dy = x - jnp.mean(x), y - jnp.mean(y)
    scale = jnp.sqrt(jnp.sum(dx * dx) * jnp.sum(dy * dy))
    return jnp.where(scale > 0, jnp.sum(dx * dy) / jnp.where(scale > 0, scale, 1.0), 0.0)


def actor_loss(log_prob, q_lb, temperature):
    """mean(temperature log pi(a|s) - Q_LB(s, a)), a ~ pi(s), with the current critics."""
    return jnp.mean(temperature * log_prob - q_lb)


def temperature_loss(log_temperature, log_prob, target_entropy):
    """-mean(log_temperature (log pi(a|s) + target_entropy)): the temperature rises while the
    policy's entropy is below the target (-|A|), and falls while it is above."""
    return -jnp.mean(log_temperature * jax.lax.stop_gradient(log_prob + target_entropy))
