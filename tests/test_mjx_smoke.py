"""MJX environments train past warm-up with SAC, OAC and TROAC (three vmapped agents).

MJX compiles slowly on a CPU (one to two minutes of CPU per environment), so each environment
runs as one CLI process, with XLA's CPU backend optimisations lowered: that cuts compile time,
and these runs are 40 steps long. tests/conftest.py starts the processes when the test run
starts (in xdist's controller, when workers run the tests) and runs these tests last, so the
compiles overlap the rest of the suite; the tests wait on the files the runs write. The default
suite runs hopper and ant (the paper's first environment and its one with the most contacts and
action dimensions), one process per core, which keeps the suite under 10 minutes on two cores;
JTROAC_TEST_ALL_MJX=1 adds halfcheetah, walker2d and humanoid (about three minutes more).
"""

import os
import pathlib
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from conftest import FAST_COMPILE, SMOKE_DIR_VAR
from jtroac.config import MJX_ENVS

SMOKE_ENVS = MJX_ENVS if os.environ.get("JTROAC_TEST_ALL_MJX") == "1" else ("hopper", "ant")

STEPS, WARMUP = 40, 20


def start_runs(root):
    """Starts one training process per MJX environment, each writing ROOT/ENV (its run directory),
    ROOT/ENV.log and, when it exits, its exit code to ROOT/ENV.rc; returns the processes. The
    files, not the processes, are what the tests wait on: under pytest-xdist the process that
    started the runs is not the worker that runs their tests."""
    env_vars = {**os.environ, "XLA_FLAGS": FAST_COMPILE, "PYTHONUNBUFFERED": "1"}
    started = []
    for name in SMOKE_ENVS:
        cmd = [
            sys.executable, "-m", "jtroac.train", "--algo", "sac", "oac", "troac", "--env", name,
            "--steps", str(STEPS), "--epoch-steps", str(STEPS), "--warmup", str(WARMUP),
            "--hidden", "16", "16", "--batch-size", "16", "--episode-length", "10", "--eval-episodes", "2",
            "--out", str(root / name),
        ]
        # the exit code written after the log is closed, and renamed into place: a test that
        # sees ENV.rc reads a whole code and a whole log
        shell = 'run=$1; shift; "$@" > "$run.log" 2>&1; echo $? > "$run.rc.tmp"; mv "$run.rc.tmp" "$run.rc"'
        started.append(subprocess.Popen(["bash", "-c", shell, "bash", str(root / name), *cmd], env=env_vars,
                                        start_new_session=True))  # a process group: killed with its child
    return started


def wait_for_exit_code(root, name: str, timeout: float = 900) -> int:
    assert (root / f"{name}.log").exists() or (root / f"{name}.rc").exists(), \
        f"the {name} smoke run was not started (tests/conftest.py starts it with the test run)"
    deadline = time.monotonic() + timeout
    while not (root / f"{name}.rc").exists():
        assert time.monotonic() < deadline, f"the {name} smoke run did not end in {timeout} s"
        time.sleep(1)
    return int((root / f"{name}.rc").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("name", SMOKE_ENVS)
def test_mjx_env_trains_past_warmup_with_each_algorithm(name):
    root = pathlib.Path(os.environ[SMOKE_DIR_VAR])
    code = wait_for_exit_code(root, name)
    assert code == 0, (root / f"{name}.log").read_text()[-3000:]
    out = root / name
    metrics = pd.read_csv(out / "metrics.csv")
    assert list(metrics["algo"]) == ["sac", "oac", "troac"]
    for column in ("eval_return", "train_return", "critic_loss", "actor_loss", "temperature", "entropy",
                   "boundary_fraction", "discontinuity_cost", "ucb_gain"):
        assert np.isfinite(metrics[column]).all(), column
    assert (metrics["gradient_steps"] == STEPS - WARMUP + 1).all()
    assert (metrics["not_improving"] == 0).all()
    hist = np.load(out / "histograms.npz")
    explored = STEPS - WARMUP
    np.testing.assert_array_equal(hist["j_histogram"][0].sum(-1), explored)
    np.testing.assert_array_equal(hist["action_histogram"][0].sum(-1), explored)
