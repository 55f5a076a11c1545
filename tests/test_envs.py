"""The pure-JAX pendulum and our auto-reset wrapper (jtroac.envs); no MJX here."""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env, State

from jtroac import envs
from jtroac.envs import AutoReset, Pendulum


# --- Pendulum (Gym Pendulum-v1) ----------------------------------------------------------


def pendulum_state(theta, theta_dot):
    q = jnp.array([theta, theta_dot], jnp.float32)
    return State(pipeline_state=q, obs=Pendulum._obs(q), reward=jnp.float32(0.0), done=jnp.float32(0.0))


def gym_step(theta, theta_dot, action):
    """Gym Pendulum-v1's step, written out from gymnasium/envs/classic_control/pendulum.py."""
    g, m, l, dt, max_speed, max_torque = 10.0, 1.0, 1.0, 0.05, 8.0, 2.0
    u = float(np.clip(action * max_torque, -max_torque, max_torque))
    angle = ((theta + math.pi) % (2 * math.pi)) - math.pi
    cost = angle**2 + 0.1 * theta_dot**2 + 0.001 * u**2
    new_theta_dot = theta_dot + (3 * g / (2 * l) * math.sin(theta) + 3.0 / (m * l**2) * u) * dt
    new_theta_dot = float(np.clip(new_theta_dot, -max_speed, max_speed))
    new_theta = theta + new_theta_dot * dt
    return new_theta, new_theta_dot, -cost


_pendulum_step = jax.jit(Pendulum().step)


def test_pendulum_one_step_by_hand():
    # theta 1, theta_dot 0.5, action 0.5 -> u = 1 N m:
    # cost = 1 + 0.1 * 0.25 + 0.001 = 1.026
    # theta_dot' = 0.5 + (15 sin 1 + 3) * 0.05 = 1.2811032...; theta' = 1.0640552...
    state = _pendulum_step(pendulum_state(1.0, 0.5), jnp.array([0.5]))
    theta_dot = 0.5 + (15 * math.sin(1.0) + 3.0) * 0.05
    theta = 1.0 + 0.05 * theta_dot
    np.testing.assert_allclose([theta, theta_dot], [1.0640552, 1.2811032], rtol=1e-7)
    np.testing.assert_allclose(float(state.reward), -1.026, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(state.pipeline_state), [theta, theta_dot], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(state.obs), [math.cos(theta), math.sin(theta), theta_dot], rtol=1e-6)
    assert float(state.done) == 0.0


@pytest.mark.parametrize(
    "theta, theta_dot, action",
    [
        (4.0, -2.0, -0.3),  # angle normalised to 4 - 2 pi in the cost
        (-3.5, 7.9, 1.0),  # speed clipped at +8
        (0.2, -7.5, -1.0),  # speed clipped at -8
        (math.pi, 0.0, 3.0),  # action clipped to 1 (2 N m)
        (-1.0, 0.3, -7.0),  # action clipped to -1
    ],
)
def test_pendulum_step_matches_gym(theta, theta_dot, action):
    state = _pendulum_step(pendulum_state(theta, theta_dot), jnp.array([action]))
    new_theta, new_theta_dot, reward = gym_step(theta, theta_dot, action)
    np.testing.assert_allclose(np.asarray(state.pipeline_state), [new_theta, new_theta_dot], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(state.reward), reward, rtol=1e-5, atol=1e-6)


def test_pendulum_reset_is_gyms_uniform_start():
    states = jax.jit(jax.vmap(Pendulum().reset))(jax.random.split(jax.random.PRNGKey(0), 2000))
    q = np.asarray(states.pipeline_state)
    assert np.all(np.abs(q[:, 0]) <= math.pi) and np.all(np.abs(q[:, 1]) <= 1.0)
    assert q[:, 0].min() < -3.0 and q[:, 0].max() > 3.0  # covers [-pi, pi]
    np.testing.assert_allclose(np.asarray(states.obs), np.stack([np.cos(q[:, 0]), np.sin(q[:, 0]), q[:, 1]], -1),
                               rtol=1e-6, atol=1e-6)
    assert np.all(np.asarray(states.done) == 0.0) and np.all(np.asarray(states.reward) == 0.0)


def test_pendulum_sizes_and_factory():
    env = envs.make_env("pendulum")
    assert isinstance(env, Pendulum)
    assert env.observation_size == 3 and env.action_size == 1
    with pytest.raises(ValueError, match="--env"):
        envs.make_env("cartpole")


# --- a tiny terminating env, brax-style ---------------------------------------------------


class Counter(Env):
    """x starts uniform in [0, 0.5); each step adds action[0] to x and counts t.

    obs = [x, t]; reward = x after the step; done = 1 once x >= threshold (true termination).
    """

    def __init__(self, threshold: float = 3.0):
        self.threshold = threshold

    def reset(self, rng: jax.Array) -> State:
        x = jax.random.uniform(rng, (), minval=0.0, maxval=0.5)
        q = jnp.stack([x, jnp.float32(0.0)])
        return State(pipeline_state=q, obs=q, reward=jnp.float32(0.0), done=jnp.float32(0.0))

    def step(self, state: State, action: jax.Array) -> State:
        x, t = state.pipeline_state
        q = jnp.stack([x + action[0], t + 1.0])
        done = jnp.where(q[0] >= self.threshold, 1.0, 0.0)
        return state.replace(pipeline_state=q, obs=q, reward=q[0], done=done)

    @property
    def observation_size(self) -> int:
        return 2

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"


def rollout(env: AutoReset, actions, key=jax.random.PRNGKey(0)):
    """Runs env over actions [T, 1] from reset(key): (states before each step, transitions)."""

    def body(state, action):
        next_state, step = env.step(state, action)
        return next_state, (state, step)

    state = env.reset(key)
    final, (states, steps) = jax.lax.scan(body, state, actions)
    return final, states, steps


_rollouts = {}


def run(threshold, episode_length, actions, key=jax.random.PRNGKey(0)):
    """Jitted rollout, compiled once per (threshold, episode_length, T)."""
    actions = jnp.asarray(actions, jnp.float32).reshape(-1, 1)
    sig = (threshold, episode_length, actions.shape[0])
    if sig not in _rollouts:
        env = AutoReset(Counter(threshold), episode_length)
        _rollouts[sig] = jax.jit(lambda a, k: rollout(env, a, k))
    return jax.tree_util.tree_map(np.asarray, _rollouts[sig](actions, key))


def test_termination_sets_terminated_and_done():
    # x0 < 0.5, +1 a step: x reaches >= 3 at step 3 (x0 + 3), far before the time limit.
    _, _, steps = run(3.0, 100, np.ones(3))
    np.testing.assert_array_equal(steps.terminated, [False, False, True])
    np.testing.assert_array_equal(steps.done, [False, False, True])


def test_time_limit_sets_done_but_not_terminated():
    _, _, steps = run(3.0, 4, np.zeros(8))  # x never moves: no termination, two 4-step episodes
    np.testing.assert_array_equal(steps.done, [False, False, False, True] * 2)
    np.testing.assert_array_equal(steps.terminated, [False] * 8)
    assert steps.terminated.dtype == np.bool_ and steps.done.dtype == np.bool_


def test_termination_on_the_last_allowed_step_is_termination():
    # Terminates at step 3 == episode_length: not bootstrapped, whatever the time limit says.
    _, _, steps = run(3.0, 3, np.ones(3))
    np.testing.assert_array_equal(steps.terminated, [False, False, True])
    np.testing.assert_array_equal(steps.done, [False, False, True])


def test_next_obs_at_time_limit_is_the_pre_reset_observation():
    _, states, steps = run(3.0, 4, np.full(8, 0.1))
    # step 4 ends the episode: next_obs is [x0 + 0.4, 4], not the new episode's [x0', 0]
    x0 = states.inner.obs[0, 0]
    np.testing.assert_allclose(steps.next_obs[3], [x0 + 0.4, 4.0], rtol=1e-6)
    new_start = states.inner.obs[4]
    assert new_start[1] == 0.0 and not np.allclose(new_start, steps.next_obs[3])
    # the next transition starts from the new episode's first observation
    np.testing.assert_array_equal(steps.obs[4], new_start)


def test_next_obs_at_termination_is_the_terminal_observation():
    _, states, steps = run(3.0, 100, np.ones(4))
    x0 = states.inner.obs[0, 0]
    np.testing.assert_allclose(steps.next_obs[2], [x0 + 3.0, 3.0], rtol=1e-6)
    np.testing.assert_array_equal(steps.obs[3], states.inner.obs[3])
    assert states.inner.obs[3][1] == 0.0  # reset after termination


def test_obs_and_next_obs_chain_within_an_episode():
    _, _, steps = run(3.0, 4, np.full(8, 0.1))
    within = ~steps.done[:-1]
    np.testing.assert_array_equal(steps.next_obs[:-1][within], steps.obs[1:][within])
    np.testing.assert_array_equal(steps.action[:, 0], np.full(8, 0.1, np.float32))


def test_state_restarts_after_done():
    final, states, steps = run(3.0, 4, np.full(9, 0.1))
    np.testing.assert_array_equal(states.steps, [0, 1, 2, 3, 0, 1, 2, 3, 0])
    np.testing.assert_allclose(states.episode_return[[0, 4, 8]], 0.0)
    assert int(final.steps) == 1
    # the inner env restarted too: t (obs[1]) counts from 0 again
    np.testing.assert_array_equal(states.inner.obs[:, 1], [0, 1, 2, 3, 0, 1, 2, 3, 0])


def test_each_episode_starts_from_a_fresh_random_state():
    _, states, steps = run(3.0, 2, np.zeros(20))  # ten 2-step episodes
    starts = states.inner.obs[::2, 0]  # x at the start of each episode
    assert len(set(starts.tolist())) == 10
    assert np.all((starts >= 0.0) & (starts < 0.5))
    # and the first start is reset(key)'s
    first = jax.jit(AutoReset(Counter(), 2).reset)(jax.random.PRNGKey(0))
    np.testing.assert_array_equal(starts[0], np.asarray(first.inner.obs[0]))


def test_different_keys_give_different_starts():
    a = run(3.0, 2, np.zeros(4), jax.random.PRNGKey(1))[1].inner.obs[:, 0]
    b = run(3.0, 2, np.zeros(4), jax.random.PRNGKey(2))[1].inner.obs[:, 0]
    assert not np.array_equal(a, b)


def test_episode_return_at_done_is_the_sum_of_the_episodes_rewards():
    # +0.4 a step, threshold 3, limit 5: episodes end by the time limit (x0 + 2 < 3) ...
    # and with +1 a step by termination at step 3: mix both with a 12-step action sequence.
    actions = np.array([0.4] * 5 + [1.0] * 3 + [0.4] * 4, np.float32)
    _, _, steps = run(3.0, 5, actions)
    np.testing.assert_array_equal(steps.done, [0, 0, 0, 0, 1, 0, 0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(steps.terminated, [0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0])
    ends = np.flatnonzero(steps.done)
    begin = 0
    for end in ends:
        np.testing.assert_allclose(steps.episode_return[end], steps.reward[begin : end + 1].sum(), rtol=1e-6)
        begin = end + 1
    np.testing.assert_array_equal(steps.episode_return[~steps.done], 0.0)


def test_autoreset_under_vmap_ends_episodes_per_env():
    env = AutoReset(Counter(3.0), 5)
    actions = jnp.stack([jnp.full((6, 1), 1.0), jnp.full((6, 1), 0.1)])  # env 0 terminates, env 1 times out
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    _, states, steps = jax.jit(jax.vmap(lambda a, k: rollout(env, a, k)))(actions, keys)
    np.testing.assert_array_equal(np.asarray(steps.terminated[0]), [0, 0, 1, 0, 0, 1])
    np.testing.assert_array_equal(np.asarray(steps.done[1]), [0, 0, 0, 0, 1, 0])
    np.testing.assert_array_equal(np.asarray(steps.terminated[1]), [0] * 6)
    np.testing.assert_array_equal(np.asarray(states.steps[0]), [0, 1, 2, 0, 1, 2])
    np.testing.assert_array_equal(np.asarray(states.steps[1]), [0, 1, 2, 3, 4, 0])


def test_autoreset_keeps_dtypes_across_steps():
    # The scan carry must not change type (weak types would make lax.scan fail or jit recompile).
    env = AutoReset(Pendulum(), 3)
    state = jax.jit(env.reset)(jax.random.PRNGKey(4))
    next_state, step = jax.jit(env.step)(state, jnp.array([0.5], jnp.float32))
    chex.assert_trees_all_equal_dtypes(state, next_state)
    chex.assert_trees_all_equal_shapes(state, next_state)
    assert env.observation_size == 3 and env.action_size == 1
    assert step.reward.dtype == jnp.float32


def test_autoreset_pendulum_truncates_at_the_time_limit_only():
    _, _, steps = jax.jit(lambda k: rollout(AutoReset(Pendulum(), 5), jnp.zeros((12, 1)), k))(jax.random.PRNGKey(5))
    np.testing.assert_array_equal(np.asarray(steps.done), [0, 0, 0, 0, 1] * 2 + [0, 0])
    assert not np.asarray(steps.terminated).any()
