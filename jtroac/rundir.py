"""The run directory: config.json, metrics.csv (one row per epoch and agent), histograms.npz.

Written after every epoch, so a run that stops early keeps everything up to its last epoch.
Each file is written whole to a temporary file and renamed over the old one, so a run killed
mid-write (SIGKILL, a machine taken back) leaves the previous epoch's files intact to resume from.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import os

import jax
import numpy as np

from jtroac.metrics import HISTOGRAM_BINS

# Per-epoch arrays of every agent, stacked over epochs in histograms.npz.
PER_EPOCH_ARRAYS = ("action_histogram", "j_histogram", "boundary_fraction_per_dim")


def checkpoint_dir(run_dir: str) -> str:
    """The run directory's folder of orbax checkpoints (jtroac.checkpoint), absolute, as orbax needs."""
    return os.path.abspath(os.path.join(run_dir, "checkpoints"))


def write_atomically(path: str, write, binary: bool = False):
    """write(f) into path.tmp, then rename it over path (atomic on POSIX)."""
    tmp = path + ".tmp"
    with open(tmp, "wb") if binary else open(tmp, "w", newline="") as f:
        write(f)
    os.replace(tmp, path)


def hparams_dict(hparams) -> dict:
    return {k: np.asarray(v).item() for k, v in dataclasses.asdict(hparams).items()}


def config_of(saved: dict):
    """The run's static Config and its agents, from its config.json as read (cli.saved_run)."""
    from jtroac.cli import Agent
    from jtroac.config import Config, HParams

    fields = dict(saved["config"])
    fields["hidden"] = tuple(fields["hidden"])
    agents = [Agent(a["name"], a["algo"], a["seed"], HParams(**a["hparams"])) for a in saved["agents"]]
    return Config(**fields), agents


class RunWriter:
    def __init__(self, out: str, config, agents, extra: dict | None = None, resume_epoch: int | None = None):
        """A new run directory, or with resume_epoch the existing one cut back to that many epochs."""
        self.out = out
        self.agents = agents
        self.metrics_path = os.path.join(out, "metrics.csv")
        self.arrays = {name: [] for name in PER_EPOCH_ARRAYS}
        self.columns, self.rows = None, []
        os.makedirs(out, exist_ok=True)
        manifest = {
            "config": dataclasses.asdict(config),
            "agents": [
                {"name": a.name, "algo": a.algo, "seed": a.seed, "hparams": hparams_dict(a.hparams)} for a in agents
            ],
            "jax": jax.__version__,
            "devices": [str(d) for d in jax.devices()],
            "device_kind": jax.devices()[0].device_kind,  # "NVIDIA H200"; the names above are "cuda:0"
            "date": datetime.datetime.now(datetime.timezone.utc).date().isoformat(),  # of this invocation
            # Two GPU runs of one config agreed bit for bit under --xla_gpu_deterministic_ops and
            # not without (an H200: README, "Reproducibility"), so a run says how it was compiled.
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            **(extra or {}),
        }
        write_atomically(os.path.join(out, "config.json"), lambda f: json.dump(manifest, f, indent=2))
        if resume_epoch is not None:
            self._cut_back(resume_epoch)
        elif os.path.exists(self.metrics_path):
            os.remove(self.metrics_path)

    def _cut_back(self, epochs: int):
        """Drops what epochs after the checkpoint wrote: the resumed run writes them again."""
        if os.path.exists(self.metrics_path):
            with open(self.metrics_path, newline="") as f:
                reader = csv.DictReader(f)
                self.columns = reader.fieldnames
                self.rows = [r for r in reader if int(r["epoch"]) < epochs]
        if self.columns:
            self._write_metrics()
        path = os.path.join(self.out, "histograms.npz")
        if os.path.exists(path):
            saved = np.load(path)
            for name in PER_EPOCH_ARRAYS:
                self.arrays[name] = list(saved[name][:epochs])

    def write_epoch(self, rows: list[dict], summaries: dict):
        """Adds one epoch's rows (see `epoch_rows`), then rewrites metrics.csv and the histograms."""
        if self.columns is None:
            self.columns = list(rows[0])
        self.rows += rows
        self._write_metrics()  # the whole file (a few hundred rows): a torn append could not be resumed
        for name in PER_EPOCH_ARRAYS:
            self.arrays[name].append(np.asarray(summaries[name]))
        write_atomically(
            os.path.join(self.out, "histograms.npz"),
            lambda f: np.savez(
                f,
                agents=np.array([a.name for a in self.agents]),
                algos=np.array([a.algo for a in self.agents]),
                bin_edges=np.linspace(-1.0, 1.0, HISTOGRAM_BINS + 1),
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
