"""The exploration mean of OAC (Eq. 3) and TROAC (Eq. 4, Algorithm 1), for one state.

Written for one state and vmapped by the caller over the states of a batch. Everything is
a function of the pre-tanh action, as in the official OAC code (microsoft/oac-explore,
`optimistic_exploration.py`), which takes the UCB's gradient in pre-tanh space.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

# The official code's `10e-6` in the denominator of the normalised shift.
SHIFT_EPS = 1e-5


class Exploration(NamedTuple):
    """The result of the search for one state, with what the metrics need."""

    mean: jax.Array  # mu_E [A]
    j: jax.Array  # accepted backtracking index 0..K, or K + 1 for the fallback to mu
    q_mu: jax.Array  # q_ub(mu)
    q_mean: jax.Array  # q_ub(mu_E), evaluated again after the search
    predicted: jax.Array = 0.0  # g . (mu_E - mu): the improvement the UCB's linearisation at mu predicts


def optimistic_shift(grad: jax.Array, std: jax.Array, delta: jax.Array) -> jax.Array:
    """Eq. 3's step: sqrt(2 delta) Sigma_T g / ||g||_Sigma_T, with Sigma_T = diag(std**2)."""
    var = std**2
    norm = jnp.sqrt(jnp.sum(grad * grad * var))
    return jnp.sqrt(2.0 * delta) * var * grad / (norm + SHIFT_EPS)


def explore(
    q_ub: Callable[[jax.Array], jax.Array],
    mu: jax.Array,
    std: jax.Array,
    *,
    delta,
    alpha,
    max_backtracks,
    line_search,
) -> Exploration:
    """Eq. 3 (line_search False) or Eq. 4 with backtracking (line_search True), for one state."""
    delta = jnp.asarray(delta, jnp.float32)
    alpha = jnp.asarray(alpha, jnp.float32)
    max_backtracks = jnp.asarray(max_backtracks, jnp.int32)
    line_search = jnp.asarray(line_search, jnp.bool_)

    q_mu, grad = jax.value_and_grad(q_ub)(mu)
    shift = optimistic_shift(grad, std, delta)
    optimistic = delta > 0

    def candidate(j):
        return mu + alpha ** j.astype(mu.dtype) * shift

    # Backtracking line search (Algorithm 1): try j = 0..K and stop at the first candidate
    # whose true UCB is strictly above q_ub(mu). The loop runs zero times for SAC (delta 0)
    # and OAC (no line search); under vmap it runs until every state is done.
    def searching(carry):
        j, accepted = carry
        return line_search & optimistic & ~accepted & (j <= max_backtracks)

    def try_candidate(carry):
        j, _ = carry
        c = candidate(j)
        # A candidate equal to mu (a zero gradient, or a shift below float32's resolution at mu)
        # cannot improve strictly: refused outright, not by comparing two evaluations of q_ub(mu),
        # which may differ in the last bit (value_and_grad's primal is compiled apart).
        accepted = (q_ub(c) > q_mu) & jnp.any(c != mu)
        return jnp.where(accepted, j, j + 1), accepted

    j, _ = jax.lax.while_loop(searching, try_candidate, (jnp.int32(0), jnp.bool_(False)))

    fell_back = line_search & (j > max_backtracks)
    mean = jnp.where(optimistic & ~fell_back, candidate(jnp.minimum(j, max_backtracks)), mu)
    j = jnp.where(optimistic, j, 0)
    q_mean = q_ub(mean)
    return Exploration(mean=mean, j=j, q_mu=q_mu, q_mean=q_mean, predicted=jnp.dot(grad, mean - mu))


def exploration_mean(q_ub, mu, std, *, delta, alpha, max_backtracks, line_search):
    """One state. q_ub: pre-tanh action [A] -> scalar. Returns (mu_E [A], j int32).

    j is the accepted backtracking index in 0..K, or K+1 when it fell back to mu.
    delta == 0 gives mu_E == mu and j == 0 (SAC). line_search=False gives OAC (j == 0).
    Works under jax.jit and jax.vmap, with delta/alpha/max_backtracks as traced values and
    line_search either a Python bool or a traced bool.
    """
    result = explore(
        q_ub, mu, std, delta=delta, alpha=alpha, max_backtracks=max_backtracks, line_search=line_search
    )
    return result.mean, result.j
