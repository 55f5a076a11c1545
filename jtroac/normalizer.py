"""Running observation statistics (Brax's `normalize_observations`), pure and per agent.

Off by default (the paper feeds raw observations); on, actor and critics see
(obs - mean) / std with the mean and variance of every observation collected so far.
The replay buffer keeps raw observations, so a batch is normalised with the current statistics.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

STD_MIN = 1e-6


@struct.dataclass
class Stats:
    count: jax.Array
    mean: jax.Array
    sum_squares: jax.Array  # sum of squared deviations from the mean (Welford / Chan et al.)


def init(size: int) -> Stats:
    return Stats(count=jnp.float32(0), mean=jnp.zeros((size,), jnp.float32), sum_squares=jnp.zeros((size,), jnp.float32))


def update(stats: Stats, batch: jax.Array) -> Stats:
    """Adds a batch of observations [n, size] (the parallel form of Welford's update)."""
    n = jnp.float32(batch.shape[0])
    count = stats.count + n
    batch_mean = batch.mean(0)
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * n / count
    batch_squares = ((batch - batch_mean) ** 2).sum(0)
    sum_squares = stats.sum_squares + batch_squares + delta**2 * stats.count * n / count
    return Stats(count=count, mean=mean, sum_squares=sum_squares)


def normalize(stats: Stats, obs: jax.Array) -> jax.Array:
    std = jnp.sqrt(stats.sum_squares / jnp.maximum(stats.count, 1.0))
    return (obs - stats.mean) / jnp.maximum(std, STD_MIN)
