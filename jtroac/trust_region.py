"""OAC's and TROAC's KL bound as a trust region that adapts (`--delta-rule adaptive`).

After each exploration step, the ratio of the UCB's actual to its predicted improvement,

    rho = (Q_UB(mu_E) - Q_UB(mu)) / (g . (mu_E - mu)),

g the UCB's gradient at mu (the linear model that Eq. 3 maximises inside the KL ball), says how
far that model can be trusted. The classical rule of trust-region methods (Nocedal and Wright,
Algorithm 4.1), with the first candidate of the search (the whole step to the ball's edge) in
the place of "the step reached the boundary":

- the search fell back to mu, or rho < rho_low: delta shrinks, delta * delta_shrink;
- rho > rho_high and the first candidate was accepted: delta grows, delta * delta_grow;
- otherwise delta stays; then it is clipped to [delta_min, delta_max].

The factors act on the KL bound itself, as the options name it; the step, sqrt(2 delta) Sigma g /
||g||_Sigma, scales with sqrt(delta), so x2 and x1/4 on delta move its length by sqrt(2) and 1/2.
A state whose predicted improvement is not positive (a zero gradient) and that did not fall back
tells nothing and is left out. An agent explores in num_envs states at once: delta moves by the
geometric mean of the factors of the states that tell something, so that with one env (the
paper's regime) the rule is the textbook one.
"""

from __future__ import annotations

import jax.numpy as jnp

from jtroac.exploration import Exploration


def improvement_ratio(search: Exploration):
    """(rho, informative) per state: informative where the predicted improvement is positive."""
    informative = search.predicted > 0
    rho = (search.q_mean - search.q_mu) / jnp.where(informative, search.predicted, 1.0)
    return jnp.where(informative, rho, 0.0), informative


def log_factors(search: Exploration, hp):
    """(log of each state's factor on delta: log delta_shrink, log delta_grow or 0; whether the
    state tells anything: it fell back, or its improvement was predicted)."""
    rho, informative = improvement_ratio(search)
    fell_back = search.j > hp.max_backtracks
    shrink = fell_back | (informative & (rho < hp.rho_low))
    grow = ~shrink & informative & (search.j == 0) & (rho > hp.rho_high)
    factors = jnp.where(shrink, jnp.log(hp.delta_shrink), jnp.where(grow, jnp.log(hp.delta_grow), 0.0))
    return factors, fell_back | informative


def adapt(delta, search: Exploration, hp):
    """One agent's delta after one exploration step of its states (search fields [num_envs]);
    unchanged unless hp.adaptive_delta, or where no state tells anything."""
    factors, counted = log_factors(search, hp)
    mean = jnp.sum(jnp.where(counted, factors, 0.0)) / jnp.maximum(jnp.sum(counted), 1)
    adapted = jnp.clip(delta * jnp.exp(mean), hp.delta_min, hp.delta_max)
    return jnp.where(hp.adaptive_delta, adapted, delta).astype(jnp.asarray(delta).dtype)
