"""The agent axis sharded over 4 fake CPU devices gives the same agents as one device, and evaluates on one."""

import os
import subprocess
import sys

import jax
import numpy as np
import pandas as pd
import pytest

from jtroac.evaluate import evaluate_run as evaluate
from jtroac.rundir import learning_metrics

RUN = ["-m", "jtroac.train", "--algo", "sac", "troac", "--seeds", "2", "--env", "pendulum", "--steps", "400",
       "--epoch-steps", "200", "--warmup", "100", "--hidden", "16", "16", "--batch-size", "16",
       "--episode-length", "40", "--eval-episodes", "2", "--checkpoint-every", "0"]


def start(devices: int, *extra):
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}"
    env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
    return subprocess.Popen([sys.executable, *RUN, *extra], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


@pytest.mark.slow
def test_four_devices_train_the_same_agents_as_one(tmp_path):
    # the four-device run checkpoints its end, which evaluate reads back on this process's one device
    four = start(4, "--out", str(tmp_path / "four"), "--checkpoint-every", "2")
    one = start(1, "--out", str(tmp_path / "one"))
    out_four, out_one = four.communicate(timeout=600)[0], one.communicate(timeout=600)[0]
    assert four.returncode == 0, out_four
    assert one.returncode == 0, out_one
    assert "on 4 device(s)" in out_four and "on 1 device(s)" in out_one
    a, b = learning_metrics(tmp_path / "four"), learning_metrics(tmp_path / "one")
    pd.testing.assert_frame_equal(a, b, rtol=1e-4, atol=1e-4)
    assert jax.device_count() == 1
    returns, epochs, _ = evaluate(str(tmp_path / "four"))
    assert epochs == 2 and len(returns) == 4 and all(np.isfinite(r).all() for r in returns.values())


def test_agents_that_do_not_divide_the_devices_are_rejected(tmp_path):
    run = start(4, "--seeds", "3", "--algo", "troac", "--out", str(tmp_path / "r"))
    output = run.communicate(timeout=300)[0]
    assert run.returncode == 2
    assert "error: 3 agents do not divide over 4 devices" in output
