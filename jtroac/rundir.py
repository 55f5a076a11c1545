"""The run directory, written and read in one place.

    config.json     the static config, every agent, the options, versions, devices, date, XLA_FLAGS
    metrics.csv     one row per epoch and agent
    histograms.npz  per-epoch action and line-search histograms, stacked over epochs
    checkpoints/    orbax checkpoints (jtroac.checkpoint)
    figures/        what jtroac.plot draws, unless told otherwise
    .lock           held by the training process while it runs: one owner at a time

Files are written after every epoch, so a run that stops early keeps everything up to its last
epoch; each is written whole to a temporary file and renamed over the old one, so a run killed
mid-write (SIGKILL, a machine taken back) leaves the previous epoch's files intact to resume
from. Reading needs no JAX (jtroac.plot starts without it); what reads checkpoints imports it.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime
import errno
import fcntl
import json
import math
import os

import numpy as np

from jtroac.config import HISTOGRAM_BINS, RHO_EDGES, Config, ConfigError, field_option, group_of

CONFIG, METRICS, HISTOGRAMS, LOCK = "config.json", "metrics.csv", "histograms.npz", ".lock"
# Per-epoch arrays of every agent, stacked over epochs in histograms.npz.
PER_EPOCH_ARRAYS = ("action_histogram", "j_histogram", "rho_histogram", "boundary_fraction_per_dim")
# Per-epoch timing columns of metrics.csv: the only ones that differ between identical runs.
TIMING = ("epoch_seconds", "train_seconds", "eval_seconds", "compile_seconds", "env_steps_per_s")
# What the figures read of each file.
METRIC_COLUMNS = ("epoch", "agent", "algo", "env_steps", "eval_return", "discontinuity_cost", "fallback_fraction")
HISTOGRAM_KEYS = ("agents", "algos", "bin_edges", "action_histogram", "j_histogram")


class RunDirError(ConfigError):
    """A run directory that cannot be used as asked: one line that names it."""


def checkpoint_dir(run_dir: str) -> str:
    """The run directory's folder of orbax checkpoints, absolute, as orbax needs."""
    return os.path.abspath(os.path.join(run_dir, "checkpoints"))


def figures_dir(run_dir: str) -> str:
    return os.path.join(run_dir, "figures")


def write_atomically(path: str, write, binary: bool = False):
    """write(f) into path.tmp, then rename it over path (atomic on POSIX)."""
    tmp = path + ".tmp"
    with open(tmp, "wb") if binary else open(tmp, "w", newline="") as f:
        write(f)
    os.replace(tmp, path)


def file_in_the_way(out: str) -> str | None:
    """The file that `out`, a directory to create or write into, is or lies below; None if none."""
    existing = os.path.abspath(out)
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    return None if os.path.isdir(existing) else existing


def cause(error: OSError) -> str:
    """An OS error in words ("Permission denied", "No space left on device")."""
    return (error.strerror or os.strerror(error.errno)) if error.errno else str(error)


def check_writable(directory: str, option: str = "--out"):
    """`directory` exists or can be made, and a file can be written into it: one line with the
    path and the reason where not."""
    check_not_a_file(directory, option)
    try:
        os.makedirs(directory, exist_ok=True)
        probe = os.path.join(directory, f".write-test-{os.getpid()}")
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError as error:
        raise RunDirError(f"{option} {directory} cannot be written ({cause(error)})") from None


def _in_use(run_dir: str, fd: int, option: str) -> RunDirError:
    owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
    return RunDirError(f"{option} {run_dir} is in use by another training process (PID {owner}): wait for it to "
                       "end, or choose another directory")


def _try_lock(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except OSError as error:
        if error.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise
        return False


def check_not_in_use(run_dir: str, option: str = "--out"):
    """Refuses a run directory that a training process owns now (see owned); writes nothing."""
    try:
        fd = os.open(os.path.join(run_dir, LOCK), os.O_RDONLY)
    except OSError:
        return  # no lock file (a new directory, or one no run has owned): no owner
    try:
        if not _try_lock(fd):
            raise _in_use(run_dir, fd, option)
    finally:
        os.close(fd)


@contextlib.contextmanager
def owned(run_dir: str, option: str = "--out"):
    """The run directory for this process alone while the block runs: an exclusive advisory lock
    (flock) on RUN/.lock, which the OS releases when the process ends, however it ends, so a
    killed run never leaves a stale lock. A second owner is refused in one line naming the first
    one's PID."""
    check_writable(run_dir, option)
    path = os.path.join(run_dir, LOCK)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as error:
        raise RunDirError(f"{option} {run_dir} cannot be written ({cause(error)})") from None
    try:
        if not _try_lock(fd):
            raise _in_use(run_dir, fd, option)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # and with it the lock


# ---- writing ---------------------------------------------------------------------------------


def manifest(config: Config, agents, extra: dict | None = None) -> dict:
    """config.json's content: what a run is, and where and how it ran."""
    import jax

    return {
        "config": dataclasses.asdict(config),
        "agents": [{"name": a.name, "algo": a.algo, "seed": a.seed, "hparams": a.hparams.as_dict()} for a in agents],
        "jax": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
        "device_kind": jax.devices()[0].device_kind,  # "NVIDIA H200"; the names above are "cuda:0"
        "date": datetime.datetime.now(datetime.timezone.utc).date().isoformat(),  # of this invocation
        # Two GPU runs of one config agree bit for bit under --xla_gpu_deterministic_ops and not
        # without (docs/usage.md, "Reproducibility"), so a run says how it was compiled.
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        **(extra or {}),
    }


def epoch_rows(agents, epoch: int, env_steps: int, timing: dict, summaries: dict) -> list[dict]:
    """One flat row per agent: every scalar of the summaries, boundary fractions per dimension."""
    rows = []
    per_dim = np.asarray(summaries["boundary_fraction_per_dim"])
    for i, agent in enumerate(agents):
        row = {"epoch": epoch, "agent": agent.name, "algo": agent.algo, "seed": agent.seed, "env_steps": env_steps}
        row.update(timing)
        for key, value in summaries.items():
            value = np.asarray(value)
            if value.ndim == 1:  # scalars per agent; the histograms go to histograms.npz
                row[key] = value[i].item()
        for d in range(per_dim.shape[1]):
            row[f"boundary_fraction_dim{d}"] = per_dim[i, d].item()
        rows.append(row)
    return rows


class RunWriter:
    """The host loop's callback that keeps the run directory: config.json at the start, then
    metrics.csv and histograms.npz after every epoch."""

    def __init__(self, out: str, config: Config, agents, extra: dict | None = None, resume_epoch: int | None = None):
        """A new run directory, or with resume_epoch the existing one cut back to that many epochs."""
        self.out = out
        self.agents = agents
        self.metrics_path = os.path.join(out, METRICS)
        self.arrays = {name: [] for name in PER_EPOCH_ARRAYS}
        self.columns, self.rows = None, []
        os.makedirs(out, exist_ok=True)
        content = manifest(config, agents, extra)
        write_atomically(os.path.join(out, CONFIG), lambda f: json.dump(content, f, indent=2))
        if resume_epoch is not None:
            self._cut_back(resume_epoch)
        elif os.path.exists(self.metrics_path):
            os.remove(self.metrics_path)

    def __call__(self, record):
        """An epoch's record from the host loop (jtroac.loop.EpochRecord)."""
        self.write_epoch(record.rows, record.summaries)

    def _cut_back(self, epochs: int):
        """Drops what epochs after the checkpoint wrote: the resumed run writes them again."""
        if os.path.exists(self.metrics_path):
            with open(self.metrics_path, newline="") as f:
                reader = csv.DictReader(f)
                self.columns = reader.fieldnames
                self.rows = [r for r in reader if int(r["epoch"]) < epochs]
        if self.columns:
            self._write_metrics()
        path = os.path.join(self.out, HISTOGRAMS)
        if os.path.exists(path):
            saved = np.load(path)
            for name in PER_EPOCH_ARRAYS:  # a run of an earlier version may lack a newer array
                self.arrays[name] = list(saved[name][:epochs]) if name in saved.files else []

    def write_epoch(self, rows: list[dict], summaries: dict):
        """Adds one epoch's rows (see `epoch_rows`), then rewrites metrics.csv and the histograms."""
        if self.columns is None:
            self.columns = list(rows[0])
        self.rows += rows
        self._write_metrics()  # the whole file (a few hundred rows): a torn append could not be resumed
        for name in PER_EPOCH_ARRAYS:
            self.arrays[name].append(np.asarray(summaries[name]))
        write_atomically(
            os.path.join(self.out, HISTOGRAMS),
            lambda f: np.savez(
                f,
                agents=np.array([a.name for a in self.agents]),
                algos=np.array([a.algo for a in self.agents]),
                bin_edges=np.linspace(-1.0, 1.0, HISTOGRAM_BINS + 1),
                rho_edges=np.asarray(RHO_EDGES),
                **{name: np.stack(values) for name, values in self.arrays.items()},
            ),
            binary=True,
        )

    def _write_metrics(self):
        def write(f):
            writer = csv.DictWriter(f, fieldnames=self.columns)
            writer.writeheader()
            writer.writerows(self.rows)

        write_atomically(self.metrics_path, write)


# ---- reading ---------------------------------------------------------------------------------


def read_config(run_dir: str, option: str = "--resume") -> dict:
    """config.json of a run made by jtroac's trainer; errors name the directory as `option` gave it."""
    if not isinstance(run_dir, (str, os.PathLike)) or str(run_dir).strip() == "":
        raise RunDirError(f"{option} must name a run directory, got {run_dir!r}")
    path = os.path.join(run_dir, CONFIG)
    if not os.path.exists(path):
        raise RunDirError(f"{option} {run_dir}: not a run directory (no {CONFIG})")
    try:
        with open(path) as f:
            run = json.load(f)
    except (OSError, ValueError) as error:
        raise RunDirError(f"{option} {run_dir}: {CONFIG} cannot be read ({error})") from None
    if not isinstance(run, dict) or not {"config", "agents"} <= run.keys() or not isinstance(run["config"], dict):
        raise RunDirError(f"{option} {run_dir}: {CONFIG} was not written by python -m jtroac.train "
                          "(it lacks the run's config and agents)")
    if not isinstance(run["agents"], list) or not run["agents"]:
        raise RunDirError(f"{option} {run_dir}: {CONFIG} lists no agents")
    return run


def config_of(saved: dict):
    """The run's static Config and its agents, from its config.json as read (read_config)."""
    from jtroac.hparams import HParams
    from jtroac.sweep import Agent

    fields = dict(saved["config"])
    fields["hidden"] = tuple(fields["hidden"])
    agents = [Agent(a["name"], a["algo"], a["seed"], HParams(**a["hparams"])) for a in saved["agents"]]
    return Config(**fields), agents


def agent_index(saved: dict, agent: str | None, run_dir: str) -> int:
    """The position of `agent` among the run's agents (`saved`: its config.json), which is its
    place in the checkpoint's stacked parameters; None is the run's only agent."""
    names = [a["name"] for a in saved["agents"]]
    listed = ", ".join(names)
    if agent is None:
        if len(names) != 1:
            raise RunDirError(f"--agent is needed: RUN_DIR {run_dir} has {len(names)} agents, {listed}")
        return 0
    if agent not in names:
        raise RunDirError(f"--agent {agent}: no such agent in RUN_DIR {run_dir}; its agents: {listed}")
    return names.index(agent)


def has_metrics(run_dir: str) -> bool:
    return os.path.exists(os.path.join(run_dir, METRICS))


def read_metrics(run_dir: str):
    """metrics.csv as a DataFrame, with each agent's group (its name without the seed) as a column;
    RunDirError where it holds not what the figures need."""
    import pandas as pd

    metrics = pd.read_csv(os.path.join(run_dir, METRICS))
    missing = [c for c in METRIC_COLUMNS if c not in metrics.columns]
    if missing:
        raise RunDirError(f"{run_dir}: its {METRICS} lacks the column{'s' * (len(missing) > 1)} {', '.join(missing)}")
    if metrics.empty:
        raise RunDirError(f"{run_dir}: its {METRICS} logs no epoch yet")
    metrics["group"] = metrics["agent"].map(group_of)
    return metrics


def learning_metrics(run_dir: str):
    """metrics.csv without the TIMING columns: what two runs of one config share."""
    import pandas as pd

    return pd.read_csv(os.path.join(run_dir, METRICS)).drop(columns=list(TIMING))


def read_histograms(run_dir: str) -> dict:
    with np.load(os.path.join(run_dir, HISTOGRAMS)) as h:
        missing = [k for k in HISTOGRAM_KEYS if k not in h.files]
        if missing:
            raise RunDirError(f"{run_dir}: its {HISTOGRAMS} lacks {', '.join(missing)}")
        return {k: h[k] for k in h.files}


@dataclasses.dataclass
class Run:
    """What the figures draw of one run directory."""

    env: str
    metrics: object  # pandas.DataFrame
    histograms: dict


def read_run(run_dir: str) -> Run:
    """The run's env, metrics and histograms; RunDirError, naming the directory, where they are
    missing, unreadable (a damaged JSON, CSV or npz) or not what the figures need."""
    missing = [name for name in (CONFIG, METRICS, HISTOGRAMS) if not os.path.exists(os.path.join(run_dir, name))]
    if missing:
        raise RunDirError(f"{run_dir} is not a run directory with metrics (no {', '.join(missing)})")
    try:
        with open(os.path.join(run_dir, CONFIG)) as f:
            saved = json.load(f)
        config = saved.get("config") if isinstance(saved, dict) else None
        if not isinstance(config, dict) or not isinstance(config.get("env"), str):
            raise RunDirError(f"{run_dir}: its {CONFIG} names no environment: it was not written by "
                              "python -m jtroac.train")
        return Run(config["env"], read_metrics(run_dir), read_histograms(run_dir))
    except RunDirError:
        raise
    except (OSError, ValueError, KeyError) as error:
        raise RunDirError(f"{run_dir}: its run files cannot be read ({type(error).__name__}: {error})") from None


# ---- checkpoints and resuming ------------------------------------------------------------------


def complete_checkpoints(run_dir: str) -> list[int]:
    """The epochs of the run's complete checkpoints. Orbax writes a checkpoint into a temporary
    folder and renames it to its epoch when complete, so a save cut short (SIGKILL, a full disk)
    is never one of them."""
    path = checkpoint_dir(run_dir)
    if not os.path.isdir(path):
        return []
    return sorted(int(name) for name in os.listdir(path) if name.isdigit() and os.path.isdir(os.path.join(path, name)))


def has_checkpoints(run_dir: str) -> bool:
    return bool(complete_checkpoints(run_dir))


def latest_checkpoint(run_dir: str) -> tuple[int, bool] | None:
    """(epochs done, whether it holds the replay buffers) of the latest complete checkpoint, if any."""
    if not os.path.isdir(checkpoint_dir(run_dir)):
        return None
    from jtroac import checkpoint

    mngr = checkpoint.manager(checkpoint_dir(run_dir), read_only=True)
    try:
        step = checkpoint.latest(mngr)
        return None if step is None else (step, checkpoint.restore_meta(mngr, step)["with_buffer"])
    finally:
        mngr.close()


def progress(run_dir: str) -> tuple[int, bool | None]:
    """(epochs done, whether the checkpoint that holds them keeps the replay buffers; None: no
    checkpoint holds them). The epochs are the latest checkpoint's; for a run directory without
    checkpoints (brought back from another machine without them), those its metrics.csv logged."""
    latest = latest_checkpoint(run_dir)
    if latest is not None:
        return latest
    if not has_metrics(run_dir):
        return 0, None
    import pandas as pd

    return int(pd.read_csv(os.path.join(run_dir, METRICS), usecols=["epoch"])["epoch"].nunique()), None


def check_not_a_file(out: str, option: str = "--out"):
    """A directory to create or write into must not be a file, or lie below one."""
    existing = file_in_the_way(out)
    if existing is not None:
        raise RunDirError(f"{option} {out}: {existing} is a file, not a directory")


def check_not_below_a_file(path: str, option: str = "--out"):
    """A file to write must not lie below a file (its directory is one, or lies below one)."""
    existing = file_in_the_way(os.path.dirname(os.path.abspath(path)))
    if existing is not None:
        raise RunDirError(f"{option} {path}: {existing} is a file, not a directory")


# What a fresh run may find in its directory and write over: what a run of jtroac leaves that
# has measured nothing (killed in its first epoch), and files half written (*.tmp).
LEFT_BEFORE_ANY_EPOCH = (LOCK, CONFIG, "checkpoints")


def holds_jtroac_config(run_dir: str) -> bool:
    """Whether run_dir's config.json is one that jtroac wrote (a run's config and agents)."""
    try:
        read_config(run_dir)
    except RunDirError:
        return False
    return True


def enclosing_run(path: str) -> str | None:
    """The nearest directory above `path` that holds a jtroac run, if any: a run inside another
    one would be taken for that run's files."""
    here = os.path.abspath(path)
    while os.path.dirname(here) != here:
        here = os.path.dirname(here)
        if holds_jtroac_config(here):
            return here if os.path.isabs(path) else os.path.relpath(here)
    return None


def check_fresh(out: str):
    """A new run must not land on another run, whose checkpoints would be mixed with the new
    run's and its metrics overwritten, nor on files that are not a jtroac run's, nor on a file."""
    check_not_a_file(out)
    enclosing = enclosing_run(out)
    if enclosing is not None:
        raise RunDirError(f"--out {out} lies inside the run in {enclosing}: choose a directory outside it")
    if has_checkpoints(out):
        raise RunDirError(f"--out {out} already holds a run with checkpoints: continue it with --resume {out}, "
                          "or choose another --out")
    if has_metrics(out):
        again = f"; it stopped before its first checkpoint: --resume {out} trains it again" if saves_checkpoints(out) else ""
        raise RunDirError(f"--out {out} already holds a run (its {METRICS}): choose another --out, or delete it{again}")
    if not os.path.isdir(out):
        return
    foreign = sorted(name for name in os.listdir(out) if name not in LEFT_BEFORE_ANY_EPOCH and not name.endswith(".tmp"))
    if os.path.exists(os.path.join(out, CONFIG)) and not holds_jtroac_config(out):
        foreign.insert(0, CONFIG)
    if foreign:
        raise RunDirError(f"--out {out} holds files that are not a jtroac run's ({', '.join(foreign[:3])}"
                          f"{', ...' if len(foreign) > 3 else ''}): choose a new or empty directory")


def saves_checkpoints(run_dir: str) -> bool:
    """Whether the run in run_dir was started to save checkpoints (its options, in config.json)."""
    try:
        args = read_config(run_dir).get("args") or {}
    except RunDirError:
        return False
    time_limit = args.get("time_limit")
    return bool(args.get("checkpoint_every") or (time_limit is not None and time_limit != math.inf))


@contextlib.contextmanager
def unreadable_refused(run_dir: str):
    """A damaged checkpoint as one line that names it and says how to go on."""
    from jtroac import checkpoint

    try:
        yield
    except checkpoint.Unreadable as error:
        raise RunDirError(f"--resume {run_dir}: {error}; if it is damaged, delete it to resume from the one "
                          "before it") from None


def check_continuable(run_dir: str):
    """A run to continue needs a complete checkpoint that kept the replay buffers, or to be one
    that saves checkpoints and stopped before its first was complete: that one trains again from
    its start, as it would have."""
    with unreadable_refused(run_dir):
        latest = latest_checkpoint(run_dir)
    if latest is None and not saves_checkpoints(run_dir):
        raise RunDirError(f"--resume {run_dir}: the run saved no checkpoint (it ran with --checkpoint-every 0), "
                          "so it cannot continue")
    if latest is not None and not latest[1]:
        raise RunDirError(
            f"--resume {run_dir}: its checkpoints were saved with --no-checkpoint-buffer, so the replay "
            "buffers are gone and the run cannot continue exactly; evaluate it with python -m jtroac.evaluate")


def check_run_dir(run_dir: str, config: Config, agents, resume: bool):
    """What training asks of its run directory, before anything is compiled or written: a new
    run lands on no other run's files; a resumed one is this config's run and can continue."""
    if not resume:
        check_fresh(run_dir)
        return
    check_resumable(run_dir, config, agents)
    check_continuable(run_dir)


# Fields a resumed run may change: a longer --steps continues the same run for more epochs.
RESUMABLE_CHANGES = {"total_steps"}


def check_resumable(run_dir: str, config: Config, agents, may_differ: frozenset[str] = frozenset()):
    """Stops with the differing options when the run in run_dir was not made with this config.
    `may_differ`: Config fields that need not match besides RESUMABLE_CHANGES (a caller that only
    reads a finished run, not one that continues it)."""
    from jtroac.hparams import HParams, option
    from jtroac.sweep import GRID, ignored_options, value_text

    saved = read_config(run_dir)
    # as a Config: a field newer than the run takes its default, which is what the run did
    old_config = dataclasses.asdict(config_of(saved)[0])
    differences = []
    for key, value in dataclasses.asdict(config).items():
        old = old_config[key]
        if key not in RESUMABLE_CHANGES | may_differ and old != value:
            differences.append(f"{field_option(key)} {old} -> {value}")
    old_steps = saved["config"]["total_steps"]
    if config.total_steps < old_steps:
        differences.append(f"--steps {old_steps} -> {config.total_steps} (a resumed run may be lengthened, not cut)")
    old_agents = {a["name"]: a["hparams"] for a in saved["agents"]}
    new_agents = {a.name: a.hparams.as_dict() for a in agents}
    if list(old_agents) != list(new_agents):
        differences.append(f"agents {list(old_agents)} -> {list(new_agents)}")
    else:
        for agent in agents:  # the fields an agent ignores may change: they change nothing
            ignored = {field for name in ignored_options(agent.algo, agent.hparams) for field in GRID[name]}
            # a field newer than the run takes its default, which is what the run did
            old = {**HParams().as_dict(), **old_agents[agent.name]}
            for key, value in new_agents[agent.name].items():
                if key not in ignored and not math.isclose(old[key], value, rel_tol=1e-6):
                    differences.append(f"{agent.name} {option(key)} {value_text(key, old[key])} -> "
                                       f"{value_text(key, value)}")
    if differences:  # once each: --lr sets three fields
        raise RunDirError(f"--resume {run_dir}: the config differs from the run's: "
                          f"{'; '.join(dict.fromkeys(differences))}")
