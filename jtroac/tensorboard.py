"""TensorBoard logs of a run, a callback of the host loop beside the run directory's writer.

One TensorBoard run per agent, `RUN_DIR/tensorboard/AGENT/`, so that TensorBoard draws the seeds
and algorithms of a sweep on the same charts; the step of every event is the agent's env steps.
Tags:

- `metrics/COLUMN`: every per-agent figure of metrics.csv (eval_return, train_return,
  critic_loss, boundary_fraction, boundary_fraction_dimD, discontinuity_cost, ...);
- `timing/COLUMN`: the epoch's timing columns (the same for every agent of the program);
- `actions/dimD`: the epoch's histogram of exploration actions of dimension D, over 41 equal
  bins of [-1, 1];
- `line_search/j`: TROAC's accepted backtracking step j, one bin per j, K + 1 (of the agent's own
  K) its fallback;
- `trust_region/rho`: OAC's and TROAC's ratio of actual to predicted UCB improvement
  (jtroac.trust_region), over histograms.npz's rho bins, the outer two drawn one bin wide.

A resumed run writes the epochs after its checkpoint again; its writers purge what an earlier
process logged from its first epoch on, so each step keeps one value.
"""

from __future__ import annotations

import os

import numpy as np

from jtroac.config import HISTOGRAM_BINS, RHO_EDGES
from jtroac.rundir import TIMING

TENSORBOARD = "tensorboard"  # the subdirectory of the run directory
# Columns of a metrics row that name it rather than measure it.
IDENTIFIERS = ("epoch", "agent", "algo", "seed", "env_steps")


def tags_of(row: dict) -> dict[str, float]:
    """{tag: value} of one agent's metrics row."""
    return {f"{'timing' if key in TIMING else 'metrics'}/{key}": float(value)
            for key, value in row.items() if key not in IDENTIFIERS}


def _histogram(writer, tag: str, counts, bin_edges, step: int):
    """Counts over given bins, as TensorBoard's histogram (add_histogram_raw takes bins' right edges)."""
    counts = np.asarray(counts, dtype=np.float64)
    centres = (bin_edges[:-1] + bin_edges[1:]) / 2
    writer.add_histogram_raw(
        tag,
        min=float(bin_edges[0]),
        max=float(bin_edges[-1]),
        num=float(counts.sum()),
        sum=float((counts * centres).sum()),
        sum_squares=float((counts * centres**2).sum()),
        bucket_limits=[float(edge) for edge in bin_edges[1:]],
        bucket_counts=[float(c) for c in counts],
        global_step=step,
    )


class TensorBoardLog:
    """Writes each epoch's record (jtroac.loop.EpochRecord) as TensorBoard events under
    `run_dir/tensorboard/`. Writers open at the first record, when the step this process starts
    from is known."""

    def __init__(self, run_dir: str):
        self.root = os.path.join(run_dir, TENSORBOARD)
        self.writers = None

    def _open(self, agents, first_step: int):
        from tensorboardX import SummaryWriter

        self.writers = [SummaryWriter(os.path.join(self.root, agent.name), purge_step=first_step, flush_secs=30)
                        for agent in agents]

    def __call__(self, record):
        if self.writers is None:
            self._open(record.agents, record.env_steps)
        step = record.env_steps
        action_edges = np.linspace(-1.0, 1.0, HISTOGRAM_BINS + 1)
        actions = np.asarray(record.summaries["action_histogram"])  # [agents, dims, bins]
        j = np.asarray(record.summaries["j_histogram"])  # [agents, k_max + 2]
        j_edges = np.arange(j.shape[1] + 1) - 0.5  # bin j holds j
        rho = np.asarray(record.summaries["rho_histogram"])
        # the outer bins, unbounded in truth, drawn one bin wide
        rho_edges = np.concatenate([[RHO_EDGES[0] - 0.25], RHO_EDGES, [RHO_EDGES[-1] + 0.25]])
        for i, (writer, row) in enumerate(zip(self.writers, record.rows)):
            for tag, value in tags_of(row).items():
                writer.add_scalar(tag, value, step)
            if actions[i].sum():  # no exploration step yet (warm-up): no histogram to draw
                for d in range(actions.shape[1]):
                    _histogram(writer, f"actions/dim{d}", actions[i, d], action_edges, step)
            if record.agents[i].algo == "troac":  # the others take the first candidate, always
                _histogram(writer, "line_search/j", j[i], j_edges, step)
            if record.agents[i].algo != "sac" and rho[i].sum():  # SAC takes no optimistic step
                _histogram(writer, "trust_region/rho", rho[i], rho_edges, step)
            writer.flush()

    def close(self):
        for writer in self.writers or ():
            writer.close()
        self.writers = None
