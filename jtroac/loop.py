"""The host loop: epochs of the compiled program, evaluation, checkpoints, divergence, time
limit, and stopping cleanly on Ctrl-C or SIGTERM.

Control returns to the host only between epochs. After each, the loop hands an EpochRecord to
every callback, in the manner of brax's `progress_fn`: the run directory's writer
(jtroac.rundir.RunWriter), the console's progress line (jtroac.progress) and any logger a user
adds are callbacks, not code inside the loop.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jtroac import checkpoint, warp_physics
from jtroac.config import Config, check, is_integer, is_number
from jtroac.program import FINITE_STATE, compile_epoch
from jtroac.progress import ProgressLine
from jtroac.rundir import (RunDirError, RunWriter, cause, check_run_dir, checkpoint_dir, epoch_rows, latest_checkpoint,
                           owned, unreadable_refused)
from jtroac.sharding import gather
from jtroac.sweep import Agent, check_fits


class Diverged(RuntimeError):
    """An agent's losses, returns or state stopped being finite."""


class EpochRecord(NamedTuple):
    """What one epoch measured, for the callbacks."""

    epoch: int  # counted from 0, as metrics.csv
    num_epochs: int
    env_steps: int  # per agent, so far
    agents: list[Agent]
    summaries: dict  # per-agent arrays: jtroac.metrics.summarize's, plus the evaluation returns
    timing: dict  # rundir.TIMING's columns
    rows: list[dict]  # one flat row per agent, as metrics.csv keeps them


# Figures that must stay finite; train_return is NaN by design when no episode ended, and the
# learner's figures are NaN in an epoch with no gradient step (all warm-up).
MUST_BE_FINITE = ("eval_return",)
LEARNER_MUST_BE_FINITE = ("critic_loss", "actor_loss", "temperature")


def check_finite(agents, epoch: int, summaries: dict, state_finite):
    """Raises Diverged naming the first agent whose figures or state are not finite."""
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


def check_options(checkpoint_every: int, time_limit_s: float | None, checkpoint_buffer: bool,
                  continued: str = "with --resume"):
    """The loop's own options. A run stopped by its time limit is continued from its checkpoint,
    which needs the buffers; `continued` says how the caller's runs are continued."""
    check(is_integer(checkpoint_every) and checkpoint_every >= 0,
          f"--checkpoint-every must be an integer >= 0, got {checkpoint_every!r}")
    check(time_limit_s is None or (is_number(time_limit_s) and time_limit_s > 0),
          f"--time-limit must be > 0 seconds, got {time_limit_s!r}")
    check(time_limit_s is None or checkpoint_buffer,
          f"--time-limit stops a run to be continued {continued}, which needs the replay buffers in the "
          "checkpoint: drop --no-checkpoint-buffer")


def how_to_continue(run_dir: str) -> str:
    """The command that resumes a run stopped early, for the messages that say so."""
    return f"continue with python -m jtroac.train --resume {run_dir}"


def what_is_kept(run_dir: str | None, resumable_hint: bool = True) -> str:
    """What a run that stops early (a non-finite value, an interrupt) leaves to go on from, for its
    message, with the command that resumes it where it can be resumed. Whether that checkpoint
    holds the replay buffers is its own record: a resumed run may save without them, yet stop
    before its first save."""
    kept = latest_checkpoint(run_dir) if run_dir else None
    if not kept:
        return "no checkpoint was saved"
    epochs, with_buffer = kept
    where = f"the last good checkpoint (after epoch {epochs}) is kept"
    if not with_buffer:  # a policy to evaluate, not a run to resume
        return where + " (without replay buffers: evaluate it with python -m jtroac.evaluate; it cannot be resumed)"
    return where + (f": {how_to_continue(run_dir)}" if resumable_hint else "")


def _restore(mngr, run_dir: str, step: int, like):
    """The checkpoint after `step` epochs, shaped like `like` (checkpoint.abstract of the initial
    state, which the caller frees first: two full states with their buffers may not fit)."""
    with unreadable_refused(run_dir):
        difference = checkpoint.layout_difference(checkpoint.restore_meta(mngr, step), like)
        if difference is not None:
            raise RunDirError(f"--resume {run_dir}: the checkpoint after epoch {step} holds another state than "
                              f"this version of jtroac trains ({difference}); continue it with the version that "
                              "wrote it")
        return checkpoint.restore_state(mngr, step, like)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped the run: at an epoch's end (after_epoch, with a checkpoint where
    the run keeps them), or at once on a second signal (after_epoch None)."""

    def __init__(self, signum: int, after_epoch: int | None = None):
        super().__init__(signum)
        self.signum, self.after_epoch = signum, after_epoch


class WriteFailed(RuntimeError):
    """A file of the run could not be written (a full disk, permissions): the run stops, keeping
    its last complete checkpoint."""


class StopRequests:
    """SIGINT and SIGTERM, while the loop runs, ask it to stop where nothing is lost: after the
    epoch in progress and its checkpoint. A second one stops at once (the epoch is then trained
    again on resume). Recorded, not raised where they land, so none is swallowed (Python drops
    an exception raised inside a garbage-collection callback). Signals reach the main thread
    only: elsewhere there is nothing to install."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum = None
        self.previous = {}

    def _handle(self, signum, frame):
        if self.signum is not None:
            raise Interrupted(self.signum)
        self.signum = signum
        name = "Ctrl-C" if signum == signal.SIGINT else "SIGTERM"
        os.write(2, f"{name}: stopping after this epoch and its checkpoint (again: at once)\n".encode())

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self.previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
        return self

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def _written(what: str, write):
    """write(), with an OSError (a full disk, permissions) as WriteFailed naming what and why."""
    try:
        return write()
    except OSError as error:
        where = f"{error.filename}: " if error.filename else ""
        raise WriteFailed(f"{what} could not be written ({where}{cause(error)})") from None


def train_agents(
    config: Config,
    agents: Sequence[Agent],
    *,
    run_dir: str | None = None,
    callbacks: Sequence[Callable[[EpochRecord], None]] | None = None,
    log: Callable[[str], None] = print,
    env=None,
    checkpoint_every: int = 0,
    checkpoint_buffer: bool = True,
    resume: bool = False,
    extra: dict | None = None,
    time_limit_s: float | None = None,
    compiler_options: dict | None = None,
) -> list[dict]:
    """Trains all agents in one compiled program, epoch by epoch; returns the metric rows.

    With a run directory, owns it while it runs (rundir.owned), writes it (jtroac.rundir) and
    saves the whole state every `checkpoint_every` epochs and at the end; `resume` continues
    from its latest checkpoint. With `time_limit_s`, stops after the first epoch that ends past
    it, with a checkpoint. A time-limited or resumed run checkpoints its end even with
    `checkpoint_every` 0. `callbacks` receive each epoch's EpochRecord after the run
    directory's files are written; None prints the progress line through `log`; those with a
    `close` method are closed when the run ends, however it ends. Ctrl-C and
    SIGTERM stop it after the epoch in progress, with a checkpoint (StopRequests), raising
    Interrupted. `compiler_options`: see program.compile_epoch.
    """
    callbacks = [ProgressLine(log)] if callbacks is None else list(callbacks)
    with contextlib.ExitStack() as scope:
        for callback in callbacks:  # one that holds files or a display lets go of them however the run ends
            if hasattr(callback, "close"):
                scope.callback(callback.close)
        check_options(checkpoint_every, time_limit_s, checkpoint_buffer)
        check(isinstance(agents, (list, tuple)), f"agents must be a list of Agents (make_agents builds them), "
              f"got {agents!r}")
        agents = list(agents)
        check_fits(config, agents)
        warp_physics.check_runs(config.physics_impl)  # before anything is written
        for callback in callbacks:
            check(callable(callback), f"callbacks must be callables of an EpochRecord, got {callback!r}")
        # Several hosts share one run directory: the first alone owns and writes its files
        # (orbax's checkpoints take every process, each saving its own shards).
        if run_dir is not None and jax.process_index() == 0:
            scope.enter_context(owned(run_dir, "--resume" if resume else "--out"))
        if run_dir is not None:
            check_run_dir(run_dir, config, agents, resume)
        stop = scope.enter_context(StopRequests())
        started = time.perf_counter()
        keeps_checkpoints = run_dir is not None and bool(checkpoint_every or resume or time_limit_s)
        mngr = checkpoint.manager(checkpoint_dir(run_dir)) if keeps_checkpoints else None
        start_epoch = checkpoint.latest(mngr) if resume else None
        if resume and start_epoch is None:
            # It stopped before its first checkpoint was complete: from the start, it trains as it would have.
            log(f"{run_dir} holds no complete checkpoint: training it again from its start")
        if start_epoch is not None:
            if start_epoch >= config.num_epochs:  # nothing to train: say so rather than compile and exit
                log(f"{run_dir} is already complete: all {config.num_epochs} epochs are done "
                    "(a larger --steps lengthens it)")
                return []
        compiled = compile_epoch(config, agents, env, compiler_options=compiler_options)
        states, hparams = compiled.states, compiled.hparams
        # states is now the only reference to the initial state: the first epoch donates it, and a
        # resume frees it before reading.
        compiled = compiled._replace(states=None)
        if start_epoch is not None:
            like, states = checkpoint.abstract(states), None
            states = _restore(mngr, run_dir, start_epoch, like)
            log(f"resumed from the checkpoint after epoch {start_epoch}")
        if run_dir is not None and jax.process_index() == 0:
            writer = _written("the run directory", lambda: RunWriter(run_dir, config, agents, extra,
                                                                      resume_epoch=(start_epoch or 0) if resume else None))
            callbacks.insert(0, writer)
        log(f"compiled {len(agents)} agent(s) on {compiled.num_devices} device(s) in {compiled.compile_seconds:.1f} s")
        rows = []
        num_epochs = config.num_epochs
        for epoch in range(start_epoch or 0, num_epochs):
            start = time.perf_counter()
            states = jax.block_until_ready(compiled.train_steps(states, hparams, jnp.int32(epoch * config.steps_per_epoch)))
            train_s = time.perf_counter() - start
            states, summaries = compiled.finish_epoch(states)
            summaries = gather(summaries)
            state_finite = summaries.pop(FINITE_STATE)
            seconds = time.perf_counter() - start
            env_steps = (epoch + 1) * config.epoch_steps
            timing = {  # rundir.TIMING's columns
                "epoch_seconds": seconds,
                "train_seconds": train_s,
                "eval_seconds": seconds - train_s,
                "compile_seconds": compiled.compile_seconds,
                "env_steps_per_s": len(agents) * config.epoch_steps / seconds,
            }
            new_rows = epoch_rows(agents, epoch, env_steps, timing, summaries)
            rows.extend(new_rows)
            record = EpochRecord(epoch, num_epochs, env_steps, agents, summaries, timing, new_rows)
            done = epoch + 1

            def kept():
                return what_is_kept(run_dir if mngr else None, resumable_hint=False)

            try:
                _written(f"the run's files of epoch {done}", lambda: [callback(record) for callback in callbacks])
                check_finite(agents, epoch, summaries, state_finite)
            except (Diverged, WriteFailed) as error:
                raise type(error)(f"{error}; stopping: {kept()}") from None
            out_of_time = time_limit_s is not None and time.perf_counter() - started > time_limit_s and done < num_epochs
            # Every run that keeps checkpoints saves its end, even with checkpoint_every 0: else its
            # latest checkpoint would lag its metrics, and a resume would train the last epochs again.
            # So does a run asked to stop, which loses nothing then.
            scheduled = done == num_epochs or (checkpoint_every and done % checkpoint_every == 0)
            if mngr is not None and (scheduled or out_of_time or stop.signum is not None):
                try:
                    _written(f"the checkpoint after epoch {done}", lambda: checkpoint.save(mngr, done, states,
                                                                                          checkpoint_buffer))
                except WriteFailed as error:
                    raise WriteFailed(f"{error}; stopping: {kept()}") from None
            if stop.signum is not None and done < num_epochs:
                raise Interrupted(stop.signum, after_epoch=done)
            if out_of_time:
                log(f"stopping after epoch {done} at the time limit; {how_to_continue(run_dir)}")
                break
        return rows
