"""Figures from run directories: python -m jtroac.plot RUN_DIR [RUN_DIR ...] [--out DIR].

- returns.png: evaluation return per environment, mean and a two-sigma band over seeds for
  each algorithm (the paper's Figure 3);
- intervals.png: per environment and algorithm, the interquartile mean over seeds with its 95 %
  bootstrap interval of the final return, the area under the return curve, the boundary
  fraction and the discontinuity cost (jtroac.statistics; one seed: the point alone);
- sweep-ENV.png: where the run is a sweep of one grid option (the KL bound's, say: --delta 5
  23.53 50), the final return, boundary fraction and discontinuity cost against its value, an
  IQM with its interval per algorithm and value;
- actions-ENV.png: density of the exploration actions, one panel per action dimension,
  algorithms overlaid, pooled over seeds and training (Figures 1, 4, 6, 7);
- discontinuity-ENV.png: mean discontinuity cost per epoch (Figure 5);
- line-search-ENV.png: how often TROAC accepts each j, and its fallback rate over training;
- trust-region-ENV.png: OAC's and TROAC's delta over training (where it adapts), the distribution
  of the trust region's ratio rho, and the critic ensemble's calibration against the TD error.
Agents are grouped by their name without the seed, so grid points plot as their own curves.
The figures go to RUN_DIR/figures/ unless --out names another folder (needed for several runs).
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
from collections import defaultdict
from typing import Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import tyro  # noqa: E402

from jtroac import statistics  # noqa: E402
from jtroac.cli import parse_options  # noqa: E402
from jtroac.config import ConfigError, group_of  # noqa: E402
from jtroac.rundir import Run, RunDirError, check_writable, figures_dir, file_in_the_way, read_run  # noqa: E402

COLOURS = {"sac": "tab:blue", "oac": "tab:orange", "troac": "tab:green"}
SHADES = {"sac": "Blues", "oac": "Oranges", "troac": "Greens"}  # for several grid points of one algorithm
LINE_STYLES = ("-", "--", ":", "-.")
DPI = 120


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
    runs that both began at --seed 0): averaged into one, their spread would not show."""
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


INTERVAL_MEASURES = (
    ("final return", lambda m: statistics.final_returns(m)),
    ("area under the return curve", lambda m: statistics.areas_under_curve(m)),
    ("boundary fraction", lambda m: statistics.training_means(m, "boundary_fraction")),
    ("discontinuity cost", lambda m: statistics.training_means(m, "discontinuity_cost")),
)


def pooled_metrics(runs: list[Run]) -> pd.DataFrame:
    """The runs' metrics in one table, each run's seeds told apart (two runs may share seed 0)."""
    return pd.concat([r.metrics.assign(seed=r.metrics["seed"].map(lambda s, i=i: f"{i}/{s}"))
                      for i, r in enumerate(runs)])


def plot_intervals(envs: dict[str, list[Run]], out: str) -> str:
    fig, axes = plt.subplots(len(envs), len(INTERVAL_MEASURES), figsize=(4.2 * len(INTERVAL_MEASURES),
                                                                          0.6 + 1.9 * len(envs)), squeeze=False)
    for row, (env, runs) in zip(axes, envs.items()):
        metrics = pooled_metrics(runs)
        for ax, (measure, scores_of) in zip(row, INTERVAL_MEASURES):
            scores = scores_of(metrics)
            style = styles(scores)
            for y, (group, values) in enumerate(scores.items()):
                e = statistics.iqm_estimate(values)  # one seed: its point alone, no bar
                ax.errorbar(e.point, y, xerr=[[e.point - e.low], [e.high - e.point]], fmt="o", capsize=4,
                            color=style[group]["color"])
            ax.set_yticks(range(len(scores)), list(scores))
            ax.set_ylim(-0.7, len(scores) - 0.3)
            ax.set_title(f"{env}: {measure}", fontsize=10)
        row[0].set_ylabel("IQM [95 % CI]")
    return save(fig, out, "intervals.png")


GRID_POINT = re.compile(r"-([A-Za-z_]+?)(-?\d[\d.]*(?:e[-+]?\d+)?)(?=-|$)")


def swept_option(groups) -> tuple[str, dict] | None:
    """(option, {group: (algorithm, value)}) where every group but SAC's names one point of the
    same grid option and the values differ; None otherwise."""
    points, names = {}, set()
    for group in groups:
        algo, _, label = group.partition("-")
        found = GRID_POINT.findall("-" + label) if label else []
        if algo == "sac" and not found:
            continue
        if len(found) != 1:
            return None
        names.add(found[0][0])
        points[group] = (algo, float(found[0][1]))
    if len(names) != 1 or len({v for _, v in points.values()}) < 2:
        return None
    return names.pop(), points


def plot_sweep(env: str, runs: list[Run], out: str) -> str | None:
    metrics = pooled_metrics(runs)
    swept = swept_option(metrics["group"].unique())
    if swept is None:
        return None
    option, points = swept
    measures = [INTERVAL_MEASURES[0], INTERVAL_MEASURES[2], INTERVAL_MEASURES[3]]
    fig, axes = plt.subplots(1, len(measures), figsize=(4.5 * len(measures), 3.6), squeeze=False)
    for ax, (measure, scores_of) in zip(axes[0], measures):
        scores = scores_of(metrics)
        for algo in dict.fromkeys(a for a, _ in points.values()):
            groups = sorted((v, g) for g, (a, v) in points.items() if a == algo)
            estimates = [statistics.iqm_estimate(scores[g]) for _, g in groups]
            values = [v for v, _ in groups]
            mid = np.array([e.point for e in estimates])
            err = [mid - [e.low for e in estimates], [e.high for e in estimates] - mid]
            ax.errorbar(values, mid, yerr=err, marker="o", capsize=4, label=algo, color=COLOURS.get(algo))
        ax.set_xlabel(option)
        ax.set_title(f"{env}: {measure}", fontsize=10)
        ax.legend()
    axes[0][0].set_ylabel("IQM [95 % CI]")
    return save(fig, out, f"sweep-{env}.png")


def group_counts(runs: list[Run], name: str, algos=None) -> dict[str, np.ndarray]:
    """{group: counts} of the histograms.npz array `name` [epochs, agents, ..., bins], summed over
    the epochs and seeds of every run, for the agents of `algos` (None: all). Histograms of
    different lengths (another run's K_max) are padded to the longer."""
    counts = {}
    for run in runs:
        totals = run.histograms[name].sum(0)  # [agents, ..., bins]
        for agent, algo, total in zip(run.histograms["agents"], run.histograms["algos"], totals):
            if algos is not None and algo not in algos:
                continue
            group = group_of(str(agent))
            previous = counts.get(group, np.zeros_like(total))
            size = max(previous.shape[-1], total.shape[-1])
            pad = [(0, 0)] * (total.ndim - 1)
            counts[group] = (np.pad(previous, pad + [(0, size - previous.shape[-1])])
                             + np.pad(total, pad + [(0, size - total.shape[-1])]))
    return counts


def action_density(runs: list[Run]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Bin edges and {group: density [dims, 41]} of exploration actions pooled over seeds and epochs."""
    counts = group_counts(runs, "action_histogram")
    edges = runs[0].histograms["bin_edges"]
    width = np.diff(edges)
    return edges, {g: c / np.maximum(c.sum(-1, keepdims=True), 1) / width for g, c in counts.items()}


def plot_actions(env: str, runs: list[Run], out: str) -> str:
    edges, density = action_density(runs)
    dims = next(iter(density.values())).shape[0]
    cols = min(dims, 4)
    rows = -(-dims // cols)
    # at least 7 inches wide: one action dimension (pendulum) keeps its legend and title legible
    fig, axes = plt.subplots(rows, cols, figsize=(max(3.5 * cols, 7.0), 3.0 * rows), squeeze=False)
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
    j_counts = group_counts(troac, "j_histogram", ("troac",))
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


def plot_trust_region(env: str, runs: list[Run], out: str) -> str | None:
    """Where a run has OAC or TROAC agents and records them (runs of earlier versions do not): each
    group's delta over training (mean over seeds), its distribution of the trust region's ratio
    rho over training, and the critic ensemble's calibration against the TD error per epoch."""
    runs = [r for r in runs if "rho_histogram" in r.histograms and "delta" in r.metrics]
    optimistic = [r for r in runs if r.metrics["algo"].isin(("oac", "troac")).any()]
    if not optimistic:
        return None
    fig, (left, middle, right) = plt.subplots(1, 3, figsize=(16, 3.8))
    rho_counts = group_counts(optimistic, "rho_histogram", ("oac", "troac"))
    deltas = {g: t for g, t in curves(optimistic, "delta").items() if g in rho_counts}
    style = styles(curves(optimistic, "td_calibration"))
    for group, table in deltas.items():
        left.plot(table.index, table.mean(axis=1), label=group, **style[group])
    left.set_yscale("log")
    left.set_xlabel("environment steps")
    left.set_ylabel("delta (KL bound) at the epoch's end")
    left.legend()
    edges = optimistic[0].histograms["rho_edges"]
    labels = [f"<{edges[0]:g}"] + [f"{a:g}" for a in edges[:-1]] + [f">={edges[-1]:g}"]
    for i, (group, total) in enumerate(rho_counts.items()):
        width = 0.8 / len(rho_counts)
        middle.bar(np.arange(len(total)) + i * width, total / max(total.sum(), 1), width=width, label=group,
                   color=style[group]["color"])
    middle.set_xticks(np.arange(len(labels)), labels, rotation=90, fontsize=7)
    middle.set_xlabel("rho = actual / predicted UCB improvement (bins from their left edge)")
    middle.set_ylabel("fraction of counted steps")
    middle.legend()
    band_plot(right, runs, "td_calibration", "corr(ensemble std, |TD error|)")
    fig.suptitle(f"{env}: the KL bound, its trust-region ratio and the critics' calibration")
    return save(fig, out, f"trust-region-{env}.png")


def save(fig, out: str, name: str) -> str:
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, name)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_all(run_dirs, out: str | None = None) -> list[str]:
    """Draws the figures of one or more run directories into `out` (None: the one run's
    figures/); returns the paths written. A RunDirError (one line) for runs or an `out` that
    cannot be used, before any figure is drawn."""
    if isinstance(run_dirs, (str, os.PathLike)):
        run_dirs = [run_dirs]
    run_dirs = [os.fspath(d) for d in run_dirs]
    if not run_dirs:
        raise RunDirError("give one or more run directories: python -m jtroac.plot RUN_DIR [RUN_DIR ...]")
    if out is None and len(run_dirs) > 1:
        raise RunDirError("--out is needed with several run directories: name one folder for their figures")
    real = [os.path.realpath(d) for d in run_dirs]
    twice = [d for i, d in enumerate(run_dirs) if real[i] in real[:i]]
    if twice:  # its agents would count twice in every mean and band
        raise RunDirError(f"RUN_DIR {twice[0]} is given twice: give each run once")
    out = figures_dir(run_dirs[0]) if out is None else out
    if not isinstance(out, (str, os.PathLike)) or not os.fspath(out).strip():
        raise RunDirError(f"--out must name a directory for the figures, got {out!r}")
    existing = file_in_the_way(out)
    if existing is not None:
        raise RunDirError(f"--out {out}: {existing} is a file, not a directory for the figures")
    runs = [read_run(d) for d in run_dirs]
    check_writable(out, "--out")  # before any figure is drawn
    return plot_runs(runs, out)


def plot_runs(runs: list[Run], out: str) -> list[str]:
    envs = by_env(runs)
    paths = [plot_returns(envs, out), plot_intervals(envs, out)]
    for env, runs in envs.items():
        paths += [plot_actions(env, runs, out), plot_discontinuity(env, runs, out)]
        paths += [plot_line_search(env, runs, out), plot_sweep(env, runs, out), plot_trust_region(env, runs, out)]
    return [p for p in paths if p]


@dataclasses.dataclass
class Args:
    """Write the paper's figures (PNG) from jtroac run directories."""

    run_dirs: tyro.conf.Positional[tuple[str, ...]]
    """Run directories written by python -m jtroac.train."""
    out: Optional[str] = None
    """Folder for the PNGs; unset (None): RUN_DIR/figures of the one run given (needed for several runs)."""


def main(argv=None) -> int:
    try:
        args = parse_options(Args, argv, "python -m jtroac.plot")
        paths = plot_all(args.run_dirs, args.out)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
