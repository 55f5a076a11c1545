"""The console's view of a run: one line per epoch, a callback of the host loop."""

from __future__ import annotations

import numpy as np


def mean_of_finite(values) -> float:
    """The mean of the finite values (NaN when none is, with no warning): NaN marks an agent with no
    episode in the epoch, or one that diverged, which the line after it names."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("nan")


def progress_line(record) -> str:
    """One line per epoch: the mean returns over the seeds of each algorithm and grid point
    (`Agent.group`, e.g. `oac-delta5`), in the agents' order, and the epoch's env steps per
    second summed over all agents."""
    parts = [f"epoch {record.epoch + 1}/{record.num_epochs}", f"steps {record.env_steps}"]
    group = [a.group for a in record.agents]
    eval_return = np.asarray(record.summaries["eval_return"])
    train_return = np.asarray(record.summaries["train_return"])
    for name in dict.fromkeys(group):
        idx = [i for i, g in enumerate(group) if g == name]
        parts.append(f"{name} eval {mean_of_finite(eval_return[idx]):.1f} train {mean_of_finite(train_return[idx]):.1f}")
    parts.append(f"{record.timing['env_steps_per_s']:.0f} env steps/s")
    return " | ".join(parts)


class ProgressLine:
    """Prints progress_line(record) through `log` (print, flushed, by default)."""

    def __init__(self, log=None):
        self.log = log if log is not None else (lambda line: print(line, flush=True))

    def __call__(self, record):
        self.log(progress_line(record))
