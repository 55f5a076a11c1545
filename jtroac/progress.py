"""The console's view of a run, a callback of the host loop: on a terminal a live display (rich),
elsewhere (CI logs, files, pipes) one plain line per epoch.

Control returns to the host only between epochs, so the figures change once an epoch; the live
display's clock runs on meanwhile, through compilation too.
"""

from __future__ import annotations

import numpy as np


def mean_of_finite(values) -> float:
    """The mean of the finite values (NaN when none is, with no warning): NaN marks an agent with no
    episode in the epoch, or one that diverged, which the line after it names."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("nan")


def group_returns(record) -> dict[str, tuple[float, float]]:
    """{group: (mean eval return, mean train return)} over the seeds of each algorithm and grid
    point (`Agent.group`, e.g. `oac-delta5`), in the agents' order."""
    group = [a.group for a in record.agents]
    eval_return = np.asarray(record.summaries["eval_return"])
    train_return = np.asarray(record.summaries["train_return"])
    returns = {}
    for name in dict.fromkeys(group):
        idx = [i for i, g in enumerate(group) if g == name]
        returns[name] = (mean_of_finite(eval_return[idx]), mean_of_finite(train_return[idx]))
    return returns


def returns_text(eval_return: float, train_return: float) -> str:
    """`eval E train T`; T is `-` in an epoch where none of the group's training episodes ended
    (halfcheetah's 1 000-step episodes end every few epochs at 120 envs)."""
    train = f"{train_return:.1f}" if np.isfinite(train_return) else "-"
    return f"eval {eval_return:.1f} train {train}"


def progress_line(record) -> str:
    """One line per epoch: the mean returns of each group and the epoch's env steps per second
    summed over all agents."""
    parts = [f"epoch {record.epoch + 1}/{record.num_epochs}", f"steps {record.env_steps}"]
    parts += [f"{name} {returns_text(e, t)}" for name, (e, t) in group_returns(record).items()]
    parts.append(f"{record.timing['env_steps_per_s']:.0f} env steps/s")
    return " | ".join(parts)


def duration(seconds: float) -> str:
    """h:mm:ss, as rich's own time columns write it."""
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class ProgressLine:
    """Prints progress_line(record) through `log` (print, flushed, by default)."""

    def __init__(self, log=None):
        self.log = log if log is not None else (lambda line: print(line, flush=True))

    def __call__(self, record):
        self.log(progress_line(record))


class LiveProgress:
    """A live display on a terminal: env steps per agent done of the total, env steps/s of all
    agents, time elapsed and left, and the latest returns of each group; every epoch's line
    stays above it. Shown from construction (so it counts compilation), until close()."""

    def __init__(self, total_steps: int, console=None):
        from rich.console import Group
        from rich.live import Live
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
        from rich.text import Text

        self.bar = Progress(
            TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:,}/{task.total:,} steps"),
            TextColumn("{task.fields[speed]}"), TimeElapsedColumn(), TextColumn("left {task.fields[left]}"),
            console=console,
        )
        self.task = self.bar.add_task("compiling", total=total_steps, speed="", left="-:--:--")
        self.returns = Text("")
        # print() and warnings during the run go above the display, not through it
        self.live = Live(Group(self.bar, self.returns), console=console, refresh_per_second=4,
                         redirect_stdout=True, redirect_stderr=True)
        self.epoch_seconds = []  # of this process's epochs: what the time left is estimated from
        self.live.start()

    @property
    def console(self):
        return self.live.console

    def __call__(self, record):
        self.epoch_seconds.append(record.timing["epoch_seconds"])
        left = (record.num_epochs - record.epoch - 1) * float(np.mean(self.epoch_seconds))
        self.bar.update(self.task, completed=record.env_steps, description=f"epoch {record.epoch + 1}/{record.num_epochs}",
                        speed=f"{record.timing['env_steps_per_s']:,.0f} env steps/s", left=duration(left))
        self.returns.plain = "  ".join(f"{name}: {returns_text(e, t)}"
                                       for name, (e, t) in group_returns(record).items())
        self.console.print(progress_line(record), markup=False, highlight=False)

    def close(self):
        self.live.stop()


def for_output(total_steps: int, log=None, console=None):
    """The display that suits where the output goes: LiveProgress on a terminal, else ProgressLine."""
    from rich.console import Console

    console = console or Console()
    if console.is_terminal and not console.is_dumb_terminal:
        return LiveProgress(total_steps, console)
    return ProgressLine(log)

