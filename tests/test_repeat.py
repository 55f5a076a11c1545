"""experiments/repeat.py: two runs of one config compared bit for bit."""

import json
import shutil

import numpy as np
import pandas as pd
import pytest
import repeat

TINY = ["--algo", "sac,troac", "--env", "pendulum", "--steps", "300", "--epoch-steps", "150", "--warmup", "100",
        "--hidden", "8", "8", "--batch-size", "8", "--episode-length", "40", "--eval-episodes", "2",
        "--checkpoint-every", "0"]


@pytest.fixture(scope="module")
def repeated(tmp_path_factory):
    out = tmp_path_factory.mktemp("repeat")
    assert repeat.main(["--out", str(out), "--", *TINY]) == 0
    return out


def test_two_cpu_runs_of_one_config_are_identical(repeated, capsys):
    result = json.loads((repeated / "repeat.json").read_text())
    assert result["same"] and result["rows"] == 2 * 2  # 2 epochs x 2 agents
    assert result["columns"] == result["histograms"] == [] and result["first_difference"] is None
    assert result["train_args"] == TINY


def test_a_difference_is_found_and_located(repeated, tmp_path):
    changed = tmp_path / "changed"
    shutil.copytree(repeated / "run-2", changed)
    metrics = pd.read_csv(changed / "metrics.csv")
    metrics.loc[3, "critic_loss"] += 1e-6  # the last row: epoch 1, the second agent
    metrics.to_csv(changed / "metrics.csv", index=False)
    histograms = dict(np.load(changed / "histograms.npz"))
    histograms["action_histogram"] = histograms["action_histogram"] + 1
    np.savez(changed / "histograms.npz", **histograms)

    result = repeat.differences(str(repeated / "run-1"), str(changed))
    assert not result["same"]
    assert result["columns"] == ["critic_loss"] and result["histograms"] == ["action_histogram"]
    first = result["first_difference"]
    assert (first["epoch"], first["agent"], first["column"]) == (1, metrics.loc[3, "agent"], "critic_loss")
    assert first["values"][1] - first["values"][0] == pytest.approx(1e-6)
    assert "first at epoch 1" in repeat.summary(result) and "action_histogram" in repeat.summary(result)


def test_timings_are_not_compared(repeated, tmp_path):
    changed = tmp_path / "changed"
    shutil.copytree(repeated / "run-2", changed)
    metrics = pd.read_csv(changed / "metrics.csv")
    metrics["epoch_seconds"] *= 2
    metrics.to_csv(changed / "metrics.csv", index=False)
    assert repeat.differences(str(repeated / "run-1"), str(changed))["same"]


def test_bad_trainer_options_are_refused_before_any_run(tmp_path, capsys):
    assert repeat.main(["--out", str(tmp_path), "--check", "--", *TINY, "--K", "-1"]) == 2
    assert "--K" in capsys.readouterr().err
    assert not (tmp_path / "run-1").exists()
    with pytest.raises(SystemExit):
        repeat.main(["--out", str(tmp_path), "--", *TINY, "--out", str(tmp_path / "elsewhere")])
    assert repeat.main(["--out", str(tmp_path), "--check", "--", *TINY]) == 0
