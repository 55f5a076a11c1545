"""MJX environments train past warm-up with SAC, OAC and TROAC (three vmapped agents).

MJX compiles slowly on a CPU (one to two minutes of CPU per environment), so each environment
runs as one CLI process, with XLA's CPU backend optimisations lowered: that cuts compile time,
and these runs are 40 steps long. tests/conftest.py starts the processes when the session
starts and runs these tests last, so the compiles overlap the rest of the suite. The default
suite runs hopper and ant (the paper's first environment and its one with the most contacts and
action dimensions), one process per core, which keeps the suite under 10 minutes on two cores;
JTROAC_TEST_ALL_MJX=1 adds halfcheetah, walker2d and humanoid (about three minutes more).
"""

import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from conftest import FAST_COMPILE
from jtroac.envs import MJX_ENVS

SMOKE_ENVS = MJX_ENVS if os.environ.get("JTROAC_TEST_ALL_MJX") == "1" else ("hopper", "ant")

STEPS, WARMUP = 40, 20


def start_runs(root):
    """Starts one training process per MJX environment; returns {env: (process, run dir, log)}."""
    env_vars = {**os.environ, "XLA_FLAGS": FAST_COMPILE, "PYTHONUNBUFFERED": "1"}
    started = {}
    for name in SMOKE_ENVS:
        out = root / name
        cmd = [
            sys.executable, "-m", "jtroac.train", "--algo", "sac,oac,troac", "--env", name,
            "--steps", str(STEPS), "--epoch-steps", str(STEPS), "--warmup", str(WARMUP),
            "--hidden", "16", "16", "--batch-size", "16", "--episode-length", "10", "--eval-episodes", "2",
            "--out", str(out),
        ]
        log = open(root / f"{name}.log", "w")
        started[name] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env_vars), out, log)
    return started


@pytest.mark.slow
@pytest.mark.parametrize("name", SMOKE_ENVS)
def test_mjx_env_trains_past_warmup_with_each_algorithm(mjx_smoke_runs, name):
    process, out, log = mjx_smoke_runs[name]
    code = process.wait(timeout=900)
    log.flush()
    assert code == 0, (out.parent / f"{name}.log").read_text()[-3000:]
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
