"""The run directory: config.json, metrics.csv (one row per epoch and agent), histograms.npz.

Written after every epoch, so a run that stops early keeps everything up to its last epoch.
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


def hparams_dict(hparams) -> dict:
    return {k: np.asarray(v).item() for k, v in dataclasses.asdict(hparams).items()}


def load_config(run_dir: str):
    """The run's static Config and its agents, as config.json recorded them."""
    from jtroac.cli import Agent
    from jtroac.config import Config, HParams

    with open(os.path.join(run_dir, "config.json")) as f:
        saved = json.load(f)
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
        self.columns = None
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
            **(extra or {}),
        }
        with open(os.path.join(out, "config.json"), "w") as f:
            json.dump(manifest, f, indent=2)
        if resume_epoch is not None:
            self._cut_back(resume_epoch)
        elif os.path.exists(self.metrics_path):
            os.remove(self.metrics_path)

    def _cut_back(self, epochs: int):
        """Drops what epochs after the checkpoint wrote: the resumed run writes them again."""
        rows = []
        if os.path.exists(self.metrics_path):
            with open(self.metrics_path, newline="") as f:
                reader = csv.DictReader(f)
                self.columns = reader.fieldnames
                rows = [r for r in reader if int(r["epoch"]) < epochs]
        if self.columns:
            with open(self.metrics_path, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=self.columns)
                writer.writeheader()
                writer.writerows(rows)
        path = os.path.join(self.out, "histograms.npz")
        if os.path.exists(path):
            saved = np.load(path)
            for name in PER_EPOCH_ARRAYS:
                self.arrays[name] = list(saved[name][:epochs])

    def write_epoch(self, rows: list[dict], summaries: dict):
        """Appends one epoch's rows (see `epoch_rows`) and rewrites the histograms."""
        new = self.columns is None
        if new:
            self.columns = list(rows[0])
        with open(self.metrics_path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.columns)
            if new:
                writer.writeheader()
            writer.writerows(rows)
        for name in PER_EPOCH_ARRAYS:
            self.arrays[name].append(np.asarray(summaries[name]))
        np.savez(
            os.path.join(self.out, "histograms.npz"),
            agents=np.array([a.name for a in self.agents]),
            algos=np.array([a.algo for a in self.agents]),
            bin_edges=np.linspace(-1.0, 1.0, HISTOGRAM_BINS + 1),
            **{name: np.stack(values) for name, values in self.arrays.items()},
        )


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
