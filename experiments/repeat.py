"""Train one config twice and say whether the two runs agree bit for bit: where a device breaks
the reproducibility the README promises.

    python experiments/repeat.py --out DIR [--deterministic-ops] -- --algo sac --env hopper --num-envs 16 ...

Each run is a process of its own (`python -m jtroac.train ARGS --out DIR/run-1`, then `run-2`)
that compiles its own programs, as a user's two runs do. The comparison covers every learning
column of metrics.csv (all but the timings) and every array of histograms.npz. It prints whether
they agree and, if not, the first epoch, agent and column that differ and which columns and
histograms do; a run that fails where the other does not (a NaN, say) is a difference too.
DIR/repeat.json keeps the same; another invocation with the same DIR trains both runs again.
`--deterministic-ops` adds `--xla_gpu_deterministic_ops=true` to both runs' XLA_FLAGS
(deterministic GPU scatter-adds and reductions, at some cost in speed).
Exit 0 whether or not the runs agree (a difference is a finding), 1 when both runs fail, 2 for
bad options.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd

import jtroac

DETERMINISTIC_OPS = "--xla_gpu_deterministic_ops=true"


def same_array(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")  # a NaN in both runs agrees


def plain(value):
    """A metrics.csv cell as JSON writes it: a Python number or string, NaN as "nan"."""
    value = value.item() if hasattr(value, "item") else value
    return "nan" if isinstance(value, float) and value != value else value


def differences(first: str, second: str) -> dict:
    """What differs between two run directories of one config: `same` (bool), `rows`, and where
    they differ: `first_difference` (epoch, agent, column and both values), `columns` and
    `histograms` (names)."""
    a, b = jtroac.learning_metrics(first), jtroac.learning_metrics(second)
    if list(a.columns) != list(b.columns) or len(a) != len(b):  # a finding too, if one the comparison cannot locate
        return {"same": False, "rows": len(a), "rows_of_the_second": len(b), "first_difference": None,
                "columns": sorted(set(a.columns) ^ set(b.columns)), "histograms": []}
    unequal = pd.DataFrame({c: ~((a[c] == b[c]) | (a[c].isna() & b[c].isna())) for c in a.columns})
    columns = [c for c in a.columns if unequal[c].any()]
    first_difference = None
    if columns:
        row = int(np.flatnonzero(unequal.any(axis=1).to_numpy())[0])
        column = next(c for c in a.columns if unequal[c].iloc[row])
        first_difference = {"epoch": int(a["epoch"].iloc[row]), "agent": str(a["agent"].iloc[row]),
                            "column": column, "values": [plain(a[column].iloc[row]), plain(b[column].iloc[row])]}
    with np.load(os.path.join(first, "histograms.npz")) as ha, np.load(os.path.join(second, "histograms.npz")) as hb:
        names = sorted(set(ha.files) | set(hb.files))
        histograms = [k for k in names if k not in ha.files or k not in hb.files or not same_array(ha[k], hb[k])]
    return {"same": not columns and not histograms, "rows": len(a), "first_difference": first_difference,
            "columns": columns, "histograms": histograms}


def options_among(argv, options) -> list[str]:
    """Which of `options` argv gives (`--option VALUE` or `--option=VALUE`), in argv's order."""
    return [name for name in (arg.split("=", 1)[0] for arg in argv) if name in options]


def summary(result: dict) -> str:
    if result["same"]:
        return f"identical: {result['rows']} rows of metrics.csv (all but the timings) and every histogram"
    lines = ["differ:"]
    if "rows_of_the_second" in result:
        lines.append(f"  metrics.csv holds {result['rows']} rows in one run, {result['rows_of_the_second']} in the "
                     "other")
    if result.get("failed"):
        lines.append(f"  only {result['failed']} failed (exit codes {result['returncodes']})")
    if result.get("first_difference"):
        d = result["first_difference"]
        lines.append(f"  first at epoch {d['epoch'] + 1} (metrics.csv epoch {d['epoch']}), agent {d['agent']}, {d['column']}: "
                     f"{d['values'][0]!r} against {d['values'][1]!r}")
    if result.get("columns"):  # differing values, or (runs of another shape) columns in one run only
        lines.append(f"  columns: {', '.join(result['columns'])}")
    if result.get("histograms"):
        lines.append(f"  histograms: {', '.join(result['histograms'])}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="directory for run-1, run-2 and repeat.json")
    parser.add_argument("--deterministic-ops", action="store_true", help=f"add {DETERMINISTIC_OPS} to XLA_FLAGS")
    parser.add_argument("--check", action="store_true", help="only validate the trainer's options")
    parser.add_argument("train_args", nargs=argparse.REMAINDER, help="-- then the options of jtroac.train")
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        parser.error(f"unrecognized arguments: {' '.join(unknown)} (the trainer's options go after --)")
    train_args = args.train_args[1:] if args.train_args[:1] == ["--"] else args.train_args
    if options_among(train_args, ("--out", "--resume")):
        parser.error("the trainer's --out and --resume are this script's to set")
    try:  # the trainer's options, validated as the trainer does, before either run
        parsed = jtroac.cli.parse(train_args + ["--out", os.path.join(args.out, "run-1")])
        jtroac.cli.config(parsed, jtroac.cli.agents(parsed))
        if jtroac.cli.time_limit_s(parsed) is not None:
            raise jtroac.ConfigError("--time-limit stops each run after the epoch that ends past it, so two runs "
                                     "would stop at different epochs: repeat.py compares whole runs; drop it")
        jtroac.loop.check_options(parsed.checkpoint_every, None, parsed.checkpoint_buffer)
        jtroac.rundir.check_not_a_file(args.out)
    except jtroac.ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.check:
        return 0
    env = dict(os.environ)
    # Each run compiles its own programs, as two users' runs would: a shared persistent cache
    # would hand the second run the first one's executable and hide what compiling changes.
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    if args.deterministic_ops:
        env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {DETERMINISTIC_OPS}".strip()
    runs = [os.path.join(args.out, f"run-{i}") for i in (1, 2)]
    for run in runs:  # this script's own runs from an earlier try (an invocation cut short): made again
        shutil.rmtree(run, ignore_errors=True)
    codes = [subprocess.run([sys.executable, "-m", "jtroac.train", *train_args, "--out", run], env=env).returncode
             for run in runs]
    if all(codes):
        print(f"error: both runs failed (exit codes {codes}); see their output above", file=sys.stderr)
        return 1
    if any(codes):  # one run stopped (a NaN, say) where the other went on: a difference too
        result = {"same": False, "failed": runs[0] if codes[0] else runs[1], "returncodes": codes}
    else:
        result = differences(*runs)
    result.update(train_args=train_args, xla_flags=env.get("XLA_FLAGS", ""))
    with open(os.path.join(args.out, "repeat.json"), "w") as f:
        json.dump(result, f, indent=2)
    print(summary(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
