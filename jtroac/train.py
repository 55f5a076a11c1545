"""The training program: make_train(config) -> Trainer(init, run_epoch), and the CLI's main.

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

import contextlib
import dataclasses
import inspect
import io
import logging
import os
import signal
import sys
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import NamedSharding, PartitionSpec

from jtroac import buffer as replay
from jtroac import learner as learner_lib
from jtroac import metrics
from jtroac import normalizer
from jtroac.config import Config, HParams
from jtroac.envs import AutoReset, EnvState, make_env, step_keeping_types, strip_weak_types
from jtroac.exploration import Exploration, explore
from jtroac.networks import confidence_bound
from jtroac.rundir import checkpoint_dir, epoch_rows


@struct.dataclass
class AgentState:
    learner: learner_lib.Learner
    buffer: replay.Buffer
    env: EnvState  # [num_envs]
    obs_stats: normalizer.Stats  # running observation statistics (used with normalize_observations)
    previous_action: jax.Array  # [num_envs, A]: the last action, for the discontinuity cost
    has_previous: jax.Array  # [num_envs]: the last action belongs to this episode and was explored
    key: jax.Array
    acc: metrics.Accumulator


class Trainer(NamedTuple):
    config: Config
    env: AutoReset
    nets: learner_lib.Networks
    init: Callable  # (key, hparams) -> AgentState, for one agent
    agent_step: Callable  # (state, hparams, t) -> (AgentState, done [num_envs]): one vector step, resets left out
    run_epoch: Callable  # (states [agents], hparams [agents], t0) -> (states, summaries)
    train_steps: Callable  # run_epoch's first part: (states, hparams, t0) -> states
    finish_epoch: Callable  # its second part, the evaluation: states -> (states, summaries)
    evaluate: Callable  # (actor_params, obs_stats, key) -> returns [eval_episodes], for one agent


def reset_finished(env: AutoReset, env_states: EnvState, done: jax.Array) -> EnvState:
    """Fresh starts where episodes ended ([agents, num_envs]), computed only on the vector steps
    where one did. Called outside every vmap, so the cond stays a branch: inside a vmap it would
    become a select, and the reset (an MJX forward pass) would run at every step: a quarter of a
    batch-1 hopper step's throughput on a CPU (docs/benchmarks.md)."""
    return jax.lax.cond(
        done.any(), lambda s: jax.vmap(jax.vmap(env.reset_where))(s, done), lambda s: s, env_states
    )


# The named scopes of a vector step (agent_step's parts, and the resets): a profile attributes
# each GPU kernel to the scope its HLO instruction came from (experiments/bench.py, op_phases).
# The learner's scope holds its replay sampling too ("replay" is the adding). Code added to a
# step outside them (the key splits, the warm-up checks) shows there as "other".
PHASES = ("physics", "reset", "policy", "search", "replay", "metrics", "learner")


def make_train(config: Config, env=None) -> Trainer:
    """Builds the pure functions of one run. `env` overrides the raw environment (tests)."""
    raw_env = env if env is not None else make_env(config.env, config.physics)
    env = AutoReset(raw_env, config.episode_length)
    nets = learner_lib.make_networks(config.hidden, env.action_size)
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
            key=k_agent,
            acc=metrics.init(env.action_size, config.k_max),
        )

    def observe(stats, obs):
        return normalizer.normalize(stats, obs) if config.normalize_observations else obs

    def exploration_means(learner, hp, obs, mu, std) -> Exploration:
        def one_state(o, m, s):
            def q_ub(pre_tanh_action):  # current critics, pre-tanh action (official OAC code)
                q = nets.critic.apply(learner.critic_params, o, jnp.tanh(pre_tanh_action))
                return confidence_bound(q, hp.beta_ub)

            return explore(
                q_ub, m, s, delta=hp.delta, alpha=hp.alpha, max_backtracks=hp.max_backtracks, line_search=hp.line_search
            )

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
            search = jax.lax.cond(
                exploring,
                lambda: exploration_means(state.learner, hp, obs, mu, std),
                lambda: Exploration(mean=mu, j=jnp.zeros((num_envs,), jnp.int32), q_mu=zeros, q_mean=zeros),
            )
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
                lambda a: metrics.add_exploration(a, action, state.previous_action, state.has_previous, search, hp),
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
            key=key,
            acc=acc,
        ), step.done

    def evaluate(actor_params, obs_stats, key) -> jax.Array:
        """Deterministic tanh(mu) returns of `eval_episodes` episodes run as one batch."""
        n = config.eval_episodes
        inner = strip_weak_types(jax.vmap(raw_env.reset)(jax.random.split(key, n)))
        carry = (inner, jnp.zeros((n,), jnp.float32), jnp.ones((n,), jnp.bool_), jnp.int32(0))

        def running(carry):
            _, _, alive, t = carry
            return alive.any() & (t < config.episode_length)

        def step(carry):
            inner, returns, alive, t = carry
            mu, _ = nets.actor.apply(actor_params, observe(obs_stats, inner.obs))
            inner = jax.vmap(lambda s, a: step_keeping_types(raw_env, s, a))(inner, jnp.tanh(mu))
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
        eval_returns = jax.vmap(evaluate)(states.learner.actor_params, states.obs_stats, keys[:, 1])
        summaries = jax.vmap(metrics.summarize)(states.acc)
        summaries["eval_return"] = eval_returns.mean(-1)
        summaries["eval_return_std"] = eval_returns.std(-1)
        summaries[FINITE_STATE] = jax.vmap(finite_state)(states)
        fresh = jax.vmap(lambda _: metrics.init(env.action_size, config.k_max))(states.key)
        return states.replace(key=keys[:, 0], acc=fresh), summaries

    def run_epoch(states: AgentState, hparams: HParams, t0):
        """One epoch of all agents: training steps, then evaluation and summaries."""
        return finish_epoch(train_steps(states, hparams, t0))

    return Trainer(config, env, nets, init, agent_step, run_epoch, train_steps, finish_epoch, evaluate)


# Per-epoch timing columns of metrics.csv: the only ones that differ between identical runs.
TIMING = ("epoch_seconds", "train_seconds", "eval_seconds", "compile_seconds", "env_steps_per_s")


def learning_metrics(run_dir: str):
    """A run's metrics.csv without the TIMING columns: what two runs of one config share."""
    import pandas as pd  # for readers of finished runs only: training itself does not need it

    return pd.read_csv(os.path.join(run_dir, "metrics.csv")).drop(columns=list(TIMING))


class Diverged(RuntimeError):
    """An agent's losses or returns stopped being finite."""


class ResumeError(RuntimeError):
    """A run directory that cannot be resumed as asked."""


_silenced_paths: set[str] = set()  # the damaged checkpoints whose abandoned reads stay quiet


def silence_abandoned_reads(path: str):
    """After a damaged checkpoint's first failed read, orbax stops awaiting the others, and Python
    and asyncio print a traceback for each as they collect it ("Exception ignored in", "... exception
    was never retrieved"), after the one-line refusal. Those of orbax's coroutines and tasks, or of
    reads of `path` or of any damaged checkpoint silenced before, stay silent for good; every other
    one still prints. The hook and the filter are installed once per process, so a process that
    meets many damaged checkpoints (the tests, a notebook) does not stack them."""
    if not _silenced_paths:
        shown = sys.unraisablehook

        def hook(unraisable):
            code = unraisable.object.cr_code if inspect.iscoroutine(unraisable.object) else None
            if code is None or "orbax" not in code.co_filename:
                shown(unraisable)

        sys.unraisablehook = hook

        def abandoned(record) -> bool:
            message = record.getMessage()
            return "exception was never retrieved" in message and (
                "orbax" in message or any(silenced in message for silenced in _silenced_paths))

        logging.getLogger("asyncio").addFilter(lambda record: not abandoned(record))
    _silenced_paths.add(path)


def writes_run_files() -> bool:
    """Whether this process writes the run directory's files: the first of several hosts, or the only one."""
    return jax.process_index() == 0


def what_failed(error: BaseException, limit: int = 160) -> str:
    """An error's type and the first line of its message, cut to `limit` characters: enough to tell
    a damaged file from, say, a device out of memory, in a one-line message."""
    lines = str(error).strip().splitlines()
    text = f"{type(error).__name__}: {lines[0]}" if lines else type(error).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


@contextlib.contextmanager
def unreadable_checkpoint_refused(run_dir: str, step: int, option: str = "--resume", then: str = "resume from"):
    """A damaged checkpoint (a file lost or cut short) as a ResumeError that names it, not orbax's
    traceback; the run directory is named as `option` gave it, and deleting the checkpoint lets
    the user `then` the one before it. What the restore writes to stderr is held back and shown
    only if it succeeds: once a read fails, tensorstore's threads finish the others into a closed
    event loop and print a traceback for each ("Event loop is closed"), before and after the
    failure reaches here."""
    held, shown = io.StringIO(), sys.stderr
    sys.stderr = held
    try:
        yield
    except Exception as error:  # tensorstore raises a bare Exception for a data file cut short
        path = os.path.join(checkpoint_dir(run_dir), str(step))
        silence_abandoned_reads(path)
        time.sleep(1.0)  # the abandoned reads, of local files, end within moments
        sys.stderr = shown
        raise ResumeError(f"{option} {run_dir}: the checkpoint {path} cannot be read ({what_failed(error)}); "
                          f"if it is damaged, delete it to {then} the one before it") from None
    finally:
        if sys.stderr is held:
            sys.stderr = shown
            shown.write(held.getvalue())


# Figures that must stay finite; train_return is NaN by design when no episode ended, and the
# learner's figures are NaN in an epoch with no gradient step (all warm-up).
MUST_BE_FINITE = ("eval_return",)
LEARNER_MUST_BE_FINITE = ("critic_loss", "actor_loss", "temperature")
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


def stack_agents(agents) -> tuple[jax.Array, HParams]:
    """Per-agent PRNG keys (from each agent's own seed) and hyperparameters, stacked on axis 0."""
    keys = jnp.stack([jax.random.PRNGKey(a.seed) for a in agents])
    hparams = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[a.hparams.as_arrays() for a in agents])
    return keys, hparams


def check_finite(agents, epoch: int, summaries: dict, state_finite):
    """Raises Diverged naming the first agent whose figures or state (`finite_state`) are not finite."""
    learned = np.asarray(summaries["gradient_steps"]) > 0
    ended = np.asarray(summaries["train_episodes"]) > 0
    # counted from 1 like the progress line and "after epoch N"; metrics.csv counts from 0
    when = f"in epoch {epoch + 1} (metrics.csv epoch {epoch})"
    for field in MUST_BE_FINITE + LEARNER_MUST_BE_FINITE + ("train_return",):
        bad = ~np.isfinite(np.asarray(summaries[field]))
        if field in LEARNER_MUST_BE_FINITE:
            bad &= learned
        if field == "train_return":
            bad &= ended
        for i in np.flatnonzero(bad):
            raise Diverged(f"agent {agents[i].name} produced a non-finite {field} {when}")
    for i in np.flatnonzero(~np.asarray(state_finite)):
        raise Diverged(f"agent {agents[i].name}'s state (network weights, replay buffer or environments) "
                       f"holds a non-finite value {when}")


class Prepared(NamedTuple):
    """All agents' initial state and the two compiled programs of an epoch (see prepare)."""

    states: AgentState  # [agents, ...], sharded over the devices
    hparams: HParams  # [agents], sharded likewise
    train_steps: Callable  # (states, hparams, first_vector_step) -> states; donates states
    finish_epoch: Callable | None  # states -> (states, summaries); donates states. None: not asked for
    compile_seconds: float
    num_devices: int


def prepare(config: Config, agents, env=None, evaluation: bool = True, compiler_options: dict | None = None) -> Prepared:
    """Initialises every agent and compiles training and evaluation apart, so that their times
    are reported apart (Brax's training/sps excludes evaluation too); one host sync between them
    per epoch. The programs depend only on the states' shapes and shardings, so a checkpoint can
    replace `states` afterwards. evaluation=False skips compiling finish_epoch (for timing the
    training steps alone). compiler_options: XLA debug options for these two programs only
    (jax's `compile(compiler_options=...)`), so that a benchmark can compare XLA settings in one
    process; XLA_FLAGS would set them for every program, Brax's too."""
    from jtroac.sharding import agent_sharding, put

    # Only agents with the line search use K; SAC's and OAC's j is always 0.
    largest_k = max((int(a.hparams.max_backtracks) for a in agents if bool(a.hparams.line_search)), default=0)
    if largest_k > config.k_max:
        raise ValueError(f"an agent's K ({largest_k}) exceeds config.k_max ({config.k_max}): the j histogram needs k_max >= K")
    trainer = make_train(config, env)
    keys, hparams = stack_agents(agents)
    sharding = agent_sharding(len(agents))
    keys, hparams = put(keys, sharding), put(hparams, sharding)
    states = jax.jit(jax.vmap(trainer.init), out_shardings=sharding)(keys, hparams)
    start = time.perf_counter()
    # Pinned shardings: the epoch's outputs come back sharded as its inputs, so the compiled
    # program takes them again (XLA would otherwise be free to choose other layouts).
    replicated = NamedSharding(sharding.mesh, PartitionSpec())
    steps_fn = jax.jit(
        trainer.train_steps,
        donate_argnums=0,
        in_shardings=(sharding, sharding, replicated),
        out_shardings=sharding,
    ).lower(states, hparams, jnp.int32(0)).compile(compiler_options=compiler_options)
    finish_fn = None
    if evaluation:
        finish_fn = jax.jit(
            trainer.finish_epoch, donate_argnums=0, in_shardings=(sharding,), out_shardings=(sharding, sharding)
        ).lower(states).compile(compiler_options=compiler_options)
    return Prepared(states, hparams, steps_fn, finish_fn, time.perf_counter() - start, len(sharding.mesh.devices))


def train(
    config: Config,
    agents,
    *,
    run_dir: str | None = None,
    log=print,
    env=None,
    checkpoint_every: int = 0,
    checkpoint_buffer: bool = True,
    resume: bool = False,
    extra: dict | None = None,
    time_limit_s: float | None = None,
    compiler_options: dict | None = None,
) -> list[dict]:
    """Trains all agents in one compiled program, epoch by epoch; returns the metric rows.

    With a run directory, writes it (see rundir.py) and saves the whole state every
    `checkpoint_every` epochs and at the end; `resume` continues from its latest checkpoint.
    With `time_limit_s`, stops after the first epoch that ends past it, with a checkpoint. A
    time-limited or resumed run checkpoints its end even with `checkpoint_every` 0.
    `compiler_options`: see prepare.
    """
    started = time.perf_counter()
    from jtroac import checkpoint
    from jtroac.rundir import RunWriter
    from jtroac.sharding import gather

    mngr = checkpoint.manager(run_dir) if run_dir and (checkpoint_every or resume or time_limit_s) else None
    start_epoch = 0
    if resume:  # checked before the minute of compilation
        start_epoch = checkpoint.latest(mngr)
        if start_epoch is None:
            raise ResumeError(f"--resume {run_dir}: no complete checkpoint in {checkpoint_dir(run_dir)}")
        with unreadable_checkpoint_refused(run_dir, start_epoch):
            meta = checkpoint.restore_meta(mngr, start_epoch)
        if not meta["with_buffer"]:
            raise ResumeError(
                f"--resume {run_dir}: its checkpoints were saved with --no-checkpoint-buffer, so the replay "
                "buffers are gone and the run cannot continue exactly; evaluate it with python -m jtroac.evaluate"
            )
        if start_epoch >= config.num_epochs:  # nothing to train: say so rather than compile and exit
            log(f"{run_dir} is already complete: all {config.num_epochs} epochs are done "
                "(a larger --steps lengthens it)")
            return []
    prepared = prepare(config, agents, env, compiler_options=compiler_options)
    states, hparams = prepared.states, prepared.hparams
    # states is now the only reference to the initial state: the first epoch donates it, and a
    # resume below frees it before reading (two full states with their replay buffers may not fit).
    prepared = prepared._replace(states=None)
    if resume:
        difference = checkpoint.layout_difference(meta, states)
        if difference is not None:
            raise ResumeError(f"--resume {run_dir}: the checkpoint after epoch {start_epoch} holds another "
                              f"state than this version of jtroac trains ({difference}); continue it with the "
                              "version that wrote it")
        like, states = checkpoint.abstract(states), None
        with unreadable_checkpoint_refused(run_dir, start_epoch):
            states = checkpoint.restore_state(mngr, start_epoch, like)
        log(f"resumed from the checkpoint after epoch {start_epoch}")
    # Several hosts share one run directory: the first alone writes its files (orbax's checkpoints
    # take every process, each saving its own shards).
    writes_files = run_dir and writes_run_files()
    writer = RunWriter(run_dir, config, agents, extra, resume_epoch=start_epoch if resume else None) if writes_files else None
    steps_fn, finish_fn, compile_s = prepared.train_steps, prepared.finish_epoch, prepared.compile_seconds
    log(f"compiled {len(agents)} agent(s) on {prepared.num_devices} device(s) in {compile_s:.1f} s")
    rows = []
    num_epochs = config.num_epochs
    for epoch in range(start_epoch, num_epochs):
        start = time.perf_counter()
        states = jax.block_until_ready(steps_fn(states, hparams, jnp.int32(epoch * config.steps_per_epoch)))
        train_s = time.perf_counter() - start
        states, summaries = finish_fn(states)
        summaries = gather(summaries)
        state_finite = summaries.pop(FINITE_STATE)
        seconds = time.perf_counter() - start
        env_steps = (epoch + 1) * config.steps_per_epoch * config.num_envs
        timing = {  # the columns of TIMING
            "epoch_seconds": seconds,
            "train_seconds": train_s,
            "eval_seconds": seconds - train_s,
            "compile_seconds": compile_s,
            "env_steps_per_s": len(agents) * config.epoch_steps / seconds,
        }
        new_rows = epoch_rows(agents, epoch, env_steps, timing, summaries)
        if writer is not None:
            writer.write_epoch(new_rows, summaries)
        rows.extend(new_rows)
        log(progress_line(epoch, num_epochs, env_steps, agents, summaries, timing))
        try:
            check_finite(agents, epoch, summaries, state_finite)
        except Diverged as error:
            raise Diverged(f"{error}; stopping: {what_is_kept(mngr)}") from None
        done = epoch + 1
        out_of_time = time_limit_s is not None and time.perf_counter() - started > time_limit_s and done < num_epochs
        # Every run that keeps checkpoints (a manager: checkpoint_every, resume or a time limit) saves its
        # end, even with checkpoint_every 0: else its latest checkpoint would lag its metrics, and a
        # resume would train the last epochs again.
        scheduled = done == num_epochs or (checkpoint_every and done % checkpoint_every == 0)
        if mngr is not None and (scheduled or out_of_time):
            checkpoint.save(mngr, done, states, checkpoint_buffer)
        if out_of_time:
            log(f"stopping after epoch {done} at the time limit; {how_to_continue(run_dir)}")
            break
    return rows


def how_to_continue(run_dir: str) -> str:
    """The command that resumes a run stopped early, for the messages that say so."""
    return f"continue with python -m jtroac.train --resume {run_dir}"


def what_is_kept(mngr, run_dir: str | None = None) -> str:
    """What a run that stops early (a non-finite value, an interrupt) leaves to go on from, for its
    message; with `run_dir`, the command that resumes it where it can be resumed. Whether that
    checkpoint holds the replay buffers is its own record: a resumed run may save without them,
    yet stop before its first save."""
    from jtroac import checkpoint

    kept = checkpoint.latest(mngr) if mngr else None
    if not kept:
        return "no checkpoint was saved"
    where = f"the last good checkpoint (after epoch {kept}) is kept"
    if not checkpoint.restore_meta(mngr, kept)["with_buffer"]:  # a policy to evaluate, not a run to resume
        return where + " (without replay buffers: evaluate it with python -m jtroac.evaluate; it cannot be resumed)"
    return where + (f": {how_to_continue(run_dir)}" if run_dir else "")


def mean_of_finite(values) -> float:
    """The mean of the finite values (NaN when none is, with no warning): NaN marks an agent with no
    episode in the epoch, or one that diverged, which the line after it names."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("nan")


def progress_line(epoch, num_epochs, env_steps, agents, summaries, timing) -> str:
    """One console line per epoch: the mean returns over the seeds of each algorithm and grid
    point (`Agent.group`, e.g. `oac-delta5`), in the agents' order."""
    parts = [f"epoch {epoch + 1}/{num_epochs}", f"steps {env_steps}"]
    group = [a.group for a in agents]
    eval_return, train_return = np.asarray(summaries["eval_return"]), np.asarray(summaries["train_return"])
    for name in dict.fromkeys(group):
        idx = [i for i, g in enumerate(group) if g == name]
        ev, tr = mean_of_finite(eval_return[idx]), mean_of_finite(train_return[idx])
        parts.append(f"{name} eval {ev:.1f} train {tr:.1f}")
    parts.append(f"{timing['env_steps_per_s']:.0f} env steps/s")
    return " | ".join(parts)


@contextlib.contextmanager
def termination_as_interrupt():
    """SIGTERM (a job scheduler, `kill`) raises KeyboardInterrupt as Ctrl-C does, so that both end
    the run with one line that says what is kept, not silently or with a traceback. Yields the
    signals received."""
    received = []

    def interrupt(signum, frame):
        received.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield received
    finally:
        signal.signal(signal.SIGTERM, previous)


def what_an_interrupt_kept(run_dir: str) -> str:
    """The message of a run stopped by Ctrl-C or SIGTERM: its last complete checkpoint (a save cut
    short is left as orbax's temporary directory, which a resume ignores) and how to go on."""
    from jtroac import checkpoint, cli

    if not cli.has_checkpoints(run_dir):
        return "no checkpoint was saved"
    mngr = checkpoint.manager(run_dir, read_only=True)
    try:
        return what_is_kept(mngr, run_dir)
    finally:
        mngr.close()


def main(argv=None) -> int:
    from jtroac import cli
    from jtroac.sharding import ShardingError, agent_sharding

    try:
        args = cli.parse(argv)
        config = cli.config(args)
        agents = cli.agents(args)
        out = args.resume or args.out or os.path.join(
            "runs", f"{args.env}-{args.algo.replace(',', '+')}-{time.strftime('%Y%m%d-%H%M%S')}"
        )
        if args.resume:
            cli.check_resumable(args.resume, config, agents)
            cli.check_has_checkpoint(args.resume)
        else:
            cli.check_fresh(out)
        cli.check_out_for_hosts(args)
        cli.initialize_distributed()
        agent_sharding(len(agents))
    except (cli.UsageError, ShardingError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"{len(agents)} agent(s) on {args.env}, {args.steps} steps each, writing {out}", flush=True)
    try:
        with termination_as_interrupt() as received:
            rows = train(
                config,
                agents,
                run_dir=out,
                log=lambda line: print(line, flush=True),
                checkpoint_every=args.checkpoint_every,
                checkpoint_buffer=args.checkpoint_buffer,
                resume=bool(args.resume),
                extra={"args": dataclasses.asdict(args)},
                time_limit_s=cli.time_limit_s(args.time_limit),
            )
    except KeyboardInterrupt:
        how = "stopped by SIGTERM" if received else "interrupted (Ctrl-C)"
        print(f"error: {how}; {what_an_interrupt_kept(out)}", file=sys.stderr)
        return 143 if received else 130
    except ResumeError as error:  # a run directory that cannot continue: refused like a bad option
        print(f"error: {error}", file=sys.stderr)
        return 2
    except Diverged as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    # Stopped at its time limit before its last epoch: 3, as reproduce.py, so a script can go on.
    return 3 if rows and rows[-1]["epoch"] + 1 < config.num_epochs else 0


if __name__ == "__main__":
    try:
        code = main()
    except KeyboardInterrupt:  # in the imports or checks, before training began: nothing to keep
        print("error: interrupted (Ctrl-C) before training began", file=sys.stderr)
        code = 130
    if code in (130, 143):
        # An interrupt can leave orbax's asyncio tasks half done, and the interpreter's shutdown
        # would print their tracebacks under the one-line message. Every file is written by now.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    raise SystemExit(code)
