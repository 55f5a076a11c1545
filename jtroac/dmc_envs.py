"""The DeepMind Control Suite tasks of MuJoCo Playground, on MJX's JAX implementation, as jtroac envs.

`--env dmc:CheetahRun` trains on Playground's CheetahRun: its model, reward, observation and
random starts, simulated by MJX's JAX implementation, as jtroac's other tasks are (Playground's
configs default to MuJoCo Warp, through warp-lang). The time limit is the task's own episode length
(1000 steps), kept by jtroac's AutoReset. DMC tasks never terminate, so `done` is always 0:
Playground's own `done` only flags a NaN in the physics state, which the trainer reports as
divergence (jtroac.loop.Diverged) rather than learn from as a termination.

Playground is an optional dependency (`pip install "jtroac[dmc]"`), imported only here, and
only when a dmc: task is made. The tasks offered are jtroac.config.DMC_TASKS;
jtroac.config.DMC_NOT_OFFERED says why the others are not.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp

from jtroac.brax_base import Env, State
from jtroac.config import DMC_PREFIX, ConfigError, env_error


def flat_observation(obs) -> jax.Array:
    """One float32 vector: a dict observation (some Playground tasks give one) as its entries
    raveled in key order, an array as it is."""
    if isinstance(obs, Mapping):
        return jnp.concatenate([jnp.ravel(obs[key]) for key in sorted(obs)]).astype(jnp.float32)
    return jnp.ravel(obs).astype(jnp.float32)


class PlaygroundTask(Env):
    """A Playground DMC task behind Brax's Env interface. The whole Playground state rides in
    `pipeline_state`: its `info` (the task's own RNG and targets) and `metrics` feed the next step."""

    def __init__(self, task: str):
        """`task`: a name of DMC_TASKS, with or without the dmc: prefix."""
        env = task if task.startswith(DMC_PREFIX) else DMC_PREFIX + task
        error = env_error(env)  # an unknown task, or Playground not installed: one line naming the extra
        if error is not None:
            raise ConfigError(error)
        from mujoco_playground import dm_control_suite as suite

        task = env[len(DMC_PREFIX):]
        self.task = task
        self.config = suite.get_default_config(task)
        # impl "jax": Playground's DMC configs ask for MuJoCo Warp; jtroac vmaps and shards MJX's JAX
        # implementation, and needs no warp-lang.
        self.playground_env = suite.load(task, config_overrides={"impl": "jax"})
        impl = self.playground_env.mjx_model.impl.value
        if impl != "jax":  # a later Playground that ignored the override would silently run Warp
            raise RuntimeError(f"Playground loaded {task} with MJX implementation {impl!r}, not 'jax'")
        # Playground's training wrapper repeats actions action_repeat times; every DMC task says 1.
        if self.config.action_repeat != 1:
            raise RuntimeError(f"Playground's {task} asks for action_repeat {self.config.action_repeat}, "
                               "which jtroac does not implement")

    @property
    def episode_length(self) -> int:
        """The task's own time limit (Playground's config)."""
        return int(self.config.episode_length)

    @property
    def sys(self):
        """The MJX model, where Brax envs keep theirs."""
        return self.playground_env.mjx_model

    @property
    def mj_model(self):
        """The C MuJoCo model (jtroac.render draws its frames from it)."""
        return self.playground_env.mj_model

    @property
    def dt(self) -> float:
        """Simulated seconds per env step."""
        return float(self.playground_env.dt)

    @staticmethod
    def mjx_data(pipeline_state):
        """The MJX data of a state's physics, which Brax's tasks keep as the pipeline state itself."""
        return pipeline_state.data

    @property
    def observation_size(self) -> int:
        return jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs.shape[-1]

    @property
    def action_size(self) -> int:
        return self.playground_env.action_size

    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng: jax.Array) -> State:
        return self._as_brax_state(self.playground_env.reset(rng))

    def step(self, state: State, action: jax.Array) -> State:
        inner = state.pipeline_state
        # Playground's reward functions write their terms into the metrics dict they are given:
        # a copy keeps the caller's state as it was.
        inner = inner.replace(metrics=dict(inner.metrics), info=dict(inner.info))
        return self._as_brax_state(self.playground_env.step(inner, action))

    @staticmethod
    def _as_brax_state(inner) -> State:
        return State(pipeline_state=inner, obs=flat_observation(inner.obs),
                     reward=jnp.asarray(inner.reward, jnp.float32), done=jnp.float32(0.0))
