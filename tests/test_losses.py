"""The losses, pure functions checked against values computed by hand, with and without jit."""

import chex
import jax.numpy as jnp
import numpy as np
import pytest

from jtroac import losses


class LossesTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_critic_target_bootstraps_unless_terminated(self):
        target = self.variant(losses.critic_target)(
            reward=jnp.array([1.0, 2.0]), terminated=jnp.array([False, True]), next_q=jnp.array([10.0, 10.0]),
            next_log_prob=jnp.array([-1.0, -1.0]), temperature=0.5, gamma=0.9, reward_scale=2.0)
        # 2 * 1 + 0.9 * (10 - 0.5 * -1) = 11.45; the terminated one keeps its scaled reward only
        chex.assert_trees_all_close(target, jnp.array([11.45, 4.0]), rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_critic_loss_sums_one_mean_squared_error_per_critic(self):
        q = jnp.array([[1.0, 2.0], [3.0, 5.0]])
        target = jnp.array([[2.0], [3.0]])  # one target for both critics
        # critic 1: ((1-2)^2 + 0) / 2 = 0.5; critic 2: (0 + (5-3)^2) / 2 = 2
        chex.assert_trees_all_close(self.variant(losses.critic_loss)(q, target), 2.5, rtol=1e-6)
        # each its own: critic 1 to [1, 3] (0), critic 2 to [2, 4]: (0 + 1) / 2
        own = jnp.array([[1.0, 2.0], [3.0, 4.0]])
        chex.assert_trees_all_close(self.variant(losses.critic_loss)(q, own), 0.5, rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_actor_loss_is_temperature_times_log_prob_minus_q(self):
        loss = self.variant(losses.actor_loss)(jnp.array([-1.0, -3.0]), jnp.array([4.0, 6.0]), 0.5)
        chex.assert_trees_all_close(loss, ((-0.5 - 4.0) + (-1.5 - 6.0)) / 2, rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_temperature_loss_by_hand(self):
        loss = self.variant(losses.temperature_loss)(jnp.float32(0.2), jnp.array([-1.0, 1.0]), -3.0)
        # -mean(0.2 * (log_prob - 3)) = -0.2 * ((-4) + (-2)) / 2 = 0.6
        chex.assert_trees_all_close(loss, 0.6, rtol=1e-6)


def test_the_critic_target_carries_no_gradient_into_the_critic_loss():
    import jax

    q = jnp.array([[1.0, 2.0]])
    grad_target = jax.grad(lambda t: losses.critic_loss(q, t))(jnp.array([0.0]))
    np.testing.assert_array_equal(grad_target, [0.0])


@pytest.mark.parametrize("log_prob, sign", [(-1.0, 1.0), (5.0, -1.0)])
def test_the_temperature_rises_below_the_target_entropy_and_falls_above(log_prob, sign):
    import jax

    # target entropy -2: entropy -log_prob = 1 > -2 lowers it (gradient > 0, a descent step lowers
    # log_temperature); entropy -5 < -2 raises it.
    grad = jax.grad(losses.temperature_loss)(jnp.float32(0.0), jnp.array([log_prob]), -2.0)
    assert np.sign(float(grad)) == sign
