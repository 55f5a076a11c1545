"""The pure training program: make_train(config) -> Program (init, the epoch's parts), and
compile_epoch(config, agents) -> the two jitted programs of an epoch, sharded over the devices. No I/O.

Everything an agent owns (learner, replay buffer, environments, RNG, metric accumulators) is
one pytree. An epoch is one jitted `lax.scan` over vector steps of all agents at once
(`vmap` over the agent axis); control returns to the host only between epochs, to log.

Schedule: Algorithm 1 writes collection and training as two loops and the official OAC code
alternates 1000 env steps with 1000 gradient steps; we interleave one vector step of
`num_envs` env steps with its `num_envs * utd` gradient steps, the same ratio on fresher data.
The global vector-step counter is not part of the vmapped state, so the warm-up gates below
are real `lax.cond`s (not selects that would run both branches) under the agent vmap.
"""

from __future__ import annotations

import functools
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jax.sharding import NamedSharding, PartitionSpec

from jtroac import buffer as replay
from jtroac import learner as learner_lib
from jtroac import metrics
from jtroac import normalizer
from jtroac import trust_region
from jtroac.config import Config
from jtroac.envs import AutoReset, EnvState, make_env, step_keeping_types, strip_weak_types
from jtroac.exploration import Exploration, explore
from jtroac.hparams import HParams
from jtroac.networks import confidence_bound, ensemble_spread
from jtroac.sharding import agent_sharding, put, state_shardings
from jtroac.sweep import check_fits, stack


@struct.dataclass
class AgentState:
    learner: learner_lib.Learner
    buffer: replay.Buffer
    env: EnvState  # [num_envs]
    obs_stats: normalizer.Stats  # running observation statistics (used with normalize_observations)
    previous_action: jax.Array  # [num_envs, A]: the last action, for the discontinuity cost
    has_previous: jax.Array  # [num_envs]: the last action belongs to this episode and was explored
    delta: jax.Array  # the KL bound exploration uses now: hp.delta, or where it adapts, its current value
    key: jax.Array
    acc: metrics.Accumulator


class Program(NamedTuple):
    config: Config
    env: AutoReset
    nets: learner_lib.Networks
    init: Callable  # (key, hparams) -> AgentState, for one agent
    agent_step: Callable  # (state, hparams, t) -> (AgentState, done [num_envs]): one vector step, resets left out
    run_epoch: Callable  # (states [agents], hparams [agents], t0) -> (states, summaries)
    train_steps: Callable  # run_epoch's first part: (states, hparams, t0) -> states
    finish_epoch: Callable  # its second part, the evaluation: states -> (states, summaries)
    evaluate: Callable  # (actor_params, obs_stats, keys), each [agents] -> returns [agents, eval_episodes]


def reset_finished(env: AutoReset, env_states: EnvState, done: jax.Array) -> EnvState:
    """Fresh starts where episodes ended ([agents, num_envs]), computed only on the vector steps
    where one did. Called outside every vmap, so the cond stays a branch: inside a vmap it would
    become a select, and the reset (an MJX forward pass) would run at every step: a quarter of a
    batch-1 hopper step's throughput on a CPU."""
    return jax.lax.cond(
        done.any(), lambda s: jax.vmap(jax.vmap(env.reset_where))(s, done), lambda s: s, env_states
    )


# The named scopes of a vector step (agent_step's parts, and the resets): a profile attributes
# each GPU kernel to the scope its HLO instruction came from (experiments/bench.py reads them).
# The learner's scope holds its replay sampling too ("replay" is the adding). Code added to a
# step outside them (the key splits, the warm-up checks) shows there as "other".
PHASES = ("physics", "reset", "policy", "search", "replay", "metrics", "learner")


def make_train(config: Config, env=None, agents: int = 1) -> Program:
    """Builds the pure functions of one run of `agents` agents. `env` overrides the raw environment
    (tests). MuJoCo Warp's contact buffer is sized for the largest call: every agent's envs, or
    every agent's evaluation episodes."""
    worlds = agents * max(config.num_envs, config.eval_episodes)
    raw_env = env if env is not None else make_env(config.env, config.physics, config.physics_impl, worlds)
    env = AutoReset(raw_env, config.episode_length)
    nets = learner_lib.make_networks(config.hidden, env.action_size, config.critics)
    num_envs, updates = config.num_envs, config.updates_per_step

    def init(key, hp: HParams) -> AgentState:
        k_learner, k_env, k_agent = jax.random.split(key, 3)
        learner = learner_lib.init(k_learner, nets, hp, env.observation_size, env.action_size)
        env_state = jax.vmap(env.reset)(jax.random.split(k_env, num_envs))
        obs = jnp.zeros((env.observation_size,), jnp.float32)
        action = jnp.zeros((env.action_size,), jnp.float32)
        example = learner_lib.Batch(obs, action, jnp.float32(0), obs, jnp.bool_(False))
        return AgentState(
            learner=learner,
            buffer=replay.init(example, config.buffer_size),
            env=env_state,
            obs_stats=normalizer.init(env.observation_size),
            previous_action=jnp.zeros((num_envs, env.action_size), jnp.float32),
            has_previous=jnp.zeros((num_envs,), jnp.bool_),
            delta=jnp.asarray(hp.delta, jnp.float32),
            key=k_agent,
            acc=metrics.init(env.action_size, config.k_max),
        )

    def observe(stats, obs):
        return normalizer.normalize(stats, obs) if config.normalize_observations else obs

    def exploration_means(learner, hp, delta, obs, mu, std) -> tuple[Exploration, jax.Array]:
        """Each state's search, and the critic ensemble's std at the action it explores around."""
        def one_state(o, m, s):
            def q_ub(pre_tanh_action):  # current critics, pre-tanh action (official OAC code)
                q = nets.critic.apply(learner.critic_params, o, jnp.tanh(pre_tanh_action))
                return confidence_bound(q, hp.beta_ub)

            search = explore(
                q_ub, m, s, delta=delta, alpha=hp.alpha, max_backtracks=hp.max_backtracks, line_search=hp.line_search
            )
            return search, ensemble_spread(nets.critic.apply(learner.critic_params, o, jnp.tanh(search.mean)))

        return jax.vmap(one_state)(obs, mu, std)

    def learn(state: AgentState, buffer, hp, key):
        def one_update(learner, k):
            k_sample, k_update = jax.random.split(k)
            batch = replay.sample(buffer, k_sample, config.batch_size)
            batch = batch._replace(obs=observe(state.obs_stats, batch.obs), next_obs=observe(state.obs_stats, batch.next_obs))
            return learner_lib.update(nets, learner, batch, k_update, hp)

        learner, losses = jax.lax.scan(one_update, state.learner, jax.random.split(key, updates))
        return learner, metrics.add_losses(state.acc, losses)

    def agent_step(state: AgentState, hp: HParams, t) -> tuple[AgentState, jax.Array]:
        key, k_noise, k_learn = jax.random.split(state.key, 3)
        raw_obs = state.env.inner.obs
        with jax.named_scope("policy"):
            obs_stats = normalizer.update(state.obs_stats, raw_obs) if config.normalize_observations else state.obs_stats
            state = state.replace(obs_stats=obs_stats)
            obs = observe(obs_stats, raw_obs)
            mu, std = nets.actor.apply(state.learner.actor_params, obs)
        # Warm-up: the first `warmup` transitions come from the unshifted policy pi_T, rounded up
        # to whole vector steps (a per-env mask would split the search's lax.cond for one step).
        exploring = t * num_envs >= config.warmup
        zeros = jnp.zeros((num_envs,), jnp.float32)
        with jax.named_scope("search"):
            search, spread = jax.lax.cond(
                exploring,
                lambda: exploration_means(state.learner, hp, state.delta, obs, mu, std),
                lambda: (Exploration(mean=mu, j=jnp.zeros((num_envs,), jnp.int32), q_mu=zeros, q_mean=zeros,
                                     predicted=zeros), zeros),
            )
            delta = jnp.where(exploring, trust_region.adapt(state.delta, search, hp), state.delta)
        with jax.named_scope("policy"):
            action = jnp.tanh(search.mean + std * jax.random.normal(k_noise, mu.shape))
        with jax.named_scope("physics"):
            env_state, step = jax.vmap(env.step_without_reset)(state.env, action)
        with jax.named_scope("replay"):
            buffer = replay.add(
                state.buffer, learner_lib.Batch(step.obs, step.action, step.reward, step.next_obs, step.terminated)
            )
        with jax.named_scope("metrics"):
            acc = jax.lax.cond(
                exploring,
                lambda a: metrics.add_exploration(a, action, state.previous_action, state.has_previous, search, hp,
                                                  spread),
                lambda a: a,
                state.acc,
            )
            state = state.replace(acc=metrics.add_episodes(acc, step.done, step.episode_return))
        learning = (t + 1) * num_envs >= config.warmup
        with jax.named_scope("learner"):
            learner, acc = jax.lax.cond(
                learning,
                lambda s: learn(s, buffer, hp, k_learn),
                lambda s: (s.learner, s.acc),
                state,
            )
        return state.replace(
            learner=learner,
            buffer=buffer,
            env=env_state,
            previous_action=action,
            has_previous=~step.done & exploring,
            delta=delta,
            key=key,
            acc=acc,
        ), step.done

    def evaluate(actor_params, obs_stats, keys) -> jax.Array:
        """Deterministic tanh(mu) returns [agents, eval_episodes] of the agents' episodes, run as one
        batch. One loop steps all agents, until every episode has ended: a loop per agent under vmap
        would run as long too, and would select its whole carry per agent, MuJoCo Warp's shared
        contact buffer included, which gives that buffer an agent axis that warp does not take."""
        n = config.eval_episodes
        starts = jax.vmap(lambda key: jax.random.split(key, n))(keys)
        inner = strip_weak_types(jax.vmap(jax.vmap(raw_env.reset))(starts))
        carry = (inner, jnp.zeros(starts.shape[:2], jnp.float32), jnp.ones(starts.shape[:2], jnp.bool_), jnp.int32(0))

        def running(carry):
            _, _, alive, t = carry
            return alive.any() & (t < config.episode_length)

        def one_agent(actor_params, obs_stats, inner):
            mu, _ = nets.actor.apply(actor_params, observe(obs_stats, inner.obs))
            return jax.vmap(lambda s, a: step_keeping_types(raw_env, s, a))(inner, jnp.tanh(mu))

        def step(carry):
            inner, returns, alive, t = carry
            inner = jax.vmap(one_agent)(actor_params, obs_stats, inner)
            returns = returns + jnp.where(alive, inner.reward, 0.0)
            return inner, returns, alive & ~(inner.done > 0), t + 1

        return jax.lax.while_loop(running, step, carry)[1]

    def train_steps(states: AgentState, hparams: HParams, t0) -> AgentState:
        """All agents' steps_per_epoch vector steps: acting, storing and learning."""

        def vector_step(states, t):
            states, done = jax.vmap(agent_step, in_axes=(0, 0, None))(states, hparams, t)
            with jax.named_scope("reset"):
                return states.replace(env=reset_finished(env, states.env, done)), None

        return jax.lax.scan(vector_step, states, t0 + jnp.arange(config.steps_per_epoch, dtype=jnp.int32))[0]

    def finish_epoch(states: AgentState):
        """The epoch's evaluation and summaries; fresh accumulators for the next epoch."""
        keys = jax.vmap(jax.random.split)(states.key)
        eval_returns = evaluate(states.learner.actor_params, states.obs_stats, keys[:, 1])
        summaries = jax.vmap(metrics.summarize)(states.acc)
        summaries["eval_return"] = eval_returns.mean(-1)
        summaries["eval_return_std"] = eval_returns.std(-1)
        summaries["delta"] = states.delta  # where it adapts, its value at the epoch's end
        summaries[FINITE_STATE] = jax.vmap(finite_state)(states)
        fresh = jax.vmap(lambda _: metrics.init(env.action_size, config.k_max))(states.key)
        return states.replace(key=keys[:, 0], acc=fresh), summaries

    def run_epoch(states: AgentState, hparams: HParams, t0):
        """One epoch of all agents: training steps, then evaluation and summaries."""
        return finish_epoch(train_steps(states, hparams, t0))

    functions = (init, agent_step, run_epoch, train_steps, finish_epoch, evaluate)
    return Program(config, env, nets, *(at_matmul_precision(config.matmul_precision, f) for f in functions))


def at_matmul_precision(precision: str, function: Callable) -> Callable:
    """`function`, its float32 matmuls at `precision` (--matmul-precision) wherever it is traced:
    jax reads the setting while tracing, so every program built from it keeps it."""

    @functools.wraps(function)
    def traced_at_precision(*args, **kwargs):
        with jax.default_matmul_precision(precision):
            return function(*args, **kwargs)

    return traced_at_precision


# finish_epoch's per-agent flag that the state a checkpoint would save is finite; not a metric.
FINITE_STATE = "finite_state"


def finite_state(state: AgentState) -> jax.Array:
    """Whether every float a checkpoint saves and training reads again is finite: the learner,
    the replay buffer, the observation statistics and the envs' observations and returns. The
    epoch's mean losses cannot show this: they are taken before each update, so the last update
    of an epoch, or the last transitions stored, could go NaN unseen."""
    parts = (state.learner, state.buffer.data, state.obs_stats, state.env.inner.obs, state.env.episode_return)
    leaves = [x for x in jax.tree_util.tree_leaves(parts) if jnp.issubdtype(x.dtype, jnp.inexact)]
    return jnp.stack([jnp.isfinite(x).all() for x in leaves]).all()


class Compiled(NamedTuple):
    """All agents' initial state and the two compiled programs of an epoch (see compile_epoch)."""

    states: AgentState  # [agents, ...], sharded over the devices
    hparams: HParams  # [agents], sharded likewise
    train_steps: Callable  # (states, hparams, first_vector_step) -> states; donates states
    finish_epoch: Callable | None  # states -> (states, summaries); donates states. None: not asked for
    compile_seconds: float
    num_devices: int


def compile_epoch(config: Config, agents, env=None, evaluation: bool = True, compiler_options: dict | None = None) -> Compiled:
    """Initialises every agent and compiles training and evaluation apart, so that their times
    are reported apart (Brax's training/sps excludes evaluation too); one host sync between them
    per epoch. The programs depend only on the states' shapes and shardings, so a checkpoint can
    replace `states` afterwards. evaluation=False skips compiling finish_epoch (for timing the
    training steps alone). compiler_options: XLA debug options for these two programs only
    (jax's `compile(compiler_options=...)`), so that a benchmark can compare XLA settings in one
    process; XLA_FLAGS would set them for every program, Brax's too."""
    check_fits(config, agents)
    trainer = make_train(config, env, len(agents))
    keys, hparams = stack(agents)
    sharding = agent_sharding(len(agents))
    keys, hparams = put(keys, sharding), put(hparams, sharding)
    state_sharding = state_shardings(jax.eval_shape(jax.vmap(trainer.init), keys, hparams), sharding)
    states = jax.jit(jax.vmap(trainer.init), out_shardings=state_sharding)(keys, hparams)
    start = time.perf_counter()
    # Pinned shardings: the epoch's outputs come back sharded as its inputs, so the compiled
    # program takes them again (XLA would otherwise be free to choose other layouts).
    replicated = NamedSharding(sharding.mesh, PartitionSpec())
    steps_fn = jax.jit(
        trainer.train_steps,
        donate_argnums=0,
        in_shardings=(state_sharding, sharding, replicated),
        out_shardings=state_sharding,
    ).lower(states, hparams, jnp.int32(0)).compile(compiler_options=compiler_options)
    finish_fn = None
    if evaluation:
        finish_fn = jax.jit(
            trainer.finish_epoch, donate_argnums=0, in_shardings=(state_sharding,),
            out_shardings=(state_sharding, sharding),
        ).lower(states).compile(compiler_options=compiler_options)
    return Compiled(states, hparams, steps_fn, finish_fn, time.perf_counter() - start, len(sharding.mesh.devices))


