"""Figures from run directories: python -m jtroac.plot RUN_DIR [RUN_DIR ...] [--out DIR].

- returns.png: evaluation return per environment, mean and a two-sigma band over seeds for
  each algorithm (the paper's Figure 3);
- actions-ENV.png: density of the exploration actions, one panel per action dimension,
  algorithms overlaid, pooled over seeds and training (Figures 1, 4, 6, 7);
- discontinuity-ENV.png: mean discontinuity cost per epoch (Figure 5);
- line-search-ENV.png: how often TROAC accepts each j, and its fallback rate over training.
Agents are grouped by their name without the seed, so grid points plot as their own curves.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import tyro  # noqa: E402

from jtroac.paths import file_in_the_way  # noqa: E402

COLOURS = {"sac": "tab:blue", "oac": "tab:orange", "troac": "tab:green"}
SHADES = {"sac": "Blues", "oac": "Oranges", "troac": "Greens"}  # for several grid points of one algorithm
LINE_STYLES = ("-", "--", ":", "-.")
# What a run directory holds once its first epoch is logged, and the figures read of each.
RUN_FILES = ("config.json", "metrics.csv", "histograms.npz")
METRIC_COLUMNS = ("epoch", "agent", "algo", "env_steps", "eval_return", "discontinuity_cost", "fallback_fraction")
HISTOGRAMS = ("agents", "algos", "bin_edges", "action_histogram", "j_histogram")


class RunFilesError(ValueError):
    """Run files that can be read but hold not what the figures need (a run of another tool, or
    one that has logged no epoch yet)."""


@dataclasses.dataclass
class Run:
    env: str
    metrics: pd.DataFrame
    histograms: dict


def read_metrics(run_dir: str) -> pd.DataFrame:
    """metrics.csv, with each agent's group (its name without the seed) as a column."""
    metrics = pd.read_csv(os.path.join(run_dir, "metrics.csv"))
    missing = [c for c in METRIC_COLUMNS if c not in metrics.columns]
    if missing:
        raise RunFilesError(f"its metrics.csv lacks the column{'s' * (len(missing) > 1)} {', '.join(missing)}")
    if metrics.empty:
        raise RunFilesError("its metrics.csv logs no epoch yet")
    metrics["group"] = metrics["agent"].map(group_of)
    return metrics


def load_run(run_dir: str) -> Run:
    with open(os.path.join(run_dir, "config.json")) as f:
        manifest = json.load(f)
    config = manifest.get("config") if isinstance(manifest, dict) else None
    if not isinstance(config, dict) or not isinstance(config.get("env"), str):
        raise RunFilesError("its config.json names no environment: it was not written by python -m jtroac.train")
    metrics = read_metrics(run_dir)
    with np.load(os.path.join(run_dir, "histograms.npz")) as h:
        missing = [k for k in HISTOGRAMS if k not in h.files]
        if missing:
            raise RunFilesError(f"its histograms.npz lacks {', '.join(missing)}")
        histograms = {k: h[k] for k in h.files}
    return Run(config["env"], metrics, histograms)


def group_of(agent: str) -> str:
    """The agent's name without its seed: 'troac-alpha0.3-seed2' -> 'troac-alpha0.3'."""
    return re.sub(r"-seed\d+$", "", agent)


def styles(groups) -> dict[str, dict]:
    """{group: matplotlib style}: the colour says the algorithm; a grid's points of one algorithm
    (oac-delta5, oac-delta23.53) get shades of it and line styles of their own, told apart."""
    by_algo = defaultdict(list)
    for group in groups:
        by_algo[group.split("-")[0]].append(group)
    style = {}
    for algo, members in by_algo.items():
        for i, group in enumerate(members):
            if len(members) == 1:
                color = COLOURS.get(algo)
            else:
                color = plt.get_cmap(SHADES.get(algo, "Greys"))(0.45 + 0.5 * i / (len(members) - 1))
            style[group] = {"color": color, "linestyle": LINE_STYLES[i % len(LINE_STYLES)]}
    return style


def by_env(runs: list[Run]) -> dict[str, list[Run]]:
    grouped = defaultdict(list)
    for run in runs:
        grouped[run.env].append(run)
    return dict(grouped)


def curves(runs: list[Run], column: str) -> dict[str, pd.DataFrame]:
    """{group: table of env_steps x (run, agent)} for one metric, over all runs of an environment.
    Each run's agents are columns of their own, also where two runs share an agent's name (two
    leases that both began at --seed 0): averaged into one, their spread would not show."""
    frame = pd.concat([r.metrics.assign(run=i) for i, r in enumerate(runs)])
    return {g: d.pivot_table(index="env_steps", columns=["run", "agent"], values=column)
            for g, d in frame.groupby("group")}


def band_plot(ax, runs, column, ylabel):
    tables = curves(runs, column)
    style = styles(tables)
    for group, table in tables.items():
        mean, std = table.mean(axis=1), table.std(axis=1).fillna(0.0)
        ax.plot(table.index, mean, label=group, **style[group])
        ax.fill_between(table.index, mean - 2 * std, mean + 2 * std, alpha=0.2, color=style[group]["color"])
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.legend()


def plot_returns(envs: dict[str, list[Run]], out: str) -> str:
    fig, axes = plt.subplots(1, len(envs), figsize=(5 * len(envs), 3.8), squeeze=False)
    for ax, (env, runs) in zip(axes[0], envs.items()):
        band_plot(ax, runs, "eval_return", "evaluation return")
        ax.set_title(f"{env}: mean and 2 sigma over seeds")
    return save(fig, out, "returns.png")


def action_density(runs: list[Run]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Bin edges and {group: density [dims, 41]} of exploration actions pooled over seeds and epochs."""
    counts = defaultdict(lambda: 0)
    for run in runs:
        totals = run.histograms["action_histogram"].sum(0)  # [agents, dims, bins]
        for agent, total in zip(run.histograms["agents"], totals):
            counts[group_of(str(agent))] = counts[group_of(str(agent))] + total
    edges = runs[0].histograms["bin_edges"]
    width = np.diff(edges)
    return edges, {g: c / np.maximum(c.sum(-1, keepdims=True), 1) / width for g, c in counts.items()}


def plot_actions(env: str, runs: list[Run], out: str) -> str:
    edges, density = action_density(runs)
    dims = next(iter(density.values())).shape[0]
    cols = min(dims, 4)
    rows = -(-dims // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.5 * cols, 2.8 * rows), squeeze=False)
    centres = (edges[:-1] + edges[1:]) / 2
    style = styles(density)
    for d, ax in enumerate(axes.flat):
        if d >= dims:
            ax.axis("off")
            continue
        for group, dens in density.items():
            ax.step(centres, dens[d], where="mid", label=group, **style[group])
        ax.set_title(f"action dimension {d}")
        ax.set_xlim(-1, 1)
    axes.flat[0].legend()
    fig.suptitle(f"{env}: density of exploration actions")
    return save(fig, out, f"actions-{env}.png")


def plot_discontinuity(env: str, runs: list[Run], out: str) -> str:
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    band_plot(ax, runs, "discontinuity_cost", "mean ||a_t+1 - a_t||")
    ax.set_title(f"{env}: discontinuity cost per epoch")
    return save(fig, out, f"discontinuity-{env}.png")


def plot_line_search(env: str, runs: list[Run], out: str) -> str | None:
    troac = [r for r in runs if (r.metrics["algo"] == "troac").any()]
    if not troac:
        return None
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.8))
    j_counts = defaultdict(lambda: 0)
    for run in troac:
        totals = run.histograms["j_histogram"].sum(0)  # [agents, k_max + 2]
        for agent, algo, total in zip(run.histograms["agents"], run.histograms["algos"], totals):
            if algo == "troac":
                previous = j_counts[group_of(str(agent))]
                if np.ndim(previous):  # pad both to the longer histogram (another run's K_max)
                    size = max(len(previous), len(total))
                    previous, total = np.pad(previous, (0, size - len(previous))), np.pad(total, (0, size - len(total)))
                j_counts[group_of(str(agent))] = previous + total
    style = styles(j_counts)
    for group, total in j_counts.items():
        left.bar(np.arange(len(total)), total / max(total.sum(), 1), alpha=0.6, label=group,
                 color=style[group]["color"])
    left.set_xlabel("accepted backtracking index j (j = K + 1: the fallback to the target mean)")
    left.set_ylabel("fraction of exploration steps")
    left.legend()
    for group, table in curves(troac, "fallback_fraction").items():
        if group in j_counts:  # TROAC's groups: SAC's and OAC's agents never search
            right.plot(table.index, table.mean(axis=1), label=group, **style[group])
    right.set_xlabel("environment steps")
    right.set_ylabel("fallback fraction")
    right.legend()
    fig.suptitle(f"{env}: TROAC line search")
    return save(fig, out, f"line-search-{env}.png")


def save(fig, out: str, name: str) -> str:
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, name)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_all(run_dirs: list[str], out: str) -> list[str]:
    return plot_runs([load_run(d) for d in run_dirs], out)


def plot_runs(runs: list[Run], out: str) -> list[str]:
    envs = by_env(runs)
    paths = [plot_returns(envs, out)]
    for env, runs in envs.items():
        paths += [plot_actions(env, runs, out), plot_discontinuity(env, runs, out)]
        paths.append(plot_line_search(env, runs, out))
    return [p for p in paths if p]


@dataclasses.dataclass
class Args:
    """Write the paper's figures (PNG) from jtroac run directories."""

    run_dirs: tyro.conf.Positional[tuple[str, ...]]
    """Run directories written by python -m jtroac.train."""
    out: str = "figures"
    """Folder for the PNGs."""


def main(argv=None) -> int:
    args = tyro.cli(Args, args=argv, prog="python -m jtroac.plot")
    if not args.run_dirs:
        print("error: give one or more run directories: python -m jtroac.plot RUN_DIR [RUN_DIR ...]", file=sys.stderr)
        return 2
    if not args.out.strip():
        print(f"error: --out must name a directory for the figures, got {args.out!r}", file=sys.stderr)
        return 2
    existing = file_in_the_way(args.out)
    if existing is not None:
        print(f"error: --out {args.out}: {existing} is a file, not a directory for the figures", file=sys.stderr)
        return 2
    runs = []
    for d in args.run_dirs:
        missing = [name for name in RUN_FILES if not os.path.exists(os.path.join(d, name))]
        if missing:
            print(f"error: {d} is not a run directory with metrics (no {', '.join(missing)})", file=sys.stderr)
            return 2
        try:
            runs.append(load_run(d))
        except RunFilesError as error:
            print(f"error: {d}: {error}", file=sys.stderr)
            return 2
        except (OSError, ValueError, KeyError) as error:  # a damaged file: JSON, CSV or npz
            print(f"error: {d}: its run files cannot be read ({type(error).__name__}: {error})", file=sys.stderr)
            return 2
    for path in plot_runs(runs, args.out):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
