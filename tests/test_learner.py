"""SAC's learner as the OAC code has it: critic target, confidence bound, tanh-Gaussian, one update."""

from __future__ import annotations

import functools
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jtroac import learner as L
from jtroac import networks
from jtroac.hparams import HParams

OBS, ACT, HIDDEN, B = 3, 2, (16, 16), 8


@pytest.fixture(scope="module")
def nets():
    return L.make_networks(HIDDEN, ACT)


# Jitted: eager op-by-op dispatch (flax init, apply) costs seconds on a 2-core CPU.
init = jax.jit(L.init, static_argnums=(1, 3, 4))
_critic_target = jax.jit(L.critic_target, static_argnums=0)


def critic_target(*args):
    """The shared target, which every critic of the ensemble takes: [B, N] of N equal columns."""
    targets = _critic_target(*args)
    np.testing.assert_array_equal(np.asarray(targets), np.asarray(targets[:, :1]).repeat(targets.shape[1], 1))
    return targets[:, 0]
update = jax.jit(L.update, static_argnums=0)


@jax.jit
def _perturb(params, key):
    leaves, treedef = jax.tree_util.tree_flatten(params)
    keys = jax.random.split(key, len(leaves))
    noisy = [x + 0.3 * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys)]
    return jax.tree_util.tree_unflatten(treedef, noisy)


@pytest.fixture(scope="module")
def state(nets):
    """A learner whose target critics differ from its critics (so the test sees which is used)."""
    learner = init(jax.random.PRNGKey(0), nets, HParams().as_arrays(), OBS, ACT)
    return learner.replace(target_critic_params=_perturb(learner.critic_params, jax.random.PRNGKey(1)))


@functools.partial(jax.jit, static_argnums=0)
def _next_parts(nets, actor_params, critic_params, next_obs, key):
    """The sampled next action (same key as the target uses), its log-prob, and Q of the given critics."""
    mu, std = nets.actor.apply(actor_params, next_obs)
    next_action, log_prob = networks.tanh_gaussian_sample(key, mu, std)
    return log_prob, nets.critic.apply(critic_params, next_obs, next_action)


@functools.partial(jax.jit, static_argnums=1)
def _batch(key, terminated):
    k = jax.random.split(key, 5)
    term = jax.random.bernoulli(k[4], 0.5, (B,)) if terminated is None else jnp.full((B,), terminated)
    return L.Batch(
        obs=jax.random.normal(k[0], (B, OBS)),
        action=jax.random.uniform(k[1], (B, ACT), minval=-1.0, maxval=1.0),
        reward=jax.random.normal(k[2], (B,)),
        next_obs=jax.random.normal(k[3], (B, OBS)),
        terminated=term,
    )


def make_batch(key, terminated=None):
    return _batch(key, terminated)


def hand_target(nets, learner, batch, key, beta_lb, gamma, reward_scale, temperature, params=None):
    """The critic target recomputed from its parts, with the same key for the next action."""
    params = learner.target_critic_params if params is None else params
    log_prob, q = _next_parts(nets, learner.actor_params, params, batch.next_obs, key)
    q = np.asarray(q, np.float64)  # [B, 2]
    q1, q2 = q[:, 0], q[:, 1]
    q_lb = (q1 + q2) / 2 + beta_lb * np.abs(q1 - q2) / 2
    not_terminal = 1.0 - np.asarray(batch.terminated, np.float64)
    reward = np.asarray(batch.reward, np.float64)
    return reward_scale * reward + gamma * not_terminal * (q_lb - temperature * np.asarray(log_prob, np.float64)), q


# --- confidence bound ------------------------------------------------------------------


def test_confidence_bound_beta_minus_one_is_the_min():
    q = jnp.array([[1.0, 3.0], [-2.0, -5.0], [0.5, 0.5]])
    np.testing.assert_allclose(np.asarray(networks.confidence_bound(q, -1.0)), [1.0, -5.0, 0.5], rtol=1e-6)


def test_confidence_bound_beta_one_is_the_max_and_zero_the_mean():
    q = jnp.array([[1.0, 3.0], [-2.0, -5.0]])
    np.testing.assert_allclose(np.asarray(networks.confidence_bound(q, 1.0)), [3.0, -2.0], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(networks.confidence_bound(q, 0.0)), [2.0, -3.5], rtol=1e-6)


def test_confidence_bound_is_mean_plus_beta_half_spread():
    q = jnp.array([[1.0, 3.0], [-2.0, -5.0]])
    # beta 4.66 (beta_UB): mean + 4.66 * |Q1 - Q2| / 2
    np.testing.assert_allclose(
        np.asarray(networks.confidence_bound(q, 4.66)), [2.0 + 4.66 * 1.0, -3.5 + 4.66 * 1.5], rtol=1e-6
    )


# --- critic target ---------------------------------------------------------------------


@pytest.mark.parametrize("beta_lb", [-1.0, 0.5])
def test_critic_target_by_hand(nets, state, beta_lb):
    hp = HParams(beta_lb=beta_lb, gamma=0.9, reward_scale=2.0).as_arrays()
    batch = make_batch(jax.random.PRNGKey(2))
    key = jax.random.PRNGKey(3)
    target = critic_target(nets, state, batch, key, hp, jnp.float32(0.3))
    expected, q = hand_target(nets, state, batch, key, beta_lb, 0.9, 2.0, 0.3)
    assert np.all(np.abs(q[:, 0] - q[:, 1]) > 1e-3)  # the two target critics disagree: beta_lb matters
    chex.assert_shape(target, (B,))
    np.testing.assert_allclose(np.asarray(target), expected, rtol=1e-5, atol=1e-5)


def test_critic_target_beta_minus_one_uses_min_of_target_critics(nets, state):
    hp = HParams(beta_lb=-1.0, gamma=0.99).as_arrays()
    batch = make_batch(jax.random.PRNGKey(4), terminated=False)
    key = jax.random.PRNGKey(5)
    target = critic_target(nets, state, batch, key, hp, jnp.float32(1.0))
    log_prob, q = _next_parts(nets, state.actor_params, state.target_critic_params, batch.next_obs, key)
    expected = batch.reward + 0.99 * (jnp.minimum(q[:, 0], q[:, 1]) - log_prob)
    chex.assert_trees_all_close(target, expected, rtol=1e-5, atol=1e-5)


def test_critic_target_uses_target_not_current_critics(nets, state):
    hp = HParams(beta_lb=-1.0).as_arrays()
    batch = make_batch(jax.random.PRNGKey(6), terminated=False)
    key = jax.random.PRNGKey(7)
    target = np.asarray(critic_target(nets, state, batch, key, hp, jnp.float32(0.5)))
    with_current, _ = hand_target(nets, state, batch, key, -1.0, 0.99, 1.0, 0.5, params=state.critic_params)
    assert np.max(np.abs(target - with_current)) > 1e-2


def test_termination_masks_the_bootstrap(nets, state):
    hp = HParams(gamma=0.99, reward_scale=3.0).as_arrays()
    batch = make_batch(jax.random.PRNGKey(8), terminated=True)
    target = critic_target(nets, state, batch, jax.random.PRNGKey(9), hp, jnp.float32(0.7))
    np.testing.assert_array_equal(np.asarray(target), np.asarray(jnp.float32(3.0) * batch.reward))


def test_termination_is_per_transition(nets, state):
    hp = HParams().as_arrays()
    batch = make_batch(jax.random.PRNGKey(10))
    terminated = np.asarray(batch.terminated)
    assert terminated.any() and (~terminated).any()
    key = jax.random.PRNGKey(11)
    target = np.asarray(critic_target(nets, state, batch, key, hp, jnp.float32(1.0)))
    np.testing.assert_array_equal(target[terminated], np.asarray(batch.reward)[terminated])
    expected, _ = hand_target(nets, state, batch, key, -1.0, 0.99, 1.0, 1.0)
    np.testing.assert_allclose(target[~terminated], expected[~terminated], rtol=1e-5, atol=1e-5)
    assert np.all(np.abs(target[~terminated] - np.asarray(batch.reward)[~terminated]) > 1e-3)


# --- tanh-Gaussian ---------------------------------------------------------------------


def _norm_cdf(z):
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


def test_tanh_gaussian_log_prob_matches_change_of_variables():
    mu = jnp.array([[0.3, -1.0, 0.0], [1.5, 0.2, -0.4]])
    std = jnp.array([[0.5, 1.2, 0.1], [0.8, 0.3, 2.0]])
    action, log_prob = networks.tanh_gaussian_sample(jax.random.PRNGKey(12), mu, std)
    chex.assert_shape(action, (2, 3))
    chex.assert_shape(log_prob, (2,))
    a = np.asarray(action, np.float64)
    assert np.all(np.abs(a) < 1.0)
    u = np.arctanh(a)  # the pre-tanh sample
    m, s = np.asarray(mu, np.float64), np.asarray(std, np.float64)
    gaussian = -0.5 * ((u - m) / s) ** 2 - np.log(s) - 0.5 * np.log(2 * np.pi)
    expected = np.sum(gaussian - np.log(1.0 - np.tanh(u) ** 2), axis=-1)
    np.testing.assert_allclose(np.asarray(log_prob), expected, rtol=1e-4, atol=1e-4)


def test_tanh_gaussian_density_matches_finite_difference_of_the_cdf():
    # 1-D: P(tanh U <= y) = Phi((atanh y - mu) / std); its derivative at the sample is exp(log_prob).
    mu, std = 0.4, 0.7
    action, log_prob = networks.tanh_gaussian_sample(jax.random.PRNGKey(13), jnp.array([mu]), jnp.array([std]))
    y, h = float(action[0]), 1e-5
    cdf = lambda y: _norm_cdf((math.atanh(y) - mu) / std)
    density = (cdf(y + h) - cdf(y - h)) / (2 * h)
    np.testing.assert_allclose(math.exp(float(log_prob)), density, rtol=1e-3)


def test_tanh_gaussian_log_prob_is_finite_where_tanh_saturates():
    # u ~ 10: 1 - tanh(u)**2 is lost to float32 rounding (0, or a few ulps where XLA's CPU
    # optimisations are lowered, as in tests/conftest.py); the stable form keeps
    # log|det| = 2 (log 2 - u - softplus(-2u)).
    mu, std, key = 10.0, 1e-3, jax.random.PRNGKey(14)
    action, log_prob = networks.tanh_gaussian_sample(key, jnp.array([mu]), jnp.array([std]))
    assert float(action[0]) >= 1.0 - 3e-7  # within a few ulps of the limit
    # the exact value in float64, from the same normal draw the sample makes
    eps = float(jax.random.normal(key, (1,), jnp.float32)[0])
    u = mu + std * eps
    log_det = 2 * (math.log(2) - u - math.log1p(math.exp(-2 * u)))
    expected = -0.5 * eps**2 - math.log(std) - 0.5 * math.log(2 * math.pi) - log_det
    assert np.isfinite(float(log_prob))
    np.testing.assert_allclose(float(log_prob), expected, atol=1e-3)


def test_tanh_gaussian_sample_is_reparameterised():
    # d tanh(mu + std eps) / d mu = 1 - tanh(u)**2 > 0 through the sample.
    grad = jax.jit(jax.grad(lambda m: networks.tanh_gaussian_sample(jax.random.PRNGKey(15), m, jnp.ones(2))[0].sum()))(
        jnp.zeros(2)
    )
    assert np.all(np.asarray(grad) > 0.0)


# --- one update ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def updated(nets):
    hp = HParams(tau=0.1).as_arrays()
    learner = init(jax.random.PRNGKey(16), nets, hp, OBS, ACT)
    batch = make_batch(jax.random.PRNGKey(17))
    new, losses = update(nets, learner, batch, jax.random.PRNGKey(18), hp)
    return hp, learner, new, losses


def test_update_gives_finite_params_and_losses(updated):
    _, _, new, losses = updated
    chex.assert_tree_all_finite(new)
    chex.assert_tree_all_finite(losses)


def test_update_changes_actor_critics_and_temperature(updated):
    _, old, new, _ = updated
    for name in ("actor_params", "critic_params"):
        diffs = jax.tree_util.tree_map(lambda a, b: np.max(np.abs(np.asarray(a) - np.asarray(b))),
                                       getattr(old, name), getattr(new, name))
        assert all(d > 0 for d in jax.tree_util.tree_leaves(diffs)), name
    assert float(new.log_temperature) != float(old.log_temperature)


def test_update_moves_target_critics_by_exactly_tau(updated):
    hp, old, new, _ = updated
    tau = float(hp.tau)
    assert tau == np.float32(0.1)
    expected = jax.tree_util.tree_map(
        lambda c, t: tau * np.asarray(c, np.float64) + (1.0 - tau) * np.asarray(t, np.float64),
        new.critic_params, old.target_critic_params,
    )
    chex.assert_trees_all_close(new.target_critic_params, expected, rtol=1e-6, atol=1e-7)
    # not a copy of the new critics
    moved = jax.tree_util.tree_map(lambda c, t: np.max(np.abs(np.asarray(c) - np.asarray(t))),
                                   new.critic_params, new.target_critic_params)
    assert max(jax.tree_util.tree_leaves(moved)) > 0


def test_update_reports_the_temperature_it_used_the_one_after_its_own_step(updated):
    _, old, new, losses = updated
    assert float(old.log_temperature) == 0.0  # initial temperature 1 (log 0), as the official code
    # The official code steps the temperature first and uses its new value in the same step.
    np.testing.assert_allclose(float(losses.temperature), float(jnp.exp(new.log_temperature)), rtol=1e-6)
    assert float(losses.temperature) != 1.0


def adam_first_step(params, grads, lr):
    """Adam's first step from zero moments: params - lr g / (|g| + 1e-8), leaf by leaf."""
    return jax.tree_util.tree_map(lambda p, g: np.asarray(p, np.float64) - lr * g / (np.abs(g) + 1e-8), params, grads)


@functools.partial(jax.jit, static_argnums=0)
def _actor_loss_by_hand(nets, actor_params, critic_params, obs, key, temperature, beta_lb):
    """mean(temperature log pi(a|s) - Q_LB(s, a)), a ~ pi(s) with the key the update gives the actor."""
    log_prob, q = _next_parts(nets, actor_params, critic_params, obs, key)
    return jnp.mean(temperature * log_prob - networks.confidence_bound(q, beta_lb)), log_prob


@functools.partial(jax.jit, static_argnums=0)
def _critic_loss_by_hand(nets, critic_params, obs, action, target):
    q = nets.critic.apply(critic_params, obs, action)
    return jnp.mean((q[:, 0] - target) ** 2) + jnp.mean((q[:, 1] - target) ** 2)


def test_one_update_by_hand_temperature_first_then_actor_and_critics(nets, state):
    # The state's target critics differ from its critics, beta_LB is neither -1 nor beta_UB and
    # the temperature is not 1: a loss on the wrong critics, bound or temperature shows.
    hp = HParams(beta_lb=0.5, gamma=0.9).as_arrays()
    lr = float(hp.lr_actor)
    assert lr == float(hp.lr_critic) == float(hp.lr_temperature)
    learner = state.replace(log_temperature=jnp.float32(-0.5))
    batch, key = make_batch(jax.random.PRNGKey(22)), jax.random.PRNGKey(23)
    new, losses = update(nets, learner, batch, key, hp)
    k_target, k_actor = jax.random.split(key)

    # the temperature: -mean(log_temperature (log pi + target entropy -|A|)), one Adam step
    log_prob, _ = _next_parts(nets, learner.actor_params, learner.critic_params, batch.obs, k_actor)
    gap = np.asarray(log_prob, np.float64) - ACT
    np.testing.assert_allclose(float(losses.temperature_loss), 0.5 * gap.mean(), rtol=1e-5)
    np.testing.assert_allclose(float(new.log_temperature), adam_first_step(-0.5, -gap.mean(), lr), rtol=1e-6)
    temperature = float(np.exp(float(new.log_temperature)))
    np.testing.assert_allclose(float(losses.temperature), temperature, rtol=1e-6)
    np.testing.assert_allclose(float(losses.entropy), -np.asarray(log_prob, np.float64).mean(), rtol=1e-5)

    # the actor: its loss with the new temperature and the current critics, and one Adam step on its gradient
    (actor_loss, _), actor_grads = jax.value_and_grad(_actor_loss_by_hand, argnums=1, has_aux=True)(
        nets, learner.actor_params, learner.critic_params, batch.obs, k_actor, temperature, 0.5)
    np.testing.assert_allclose(float(losses.actor), float(actor_loss), rtol=1e-5)
    chex.assert_trees_all_close(new.actor_params, adam_first_step(learner.actor_params, actor_grads, lr),
                                rtol=1e-5, atol=lr * 1e-3)

    # the critics: both MSEs to the target (target critics, new temperature), one Adam step each
    target, _ = hand_target(nets, learner, batch, k_target, 0.5, 0.9, 1.0, temperature)
    critic_loss, critic_grads = jax.value_and_grad(_critic_loss_by_hand, argnums=1)(
        nets, learner.critic_params, batch.obs, batch.action, jnp.asarray(target, jnp.float32))
    np.testing.assert_allclose(float(losses.critic), float(critic_loss), rtol=1e-5)
    chex.assert_trees_all_close(new.critic_params, adam_first_step(learner.critic_params, critic_grads, lr),
                                rtol=1e-5, atol=lr * 1e-3)


def test_temperature_rises_when_entropy_is_below_target(nets):
    # Temperature loss -log_temp * (log_prob + target_entropy): a near-deterministic actor (small std)
    # has log_prob >> |A|, so the gradient step increases log_temperature.
    hp = HParams().as_arrays()
    learner = init(jax.random.PRNGKey(19), nets, hp, OBS, ACT)

    def log_std_bias_minus_5(path, x):  # the output layer's bias: [mu (ACT), log_std (ACT)]
        is_out_bias = [getattr(k, "key", None) for k in path][-2:] == ["Dense_2", "bias"]
        return x.at[ACT:].set(-5.0) if is_out_bias else x

    learner = learner.replace(actor_params=jax.tree_util.tree_map_with_path(log_std_bias_minus_5, learner.actor_params))
    new, losses = update(nets, learner, make_batch(jax.random.PRNGKey(20)), jax.random.PRNGKey(21), hp)
    assert float(losses.entropy) < -ACT
    assert float(new.log_temperature) > 0.0


def test_the_actor_clamps_its_log_std_to_the_official_range():
    # Weights scaled up until the raw log-std head reaches far past both bounds, on some inputs
    # each way: the std is then exp(-20) or exp(2) exactly, as rlkit's clamp makes it.
    actor = networks.Actor(HIDDEN, ACT)
    params = actor.init(jax.random.PRNGKey(0), jnp.zeros((OBS,)))
    loud = jax.tree_util.tree_map(lambda p: 40.0 * p, params)
    obs = jax.random.normal(jax.random.PRNGKey(1), (256, OBS))
    _, std = jax.jit(actor.apply)(loud, obs)
    log_std = np.log(np.asarray(std, np.float64))
    assert log_std.min() == pytest.approx(networks.LOG_STD_MIN) and log_std.max() == pytest.approx(networks.LOG_STD_MAX)
    assert networks.LOG_STD_MIN == -20.0 and networks.LOG_STD_MAX == 2.0


# --- critic ensembles: shared and independent targets ---------------------------------------


def test_two_critics_keep_the_papers_rule_bit_for_bit_and_beta_minus_one_is_the_min():
    q = jax.random.normal(jax.random.PRNGKey(11), (1000, 2)) * 10.0
    for beta in (-1.0, 4.66):
        paper = jnp.mean(q, axis=-1) + beta * jnp.abs(q[:, 0] - q[:, 1]) / 2.0
        np.testing.assert_array_equal(np.asarray(networks.confidence_bound(q, beta)), np.asarray(paper))
    np.testing.assert_allclose(np.asarray(networks.confidence_bound(q, -1.0)), np.asarray(q.min(-1)), rtol=1e-6, atol=1e-6)
    q = jnp.array([[1.0, 3.0], [-2.0, -6.0]])  # by hand: the bound is exactly the min
    np.testing.assert_array_equal(np.asarray(networks.confidence_bound(q, -1.0)), [1.0, -6.0])


def test_a_larger_ensemble_takes_its_mean_plus_beta_std():
    q = jnp.array([[1.0, 2.0, 6.0], [0.0, 0.0, 3.0]])
    std = np.sqrt([(4 + 1 + 9) / 3, (1 + 1 + 4) / 3])  # the members' own std (ddof 0), by hand
    np.testing.assert_allclose(np.asarray(networks.ensemble_spread(q)), std, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(networks.confidence_bound(q, -1.0)), [3.0 - std[0], 1.0 - std[1]], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(networks.confidence_bound(q, 2.0)), [3.0 + 2 * std[0], 1.0 + 2 * std[1]],
                               rtol=1e-6)


@pytest.fixture(scope="module")
def three(nets):
    """Networks with a three-critic ensemble, and a learner whose target critics differ from its critics."""
    nets3 = L.make_networks(HIDDEN, ACT, critics=3)
    learner = init(jax.random.PRNGKey(0), nets3, HParams().as_arrays(), OBS, ACT)
    return nets3, learner.replace(target_critic_params=_perturb(learner.critic_params, jax.random.PRNGKey(1)))


@pytest.mark.parametrize("independent", [False, True])
def test_each_critic_bootstraps_from_the_shared_bound_or_its_own_target(three, independent):
    nets3, learner = three
    hp = HParams(beta_lb=-0.5, gamma=0.9, reward_scale=2.0, independent_targets=independent).as_arrays()
    batch = make_batch(jax.random.PRNGKey(12))
    key = jax.random.PRNGKey(13)
    target = np.asarray(_critic_target(nets3, learner, batch, key, hp, jnp.float32(0.3)))
    log_prob, q = _next_parts(nets3, learner.actor_params, learner.target_critic_params, batch.next_obs, key)
    q, log_prob = np.asarray(q, np.float64), np.asarray(log_prob, np.float64)  # [B, 3]
    assert target.shape == (B, 3) and np.all(q.std(-1) > 1e-3)  # the members disagree
    # each member's own target (MSG), or the ensemble's mean - 0.5 std for all of them
    next_q = q if independent else (q.mean(-1) - 0.5 * q.std(-1))[:, None]
    not_terminal = 1.0 - np.asarray(batch.terminated, np.float64)[:, None]
    expected = 2.0 * np.asarray(batch.reward, np.float64)[:, None] + 0.9 * not_terminal * (next_q - 0.3 * log_prob[:, None])
    np.testing.assert_allclose(target, np.broadcast_to(expected, (B, 3)), rtol=1e-5, atol=1e-5)


def test_independent_targets_train_each_critic_on_its_own_target(three):
    nets3, learner = three
    hp = HParams(independent_targets=True).as_arrays()
    batch, key = make_batch(jax.random.PRNGKey(14)), jax.random.PRNGKey(15)
    _, step_losses = update(nets3, learner, batch, key, hp)
    # the update's critic loss: its target recomputed with the key the update gives it
    k_target, _ = jax.random.split(key)
    temperature = float(step_losses.temperature)
    target = np.asarray(_critic_target(nets3, learner, batch, k_target, hp, jnp.float32(temperature)), np.float64)
    q = np.asarray(nets3.critic.apply(learner.critic_params, batch.obs, batch.action), np.float64)
    assert float(step_losses.critic) == pytest.approx(np.sum(np.mean((q - target) ** 2, axis=0)), rel=1e-4)
    spread = q.std(-1)
    td = np.abs(target.mean(-1) - q.mean(-1))
    assert float(step_losses.critic_spread) == pytest.approx(spread.mean(), rel=1e-4)
    assert float(step_losses.td_calibration) == pytest.approx(np.corrcoef(spread, td)[0, 1], abs=1e-4)


def test_batch_correlation_by_hand():
    from jtroac.losses import batch_correlation

    x = jnp.array([1.0, 2.0, 3.0])
    assert float(batch_correlation(x, 2 * x)) == pytest.approx(1.0)
    assert float(batch_correlation(x, jnp.array([3.0, 2.0, 1.0]))) == pytest.approx(-1.0)
    assert float(batch_correlation(x, jnp.array([1.0, 3.0, 2.0]))) == pytest.approx(0.5)
    assert float(batch_correlation(x, jnp.ones(3))) == 0.0  # no spread to correlate: 0, not NaN


# --- the fused update ----------------------------------------------------------------------

update_fused = jax.jit(L.update_fused, static_argnums=0)


@pytest.mark.parametrize("critics, independent", [(2, False), (3, True)])
def test_the_fused_update_is_the_update_to_float_rounding(critics, independent):
    nets_n = L.make_networks(HIDDEN, ACT, critics)
    hp = HParams(independent_targets=independent, beta_lb=-0.5 if independent else -1.0).as_arrays()
    learner = init(jax.random.PRNGKey(0), nets_n, hp, OBS, ACT)
    separate, fused = learner, learner
    for i in range(5):  # a few steps: the states they start from drift apart no faster than rounding
        batch, key = make_batch(jax.random.PRNGKey(20 + i)), jax.random.PRNGKey(40 + i)
        separate, losses_separate = update(nets_n, separate, batch, key, hp)
        fused, losses_fused = update_fused(nets_n, fused, batch, key, hp)
        chex.assert_trees_all_close(losses_fused, losses_separate, rtol=1e-5, atol=1e-5)
    chex.assert_trees_all_close(fused, separate, rtol=1e-5, atol=1e-6)
    assert float(jnp.max(jnp.abs(fused.critic_params["params"]["VmapMLP_0"]["Dense_0"]["kernel"]
                                 - learner.critic_params["params"]["VmapMLP_0"]["Dense_0"]["kernel"]))) > 1e-4  # it learned
