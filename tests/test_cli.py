"""The command line: a complete run directory, and one-line errors for bad options."""

import json
import os

import numpy as np
import pandas as pd
import pytest

from jtroac.train import main

TINY = [
    "--env", "pendulum", "--steps", "300", "--epoch-steps", "150", "--warmup", "100",
    "--hidden", "16", "16", "--batch-size", "16", "--episode-length", "40", "--eval-episodes", "2",
]


def test_cli_writes_a_complete_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["--algo", "sac,troac", "--seeds", "2", "--K", "3", "--out", str(out), *TINY]) == 0
    progress = capsys.readouterr().out
    assert "epoch 2/2" in progress and "env steps/s" in progress

    manifest = json.loads((out / "config.json").read_text())
    assert manifest["config"]["env"] == "pendulum"
    assert [a["name"] for a in manifest["agents"]] == ["sac-seed0", "sac-seed1", "troac-seed0", "troac-seed1"]
    assert manifest["agents"][0]["hparams"]["delta"] == 0.0
    assert manifest["agents"][2]["hparams"]["max_backtracks"] == 3

    metrics = pd.read_csv(out / "metrics.csv")
    assert len(metrics) == 2 * 4  # epochs x agents
    for column in ("eval_return", "train_return", "boundary_fraction", "discontinuity_cost",
                   "fallback_fraction", "ucb_gain", "critic_loss", "temperature", "entropy", "env_steps_per_s"):
        assert column in metrics.columns
    assert np.isfinite(metrics["eval_return"]).all()

    hist = np.load(out / "histograms.npz")
    assert hist["action_histogram"].shape == (2, 4, 1, 41)
    assert hist["j_histogram"].shape == (2, 4, 3 + 2)
    assert hist["bin_edges"].shape == (42,)
    # every exploration action lands in one bin; the first epoch explores after warm-up only
    np.testing.assert_array_equal(hist["action_histogram"][0].sum(-1)[:, 0], 150 - 100)
    assert list(hist["agents"]) == [a["name"] for a in manifest["agents"]]


@pytest.mark.parametrize(
    "options, fragment",
    [
        (["--env", "cartpole"], "--env must be one of hopper, halfcheetah, ant, walker2d, humanoid, pendulum"),
        (["--algo", "ddpg"], "--algo must be one or more of sac, oac, troac"),
        (["--alpha", "1.5"], "--alpha must be in (0, 1)"),
        (["--alpha", "0"], "--alpha must be in (0, 1)"),
        (["--K", "-1"], "--K must be an integer >= 0"),
        (["--delta", "-2"], "--delta must be >= 0"),
        (["--steps", "50", "--warmup", "100"], "--steps must be at least --warmup (100)"),
        (["--num-envs", "1", "--utd", "0.5"], "--num-envs * --utd must be a whole number"),
        (["--steps", "1000", "--epoch-steps", "300"], "--steps must be a multiple of --epoch-steps (300)"),
        (["--physics", "slow"], "--physics must be one of brax, fast"),
        (["--delta", "abc"], "--delta takes float values separated by commas"),
    ],
)
def test_bad_options_give_one_line_errors(options, fragment, capsys, tmp_path):
    args = ["--env", "pendulum", "--steps", "300", "--epoch-steps", "150", "--warmup", "100", "--out", str(tmp_path / "r")]
    assert main(args + options) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and fragment in err
    assert len(err.splitlines()) == 1
    assert not os.path.exists(tmp_path / "r")


def test_a_sac_agent_ignores_a_delta_grid(tmp_path):
    from jtroac.cli import agents, parse

    names = [a.name for a in agents(parse(["--algo", "sac,oac", "--delta", "5,10", "--seeds", "2"]))]
    assert names == ["sac-seed0", "sac-seed1", "oac-delta5-seed0", "oac-delta5-seed1", "oac-delta10-seed0", "oac-delta10-seed1"]
