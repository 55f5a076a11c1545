"""On-device accumulators of the paper's measurements (jtroac.metrics), with hand-built inputs."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jtroac import metrics
from jtroac.hparams import HParams
from jtroac.exploration import Exploration
from jtroac.learner import Losses

K_MAX = 10
add_exploration = jax.jit(metrics.add_exploration)  # eager dispatch of ~40 ops costs seconds on a CPU
histogram_bins = jax.jit(metrics.histogram_bins)
summarize = jax.jit(metrics.summarize)

SAC = HParams.create("sac").as_arrays()
OAC = HParams.create("oac").as_arrays()
TROAC3 = HParams.create("troac", max_backtracks=3).as_arrays()  # K = 3 < k_max = 10


def search(j, q_mu=None, q_mean=None, n_action=2):
    j = jnp.asarray(j, jnp.int32)
    n = j.shape[0]
    q_mu = jnp.zeros((n,)) if q_mu is None else jnp.asarray(q_mu, jnp.float32)
    q_mean = q_mu if q_mean is None else jnp.asarray(q_mean, jnp.float32)
    return Exploration(mean=jnp.zeros((n, n_action)), j=j, q_mu=q_mu, q_mean=q_mean)


def add(acc, hp, action, previous=None, has_previous=None, s=None):
    action = jnp.asarray(action, jnp.float32)
    n, a = action.shape
    previous = jnp.zeros_like(action) if previous is None else jnp.asarray(previous, jnp.float32)
    has_previous = jnp.ones((n,), bool) if has_previous is None else jnp.asarray(has_previous, bool)
    s = search(np.zeros(n), n_action=a) if s is None else s
    return add_exploration(acc, action, previous, has_previous, s, hp, jnp.zeros(action.shape[0]))


# --- histogram bins ------------------------------------------------------------------------


def test_histogram_bins_edges():
    bins = np.asarray(histogram_bins(jnp.array([-1.0, 1.0, 0.0])))
    np.testing.assert_array_equal(bins, [0, 40, 20])


def test_histogram_bins_are_41_equal_bins_on_minus_one_one():
    width = 2.0 / 41
    edges_inside = -1.0 + width * np.arange(41) + width / 2  # bin centres
    np.testing.assert_array_equal(np.asarray(histogram_bins(jnp.asarray(edges_inside, jnp.float32))), np.arange(41))
    just = np.array([-1.0 + width - 1e-4, -1.0 + width + 1e-4, 1.0 - width - 1e-4, 1.0 - width + 1e-4], np.float32)
    np.testing.assert_array_equal(np.asarray(histogram_bins(jnp.asarray(just))), [0, 1, 39, 40])


def test_histogram_bins_clip_outside_the_action_range():
    np.testing.assert_array_equal(np.asarray(histogram_bins(jnp.array([-1.5, 1.5, 0.95]))), [0, 40, 39])


# --- action histogram and boundary -------------------------------------------------------


def test_histogram_counts_n_times_a_per_call():
    rng = np.random.default_rng(0)
    acc = metrics.init(3, K_MAX)
    actions = [rng.uniform(-1, 1, size=(5, 3)).astype(np.float32) for _ in range(2)]
    for action in actions:
        acc = add(acc, SAC, action)
    hist = np.asarray(acc.action_histogram)
    chex.assert_shape(acc.action_histogram, (3, metrics.HISTOGRAM_BINS))
    assert hist.sum() == 2 * 5 * 3
    np.testing.assert_array_equal(hist.sum(axis=1), [10, 10, 10])  # N per dimension per call
    both = np.concatenate(actions)
    for d in range(3):
        expected, _ = np.histogram(both[:, d], bins=41, range=(-1.0, 1.0))
        np.testing.assert_array_equal(hist[d], expected)
    assert int(acc.exploration_steps) == 10


def test_boundary_counts_strictly_above_095_per_dimension():
    action = np.array(
        [[0.96, 0.0], [-0.951, 0.95], [0.95, -0.95], [-1.0, 1.0], [0.5, -0.9501]], np.float32
    )
    acc = add(metrics.init(2, K_MAX), SAC, action)
    np.testing.assert_array_equal(np.asarray(acc.boundary), [3, 2])
    out = summarize(acc)
    np.testing.assert_allclose(np.asarray(out["boundary_fraction_per_dim"]), [3 / 5, 2 / 5], rtol=1e-6)
    np.testing.assert_allclose(float(out["boundary_fraction"]), 5 / 10, rtol=1e-6)


# --- discontinuity (Eq. 5) -----------------------------------------------------------------


def test_discontinuity_is_the_norm_of_consecutive_actions():
    action = np.array([[0.3, 0.4], [1.0, 1.0]], np.float32)
    previous = np.array([[0.0, 0.0], [1.0, 0.0]], np.float32)
    acc = add(metrics.init(2, K_MAX), SAC, action, previous)
    np.testing.assert_allclose(float(acc.discontinuity_sum), 0.5 + 1.0, rtol=1e-6)
    assert int(acc.discontinuity_count) == 2
    np.testing.assert_allclose(float(summarize(acc)["discontinuity_cost"]), 0.75, rtol=1e-6)


def test_discontinuity_not_counted_across_a_reset():
    action = np.array([[0.3, 0.4], [1.0, -1.0], [0.0, 0.0]], np.float32)
    previous = np.array([[0.0, 0.0], [-1.0, 1.0], [0.6, 0.8]], np.float32)
    # env 1 has just been reset: its previous action belongs to the last episode
    acc = add(metrics.init(2, K_MAX), SAC, action, previous, has_previous=[True, False, True])
    np.testing.assert_allclose(float(acc.discontinuity_sum), 0.5 + 1.0, rtol=1e-6)
    assert int(acc.discontinuity_count) == 2
    # the histogram still counts every action
    assert int(np.asarray(acc.action_histogram).sum()) == 6


def test_discontinuity_of_a_first_step_only_is_nan():
    acc = add(metrics.init(1, K_MAX), SAC, [[0.5]], [[0.0]], has_previous=[False])
    assert int(acc.discontinuity_count) == 0
    assert np.isnan(float(summarize(acc)["discontinuity_cost"]))


# --- line-search statistics ------------------------------------------------------------------


def test_j_histogram_and_fallbacks_with_k_below_k_max():
    # K = 3: j = 4 is the fallback (K + 1), sitting at bin 4 of the k_max + 2 = 12 bins.
    acc = add(metrics.init(2, K_MAX), TROAC3, np.zeros((5, 2)), s=search([0, 2, 4, 4, 1]))
    expected = np.zeros(K_MAX + 2, np.int32)
    expected[[0, 1, 2]] = 1
    expected[4] = 2
    np.testing.assert_array_equal(np.asarray(acc.j_histogram), expected)
    assert int(acc.fallbacks) == 2
    np.testing.assert_allclose(float(summarize(acc)["fallback_fraction"]), 2 / 5, rtol=1e-6)


def test_fallback_at_k_max():
    hp = HParams.create("troac", max_backtracks=K_MAX).as_arrays()
    acc = add(metrics.init(1, K_MAX), hp, np.zeros((3, 1)), s=search([K_MAX + 1, K_MAX, 4], n_action=1))
    hist = np.asarray(acc.j_histogram)
    assert hist[K_MAX + 1] == 1 and hist[K_MAX] == 1 and hist[4] == 1
    assert int(acc.fallbacks) == 1  # j = 4 is not a fallback when K = k_max


def test_sac_and_oac_have_no_fallbacks():
    for hp in (SAC, OAC):
        acc = add(metrics.init(2, K_MAX), hp, np.zeros((4, 2)), s=search([0, 0, 0, 0]))
        assert int(acc.fallbacks) == 0
        np.testing.assert_array_equal(np.asarray(acc.j_histogram)[:2], [4, 0])


def test_ucb_gain_is_zero_for_fallbacks():
    # accepted: gains 1.5 and 0.25; the fallback row's fields are made to differ, and must not count
    s = search([0, 4, 2], q_mu=[1.0, 2.0, -1.0], q_mean=[2.5, 7.0, -0.75])
    acc = add(metrics.init(2, K_MAX), TROAC3, np.zeros((3, 2)), s=s)
    np.testing.assert_allclose(float(acc.ucb_gain_sum), 1.75, rtol=1e-6)
    np.testing.assert_allclose(float(summarize(acc)["ucb_gain"]), 1.75 / 3, rtol=1e-6)


def test_ucb_gain_is_zero_for_sac():
    s = search([0, 0], q_mu=[1.0, 2.0], q_mean=[3.0, 5.0])
    acc = add(metrics.init(2, K_MAX), SAC, np.zeros((2, 2)), s=s)
    assert float(acc.ucb_gain_sum) == 0.0


def test_ucb_gain_of_oac_may_be_negative():
    s = search([0, 0], q_mu=[1.0, 2.0], q_mean=[3.0, 0.5])
    acc = add(metrics.init(2, K_MAX), OAC, np.zeros((2, 2)), s=s)
    np.testing.assert_allclose(float(acc.ucb_gain_sum), 2.0 - 1.5, rtol=1e-6)
    assert int(acc.not_improving) == 0  # OAC does not promise improvement


def test_not_improving_counts_accepted_troac_candidates_with_q_mean_at_most_q_mu():
    # rows: accepted & better, accepted & equal, accepted & worse, fallback & worse
    s = search([0, 1, 3, 4], q_mu=[1.0, 1.0, 1.0, 1.0], q_mean=[1.5, 1.0, 0.5, 0.0])
    acc = add(metrics.init(2, K_MAX), TROAC3, np.zeros((4, 2)), s=s)
    assert int(acc.not_improving) == 2
    assert int(summarize(acc)["not_improving"]) == 2


def test_counts_accumulate_over_calls_under_jit():
    acc = metrics.init(2, K_MAX)
    for _ in range(3):
        acc = add(acc, TROAC3, np.full((4, 2), 0.99), s=search([0, 4, 1, 4], q_mu=[0, 0, 0, 0], q_mean=[1, 0, 1, 0]))
    assert int(acc.exploration_steps) == 12
    assert int(acc.fallbacks) == 6
    np.testing.assert_array_equal(np.asarray(acc.boundary), [12, 12])
    np.testing.assert_array_equal(np.asarray(acc.action_histogram)[:, 40], [12, 12])
    np.testing.assert_allclose(float(acc.ucb_gain_sum), 6.0, rtol=1e-6)


def test_vmap_over_agents_uses_each_agents_k():
    hps = jax.tree_util.tree_map(lambda *x: jnp.stack(x), TROAC3, HParams.create("troac", max_backtracks=K_MAX).as_arrays())
    acc = jax.vmap(lambda hp: metrics.init(1, K_MAX))(jnp.arange(2))
    s = search([4, 4, 11], n_action=1)
    step = jax.jit(jax.vmap(metrics.add_exploration, in_axes=(0, None, None, None, None, 0, None)))
    acc = step(acc, jnp.zeros((3, 1)), jnp.zeros((3, 1)), jnp.ones(3, bool), s, hps, jnp.zeros(3))
    np.testing.assert_array_equal(np.asarray(acc.fallbacks), [3, 1])  # K=3: all three; K=10: only j=11


def test_rho_is_binned_on_its_edges_with_one_bin_beyond_each_end():
    rho = jnp.array([-2.0, -1.0, 0.1, 1.0, 1.99, 2.0, 7.0])
    np.testing.assert_array_equal(np.asarray(metrics.rho_bins(rho)), [0, 1, 5, 9, 12, 13, 13])


def test_rho_is_counted_where_an_optimistic_step_was_taken_and_predicted():
    # rho = (q_mean - q_mu) / predicted: 0.5, then a fallback, then no prediction, then 1.5
    s = Exploration(mean=jnp.zeros((4, 1)), j=jnp.array([0, 11, 0, 2], jnp.int32), q_mu=jnp.zeros(4),
                    q_mean=jnp.array([1.0, 0.0, 0.3, 3.0]), predicted=jnp.array([2.0, 0.0, 0.0, 2.0]))
    acc = add_exploration(metrics.init(1, K_MAX), jnp.zeros((4, 1)), jnp.zeros((4, 1)), jnp.zeros(4, bool), s,
                          HParams.create("troac").as_arrays(), jnp.zeros(4))
    expected = np.zeros(metrics.RHO_BINS, int)
    expected[[7, 11]] = 1  # 0.5 in [0.5, 0.75), 1.5 in [1.5, 1.75)
    np.testing.assert_array_equal(np.asarray(acc.rho_histogram), expected)
    sac = add_exploration(metrics.init(1, K_MAX), jnp.zeros((4, 1)), jnp.zeros((4, 1)), jnp.zeros(4, bool), s,
                          HParams.create("sac").as_arrays(), jnp.zeros(4))
    assert int(sac.rho_histogram.sum()) == 0  # SAC takes no optimistic step


# --- episodes and losses -------------------------------------------------------------------


def test_episodes_count_only_done_envs():
    acc = jax.jit(metrics.add_episodes)(metrics.init(1, K_MAX), jnp.array([True, False, True]),
                                        jnp.array([10.0, 99.0, -4.0]))
    assert int(acc.episodes) == 2
    np.testing.assert_allclose(float(summarize(acc)["train_return"]), 3.0, rtol=1e-6)


def test_no_episode_gives_nan_return():
    assert np.isnan(float(summarize(metrics.init(1, K_MAX))["train_return"]))


def test_losses_average_over_gradient_steps():
    losses = Losses(
        critic=jnp.array([1.0, 3.0]),
        actor=jnp.array([-1.0, -2.0]),
        temperature_loss=jnp.array([0.5, 0.5]),
        entropy=jnp.array([2.0, 4.0]),
        temperature=jnp.array([1.0, 0.5]),
        critic_spread=jnp.array([0.2, 0.4]),
        td_calibration=jnp.array([0.1, -0.5]),
    )
    acc = jax.jit(metrics.add_losses)(metrics.init(1, K_MAX), losses)
    out = summarize(acc)
    assert int(out["gradient_steps"]) == 2
    names = ("critic_loss", "actor_loss", "temperature_loss", "entropy", "temperature", "critic_spread", "td_calibration")
    chex.assert_trees_all_close(
        {k: out[k] for k in names},
        {"critic_loss": 2.0, "actor_loss": -1.5, "temperature_loss": 0.5, "entropy": 3.0, "temperature": 0.75,
         "critic_spread": 0.3, "td_calibration": -0.2},
    )


class MetricsVariants(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_one_vector_step_counted_by_hand(self):
        action = jnp.array([[0.3, 0.4], [1.0, 0.96]], jnp.float32)
        previous = jnp.array([[0.0, 0.0], [1.0, 0.0]], jnp.float32)
        has_previous = jnp.array([True, False])
        count = self.variant(lambda acc: add_exploration(acc, action, previous, has_previous,
                                                         search(np.array([0, 4])), TROAC3, jnp.array([0.5, 1.5])))
        acc = count(metrics.init(2, K_MAX))
        chex.assert_trees_all_close(acc.spread_sum, 2.0)  # the ensemble's std at both states, summed
        chex.assert_trees_all_equal(acc.boundary, jnp.array([1, 1], jnp.int32))  # 1.0 and 0.96 > 0.95
        chex.assert_trees_all_close(acc.discontinuity_sum, 0.5)  # the second env's jump starts a new episode
        chex.assert_trees_all_equal((acc.fallbacks, acc.j_histogram[0], acc.j_histogram[4]), (1, 1, 1))
