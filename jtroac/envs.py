"""Environments: Brax's MJX locomotion tasks, Gymnasium's on MJX (jtroac.gymnasium_envs), the DeepMind
Control Suite's of MuJoCo Playground (jtroac.dmc_envs), a pure-JAX pendulum, and our own auto-reset.

Brax's AutoResetWrapper restores one cached start state (google/brax#167, #275), overwrites
the final observation with the first one, and sets `done` at a time limit too. Ours draws a
fresh random start each episode, keeps the pre-reset observation as `next_obs`, and
separates termination (not bootstrapped) from truncation at the time limit (bootstrapped).
"""

from __future__ import annotations

import sys
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from jtroac import warp_physics
from jtroac.brax_base import Env, State
from jtroac.config import DMC_PREFIX, GYMNASIUM_ENVS, check, env_error, physics_error, physics_impl_error


class Pendulum(Env):
    """Swing-up with Gym Pendulum-v1's dynamics and reward; actions in [-1, 1] scale to +-2 N m."""

    max_speed, max_torque, dt, g, m, l = 8.0, 2.0, 0.05, 10.0, 1.0, 1.0

    def reset(self, rng: jax.Array) -> State:
        k1, k2 = jax.random.split(rng)
        theta = jax.random.uniform(k1, (), minval=-jnp.pi, maxval=jnp.pi)
        theta_dot = jax.random.uniform(k2, (), minval=-1.0, maxval=1.0)
        q = jnp.stack([theta, theta_dot])
        return State(pipeline_state=q, obs=self._obs(q), reward=jnp.float32(0.0), done=jnp.float32(0.0))

    def step(self, state: State, action: jax.Array) -> State:
        theta, theta_dot = state.pipeline_state
        u = jnp.clip(action[0], -1.0, 1.0) * self.max_torque
        angle = (theta + jnp.pi) % (2 * jnp.pi) - jnp.pi
        cost = angle**2 + 0.1 * theta_dot**2 + 0.001 * u**2
        theta_dot = theta_dot + (3 * self.g / (2 * self.l) * jnp.sin(theta) + 3.0 / (self.m * self.l**2) * u) * self.dt
        theta_dot = jnp.clip(theta_dot, -self.max_speed, self.max_speed)
        q = jnp.stack([theta + theta_dot * self.dt, theta_dot])
        return state.replace(pipeline_state=q, obs=self._obs(q), reward=-cost, done=jnp.float32(0.0))

    @staticmethod
    def _obs(q):
        return jnp.stack([jnp.cos(q[0]), jnp.sin(q[0]), q[1]])

    @property
    def observation_size(self) -> int:
        return 3

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"


def make_env(name: str, physics: str = "brax", impl: str = "jax", worlds: int = 1) -> Env:
    """The raw (unwrapped) environment; MJX envs use backend='mjx', their physics stepped by MJX's
    `impl`ementation. Under warp, `worlds` is the most worlds (envs of all agents) one call steps."""
    error = env_error(name) or physics_error(name, physics) or physics_impl_error(name, impl)
    check(error is None, error)
    warp_physics.check_runs(impl)
    if name == "pendulum":
        return Pendulum()
    if name.startswith(DMC_PREFIX):
        from jtroac.dmc_envs import PlaygroundTask  # deferred: Playground is an optional dependency

        return PlaygroundTask(name)
    if name in GYMNASIUM_ENVS:
        from jtroac.gymnasium_envs import GymnasiumTask

        env = GymnasiumTask(name)
    else:
        from brax import envs as brax_envs  # deferred: importing MJX is slow and pendulum needs none

        env = brax_envs.get_environment(name, backend="mjx")
    if physics == "fast":
        import mujoco

        # The settings Brax itself uses for ant under MJX (brax/envs/ant.py).
        env.sys = env.sys.tree_replace(
            {
                "opt.solver": mujoco.mjtSolver.mjSOL_NEWTON,
                "opt.disableflags": env.sys.opt.disableflags | mujoco.mjtDisableBit.mjDSBL_EULERDAMP,
                "opt.iterations": 1,
                "opt.ls_iterations": 4,
            }
        )
    if impl == "warp":
        return env.put_on_warp(worlds) if name in GYMNASIUM_ENVS else warp_physics.put_brax_env(env, worlds)
    return env


def strip_weak_types(tree):
    """Concrete dtypes, so a scan carry built from `reset` matches what `step` returns."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def step_keeping_types(env: Env, state: State, action: jax.Array) -> State:
    """env.step with every leaf cast back to the input's dtype (Brax's steps return weak types)."""
    return jax.tree_util.tree_map(lambda old, new: jnp.asarray(new, jnp.result_type(old)), state, env.step(state, action))


@struct.dataclass
class EnvState:
    inner: State
    steps: jax.Array  # steps taken in the current episode
    episode_return: jax.Array  # undiscounted return so far in the current episode
    key: jax.Array  # for the next episode's random start


class Step(NamedTuple):
    """One transition as the learner and the metrics see it."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array  # the pre-reset observation, also at a time limit
    terminated: jax.Array  # true termination: the critic target does not bootstrap
    done: jax.Array  # the episode ended (terminated or truncated): the env was reset
    episode_return: jax.Array  # the ended episode's return where done, else 0


class AutoReset:
    """Episodes of at most `episode_length` steps, each from a fresh random start."""

    def __init__(self, env: Env, episode_length: int):
        self.env = env
        self.episode_length = episode_length
        self.action_size = env.action_size
        # eval_shape: Brax's observation_size runs reset eagerly (20-50 s for MJX on a CPU).
        self.observation_size = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs.shape[-1]

    def reset(self, key) -> EnvState:
        key, start = jax.random.split(key)
        inner = strip_weak_types(self.env.reset(start))
        return EnvState(inner=inner, steps=jnp.int32(0), episode_return=jnp.float32(0.0), key=key)

    def step(self, state: EnvState, action: jax.Array) -> tuple[EnvState, Step]:
        """One env: the step, then a fresh random start where the episode ended."""
        stepped, transition = self.step_without_reset(state, action)
        return self.reset_where(stepped, transition.done), transition

    def step_without_reset(self, state: EnvState, action: jax.Array) -> tuple[EnvState, Step]:
        """The step alone; the caller resets where `done` (the trainer does it for all envs at
        once, and only on steps where some episode ended: see jtroac.program.reset_finished)."""
        inner = step_keeping_types(self.env, state.inner, action)
        steps = state.steps + 1
        episode_return = state.episode_return + inner.reward
        terminated = inner.done > 0
        done = terminated | (steps >= self.episode_length)
        stepped = EnvState(inner=inner, steps=steps, episode_return=episode_return, key=state.key)
        transition = Step(
            obs=state.inner.obs,
            action=action,
            reward=inner.reward.astype(jnp.float32),
            next_obs=inner.obs,
            terminated=terminated,
            done=done,
            episode_return=jnp.where(done, episode_return, 0.0),
        )
        return stepped, transition

    def reset_where(self, state: EnvState, done: jax.Array) -> EnvState:
        """A fresh start (from the state's own key, which then advances) where done, else state.
        Under vmap both are computed and a select keeps one. (Before 2026-12-14 the key advanced
        at every step, so runs of earlier commits start their episodes from other states.)"""
        return select(done, self.reset(state.key), state)


def select(done: jax.Array, fresh, state):
    """`fresh` where done, else `state`, leaf by leaf; MJX data by its own `where`, which keeps the
    fields MuJoCo Warp shares among all worlds (its contact buffer) from `state`: selected per world,
    they would gain a world axis that MJX's warp calls do not take."""
    mjx = sys.modules.get("mujoco.mjx")  # imported by every MJX task; pendulum needs none

    def is_data(x) -> bool:
        return mjx is not None and isinstance(x, mjx.Data)

    def pick(r, x):
        return x.where(done, r) if is_data(x) else jnp.where(done, r, x)

    return jax.tree_util.tree_map(pick, fresh, state, is_leaf=is_data)
