"""Reproduce the paper's comparison: SAC, OAC and TROAC x 5 seeds on hopper, halfcheetah and ant.

    python experiments/reproduce.py --steps 320000 --epoch-steps 64000 --num-envs 128 --out runs/reproduce

One run directory per environment (all 15 agents of an environment in one program), with
Appendix B's hyperparameters. Resumable across separate invocations: a finished environment
is skipped, an unfinished one resumes from its last checkpoint, and `--time-limit` stops
cleanly (with a checkpoint) so each invocation fits a 10-minute command. When every
environment is done it writes the figures and the results table (`--results`). Environments
run on different machines combine: a finished run directory brought back without its
checkpoints counts as done by the epochs its metrics.csv logged.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import sys

import numpy as np
import pandas as pd

from jtroac import checkpoint, cli
from jtroac.plot import plot_all, read_metrics
from jtroac.rundir import checkpoint_dir
from jtroac.train import Diverged, ResumeError, train


def run_args(env: str, args) -> list[str]:
    return [
        "--algo", "sac,oac,troac", "--seeds", str(args.seeds), "--env", env, "--steps", str(args.steps),
        "--epoch-steps", str(args.epoch_steps), "--num-envs", str(args.num_envs), "--physics", args.physics,
        "--checkpoint-every", "1", *args.extra,
    ]


def latest_checkpoint(run_dir: str) -> tuple[int, bool] | None:
    """(epoch, whether it holds the replay buffers) of the latest complete checkpoint, if any."""
    if not os.path.isdir(checkpoint_dir(run_dir)):
        return None
    mngr = checkpoint.manager(run_dir, read_only=True)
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
    metrics = os.path.join(run_dir, "metrics.csv")
    if not os.path.exists(metrics):
        return 0, None
    return int(pd.read_csv(metrics, usecols=["epoch"])["epoch"].nunique()), None


def epochs_done(run_dir: str) -> int:
    return progress(run_dir)[0]


def parse_env(env: str, args, done: int | None = None):
    """One environment's trainer options, validated: (run dir, parsed options, config, agents).
    `done`: the epochs its run directory holds, where the caller has read them already."""
    run_dir = os.path.join(args.out, env)
    argv = run_args(env, args) + ["--out", run_dir]
    if done is None:
        done = epochs_done(run_dir)
    if done and not cli.options_among(args.extra, {"--buffer-size"}):
        # The buffer's default follows --steps: a run lengthened keeps its own, as `jtroac.train --resume` does.
        argv += ["--buffer-size", str(cli.saved_run(run_dir)["config"]["buffer_size"])]
    parsed = cli.parse(argv)
    # The time limit is this script's, not the run's, and a run stopped by it continues when the script runs again.
    cli.check_time_limit(args.time_limit, parsed.checkpoint_buffer, continued="by running this script again")
    if parsed.checkpoint_every < 1:  # an invocation continues where the last one's checkpoint left off
        raise cli.UsageError(f"--checkpoint-every must be >= 1 here (runs continue from checkpoints), "
                             f"got {parsed.checkpoint_every}")
    return run_dir, parsed, cli.config(parsed), cli.agents(parsed)


def run_env(env: str, args, deadline: float | None) -> bool:
    """Trains (or resumes) one environment; True when it has finished all its epochs."""
    done, with_buffers = progress(os.path.join(args.out, env))
    run_dir, parsed, config, agents = parse_env(env, args, done)
    if done:  # a finished run counts only if it is the run asked for
        cli.check_resumable(run_dir, config, agents)
    if done >= config.num_epochs:
        print(f"{env}: done ({done} epochs)", flush=True)
        return True
    # An unfinished run that cannot continue exactly is refused every time: its metrics are
    # never overwritten by a run started afresh.
    if done and with_buffers is None:
        raise ResumeError(f"{run_dir} logged {done} of {config.num_epochs} epochs but holds no complete checkpoint "
                          "(it stopped before its first, or came back without them): remove it to train it again, "
                          "or bring back its checkpoints")
    if done and not with_buffers:
        raise ResumeError(f"{run_dir} stopped after epoch {done} of {config.num_epochs}, and its checkpoints were "
                          "saved with --no-checkpoint-buffer, so it cannot continue exactly: remove it to train it "
                          "again")
    print(f"{env}: {'resuming after epoch ' + str(done) if done else 'starting'}", flush=True)
    train(config, agents, run_dir=run_dir, checkpoint_every=parsed.checkpoint_every,
          checkpoint_buffer=parsed.checkpoint_buffer, resume=bool(done), time_limit_s=deadline,
          log=lambda line: print(f"  {env}: {line}", flush=True), extra={"args": vars(parsed)})
    return epochs_done(run_dir) >= config.num_epochs


def run_device(run_dir: str) -> str:
    """The device (and date) config.json recorded; older runs recorded device names only."""
    with open(os.path.join(run_dir, "config.json")) as f:
        saved = json.load(f)
    device = saved.get("device_kind") or ", ".join(saved["devices"])
    return f"{device}, {saved['date']}" if "date" in saved else device


def summary_table(run_dir: str) -> str:
    """Per algorithm: final evaluation return (mean, std over seeds), and over the whole of
    training: boundary fraction, discontinuity cost, TROAC's fallback rate; wall-clock time."""
    metrics = read_metrics(run_dir)
    device = run_device(run_dir)
    final = metrics[metrics["epoch"] == metrics["epoch"].max()]
    wall = metrics.groupby("epoch")["epoch_seconds"].first().sum() + metrics["compile_seconds"].iloc[-1]
    lines = [
        "| algorithm | final eval return | boundary fraction | discontinuity cost | fallback rate |",
        "|---|---|---|---|---|",
    ]
    for group, rows in metrics.groupby("group", sort=False):
        ret = final[final["group"] == group]["eval_return"]
        weights = rows["exploration_steps"]
        mean = lambda col: np.average(rows[col].fillna(0), weights=weights) if weights.sum() else float("nan")
        fallback = f"{mean('fallback_fraction'):.4f}" if group.startswith("troac") else "-"
        spread = f"{ret.mean():.1f} +- {ret.std():.1f}" if len(ret) > 1 else f"{ret.mean():.1f} (one seed)"
        lines.append(f"| {group} | {spread} | {mean('boundary_fraction'):.3f} | "
                     f"{mean('discontinuity_cost'):.3f} | {fallback} |")
    steps = int(metrics["env_steps"].max())
    seeds = metrics["seed"].nunique()
    lines.append("")
    lines.append(f"{steps} env steps per agent, {seeds} seed{'s' * (seeds != 1)}; wall-clock {wall / 60:.1f} min "
                 f"for all agents of this environment (the last invocation's compile time included once) on {device}.")
    minutes = paper_length_minutes(metrics)
    if minutes is not None:
        lines.append(f"At the steady rate of these epochs, the paper's {PAPER_STEPS:,} env steps per agent would take "
                     f"{minutes:.1f} min, evaluation and compilation included (an extrapolation, not a run).")
    return "\n".join(lines)


PAPER_STEPS = 1_500_000


def paper_length_minutes(metrics) -> float | None:
    """Wall-clock minutes of the same run at the paper's length: the mean time (training and
    evaluation) of the epochs after the first, which holds the warm-up and so is cheaper, for
    every epoch, plus one compilation. None with a single epoch (no steady one)."""
    seconds = metrics.groupby("epoch")["epoch_seconds"].first()
    if len(seconds) < 2:
        return None
    steps_per_epoch = metrics["env_steps"].max() / (metrics["epoch"].max() + 1)
    return (PAPER_STEPS / steps_per_epoch * seconds.iloc[1:].mean() + metrics["compile_seconds"].iloc[-1]) / 60


def write_results(args, envs: list[str]) -> str:
    run_dirs = [os.path.join(args.out, env) for env in envs]
    figures = os.path.join(args.out, "figures")
    paths = plot_all(run_dirs, figures)
    docs = os.path.dirname(os.path.abspath(args.results))
    os.makedirs(os.path.join(docs, "figures"), exist_ok=True)
    for path in paths:
        copy = os.path.join(docs, "figures", os.path.basename(path))
        if not os.path.exists(copy) or not os.path.samefile(path, copy):  # --results beside --out: already there
            shutil.copy(path, copy)
    sections = [
        "# Results",
        "",
        f"Generated by `python experiments/reproduce.py {' '.join(sys.argv[1:])}` on "
        f"{datetime.date.today().isoformat()}; figures in `figures/`.",
        "",
    ]
    for env, run_dir in zip(envs, run_dirs):
        sections += [f"## {env}", "", summary_table(run_dir), "",
                     f"![returns](figures/returns.png) ![actions](figures/actions-{env}.png)", ""]
    with open(args.results, "w") as f:
        f.write("\n".join(sections))
    return args.results


# The trainer's options this script sets for every environment's run.
OWN_TRAINER_OPTIONS = ("--algo", "--env", "--out", "--resume")


def check_options(args, envs: list[str]):
    """This script's own options, and the trainer options it passes on, validated."""
    if not envs:
        raise cli.UsageError(f"--envs needs at least one environment, got {args.envs!r}")
    for i, env in enumerate(envs):
        if env in envs[:i]:
            raise cli.UsageError(f"--envs lists {env} twice: {args.envs!r}")
    if args.time_limit is not None and not args.time_limit > 0:
        raise cli.UsageError(f"--time-limit must be > 0 seconds, got {args.time_limit}")
    if os.path.isdir(args.results):
        raise cli.UsageError(f"--results {args.results} is a directory: give the markdown file to write")
    own = cli.options_among(args.extra, OWN_TRAINER_OPTIONS)
    if own:
        raise cli.UsageError(f"{own[0]} is this script's to set for each environment's run "
                             f"({', '.join(OWN_TRAINER_OPTIONS)}); use --envs and --out")


def check(args, envs: list[str]) -> int:
    """The options of every environment's run, validated as the trainer would (before a GPU lease)."""
    for env in envs:
        try:
            _, _, config, agents = parse_env(env, args)
        except cli.UsageError as error:
            print(f"error: {env}: {error}", file=sys.stderr)
            return 2
        print(f"{env}: {len(agents)} agents x {config.num_envs} envs, {config.num_epochs} epochs of "
              f"{config.epoch_steps} env steps, physics {config.physics}")
    return 0


def parse_args(argv=None):
    """This script's options; the rest (args.extra) go to every environment's trainer."""
    # No abbreviations: --seed and --env must reach the trainer (or be refused), not be read as --seeds, --envs.
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    parser.add_argument("--envs", default="hopper,halfcheetah,ant")
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--epoch-steps", type=int, default=30_000)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--physics", default="brax")
    parser.add_argument("--out", default="runs/reproduce")
    parser.add_argument("--results", default="docs/results.md")
    parser.add_argument("--time-limit", type=float, default=None, help="seconds per invocation, then stop cleanly")
    parser.add_argument("--check", action="store_true", help="validate every environment's options, train nothing")
    args, args.extra = parser.parse_known_args(argv)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    envs = [e.strip() for e in args.envs.split(",") if e.strip()]
    try:
        check_options(args, envs)
    except cli.UsageError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.check:
        return check(args, envs)
    start = datetime.datetime.now()
    limit = cli.time_limit_s(args.time_limit)
    finished = []
    for env in envs:
        left = None if limit is None else limit - (datetime.datetime.now() - start).total_seconds()
        if left is not None and left <= 0:
            break
        try:
            finished.append(run_env(env, args, left))
        except (cli.UsageError, ResumeError) as error:
            print(f"error: {env}: {error}", file=sys.stderr)
            return 2
        except Diverged as error:
            print(f"error: {env}: {error}", file=sys.stderr)
            return 1
        if not finished[-1]:
            break
    if len(finished) == len(envs) and all(finished):
        print(f"wrote {write_results(args, envs)}")
        return 0
    print("not finished: run the same command again to continue")
    return 3


if __name__ == "__main__":
    raise SystemExit(main())
