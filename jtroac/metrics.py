"""On-device accumulators of what the paper measures, per agent and per epoch.

Counted only for exploration steps (after warm-up): action histograms over 41 fixed bins
on [-1, 1], boundary counts (|a| > 0.95), the discontinuity cost of consecutive actions
within an episode (Eq. 5), line-search statistics, the critic ensemble's spread at the
exploration action and the trust region's improvement ratio rho (jtroac.trust_region).
Training returns count every episode that ended in the epoch; losses, the ensemble's spread
and its calibration against the TD error every gradient step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jtroac.config import HISTOGRAM_BINS, RHO_EDGES
from jtroac.exploration import Exploration
from jtroac.trust_region import improvement_ratio

BOUNDARY = 0.95
RHO_BINS = len(RHO_EDGES) + 1  # the bins between RHO_EDGES, and one beyond each end


@struct.dataclass
class Accumulator:
    exploration_steps: jax.Array  # actions counted below (envs x vector steps after warm-up)
    action_histogram: jax.Array  # [A, 41] counts
    boundary: jax.Array  # [A] counts of |a| > 0.95
    discontinuity_sum: jax.Array
    discontinuity_count: jax.Array
    j_histogram: jax.Array  # [k_max + 2] counts of the accepted j (k_max + 1: fallback at K = k_max)
    fallbacks: jax.Array  # j == K + 1, for each agent's own K
    ucb_gain_sum: jax.Array  # q_ub(mu_E) - q_ub(mu), 0 for SAC and for fallbacks
    not_improving: jax.Array  # accepted TROAC candidates with q_ub(mu_E) <= q_ub(mu): must stay 0
    spread_sum: jax.Array  # the critic ensemble's std at the exploration action (s, tanh(mu_E))
    rho_histogram: jax.Array  # [RHO_BINS] counts of rho at the optimistic agents' informative steps
    episodes: jax.Array
    return_sum: jax.Array
    updates: jax.Array
    critic_loss_sum: jax.Array
    actor_loss_sum: jax.Array
    temperature_loss_sum: jax.Array
    entropy_sum: jax.Array
    temperature_sum: jax.Array
    critic_spread_sum: jax.Array
    td_calibration_sum: jax.Array


def init(action_size: int, k_max: int) -> Accumulator:
    zero_i, zero_f = jnp.int32(0), jnp.float32(0.0)
    return Accumulator(
        exploration_steps=zero_i,
        action_histogram=jnp.zeros((action_size, HISTOGRAM_BINS), jnp.int32),
        boundary=jnp.zeros((action_size,), jnp.int32),
        discontinuity_sum=zero_f,
        discontinuity_count=zero_i,
        j_histogram=jnp.zeros((k_max + 2,), jnp.int32),
        fallbacks=zero_i,
        ucb_gain_sum=zero_f,
        not_improving=zero_i,
        spread_sum=zero_f,
        rho_histogram=jnp.zeros((RHO_BINS,), jnp.int32),
        episodes=zero_i,
        return_sum=zero_f,
        updates=zero_i,
        critic_loss_sum=zero_f,
        actor_loss_sum=zero_f,
        temperature_loss_sum=zero_f,
        entropy_sum=zero_f,
        temperature_sum=zero_f,
        critic_spread_sum=zero_f,
        td_calibration_sum=zero_f,
    )


def rho_bins(rho: jax.Array) -> jax.Array:
    """Bin index in 0..RHO_BINS - 1: 0 below RHO_EDGES[0], RHO_BINS - 1 from RHO_EDGES[-1] on."""
    return jnp.searchsorted(jnp.asarray(RHO_EDGES, jnp.float32), rho, side="right").astype(jnp.int32)


def histogram_bins(action: jax.Array) -> jax.Array:
    """Bin index in 0..40 of each action component on 41 equal bins over [-1, 1]."""
    index = jnp.floor((action + 1.0) / 2.0 * HISTOGRAM_BINS).astype(jnp.int32)
    return jnp.clip(index, 0, HISTOGRAM_BINS - 1)


def add_exploration(
    acc: Accumulator,
    action: jax.Array,
    previous_action: jax.Array,
    has_previous: jax.Array,
    search: Exploration,
    hp,
    spread: jax.Array,
) -> Accumulator:
    """Counts one vector step of exploration actions: action [N, A], search fields [N, ...], hp: HParams,
    spread [N]: the critic ensemble's std at each state's exploration action."""
    n, a = action.shape
    one_hot = jax.nn.one_hot(histogram_bins(action), HISTOGRAM_BINS, dtype=jnp.int32)  # [N, A, 41]
    jump = jnp.linalg.norm(action - previous_action, axis=-1)  # Eq. 5
    k_max = acc.j_histogram.shape[0] - 2
    # A fallback at an agent's own K < k_max sits at K + 1 in the histogram.
    j_one_hot = jax.nn.one_hot(jnp.clip(search.j, 0, k_max + 1), k_max + 2, dtype=jnp.int32)
    fell_back = search.j > hp.max_backtracks
    shifted = (hp.delta > 0) & ~fell_back  # an optimistic step was taken: OAC's, or TROAC's accepted one
    gain = jnp.where(shifted, search.q_mean - search.q_mu, 0.0)
    not_improving = hp.line_search & shifted & (search.q_mean <= search.q_mu)
    rho, informative = improvement_ratio(search)
    rho_counted = shifted & informative
    rho_one_hot = jax.nn.one_hot(rho_bins(rho), RHO_BINS, dtype=jnp.int32) * rho_counted[:, None]
    return acc.replace(
        exploration_steps=acc.exploration_steps + n,
        action_histogram=acc.action_histogram + one_hot.sum(0),
        boundary=acc.boundary + (jnp.abs(action) > BOUNDARY).sum(0).astype(jnp.int32),
        discontinuity_sum=acc.discontinuity_sum + jnp.sum(jnp.where(has_previous, jump, 0.0)),
        discontinuity_count=acc.discontinuity_count + jnp.sum(has_previous).astype(jnp.int32),
        j_histogram=acc.j_histogram + j_one_hot.sum(0),
        fallbacks=acc.fallbacks + fell_back.sum().astype(jnp.int32),
        ucb_gain_sum=acc.ucb_gain_sum + gain.sum(),
        not_improving=acc.not_improving + not_improving.sum().astype(jnp.int32),
        spread_sum=acc.spread_sum + spread.sum(),
        rho_histogram=acc.rho_histogram + rho_one_hot.sum(0),
    )


def add_episodes(acc: Accumulator, done: jax.Array, episode_return: jax.Array) -> Accumulator:
    return acc.replace(
        episodes=acc.episodes + done.sum().astype(jnp.int32),
        return_sum=acc.return_sum + jnp.sum(jnp.where(done, episode_return, 0.0)),
    )


def add_losses(acc: Accumulator, losses) -> Accumulator:
    """losses: fields of shape [U] for the U gradient steps of one vector step."""
    return acc.replace(
        updates=acc.updates + losses.critic.shape[0],
        critic_loss_sum=acc.critic_loss_sum + losses.critic.sum(),
        actor_loss_sum=acc.actor_loss_sum + losses.actor.sum(),
        temperature_loss_sum=acc.temperature_loss_sum + losses.temperature_loss.sum(),
        entropy_sum=acc.entropy_sum + losses.entropy.sum(),
        temperature_sum=acc.temperature_sum + losses.temperature.sum(),
        critic_spread_sum=acc.critic_spread_sum + losses.critic_spread.sum(),
        td_calibration_sum=acc.td_calibration_sum + losses.td_calibration.sum(),
    )


def _mean(total, count):
    return jnp.where(count > 0, total / jnp.maximum(count, 1), jnp.nan)


def summarize(acc: Accumulator) -> dict:
    """Per-epoch figures for one agent. NaN marks a mean over nothing (e.g. no episode ended)."""
    steps = acc.exploration_steps
    boundary = acc.boundary.astype(jnp.float32)
    return {
        "exploration_steps": steps,
        "train_return": _mean(acc.return_sum, acc.episodes),
        "train_episodes": acc.episodes,
        "boundary_fraction": _mean(boundary.sum(), steps * acc.boundary.shape[0]),
        "boundary_fraction_per_dim": _mean(boundary, steps),
        "discontinuity_cost": _mean(acc.discontinuity_sum, acc.discontinuity_count),
        "fallback_fraction": _mean(acc.fallbacks.astype(jnp.float32), steps),
        "ucb_gain": _mean(acc.ucb_gain_sum, steps),
        "not_improving": acc.not_improving,
        "exploration_spread": _mean(acc.spread_sum, steps),
        "critic_loss": _mean(acc.critic_loss_sum, acc.updates),
        "actor_loss": _mean(acc.actor_loss_sum, acc.updates),
        "temperature_loss": _mean(acc.temperature_loss_sum, acc.updates),
        "entropy": _mean(acc.entropy_sum, acc.updates),
        "temperature": _mean(acc.temperature_sum, acc.updates),
        "critic_spread": _mean(acc.critic_spread_sum, acc.updates),
        "td_calibration": _mean(acc.td_calibration_sum, acc.updates),
        "gradient_steps": acc.updates,
        "action_histogram": acc.action_histogram,
        "j_histogram": acc.j_histogram,
        "rho_histogram": acc.rho_histogram,
    }
