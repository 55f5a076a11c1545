"""experiments/repeat.py: two runs of one config compared bit for bit."""

import json
import os
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest
import repeat  # experiments/ is on the path: conftest.py

TINY = ["--algo", "sac", "troac", "--env", "pendulum", "--steps", "300", "--epoch-steps", "150", "--warmup", "100",
        "--hidden", "8", "8", "--batch-size", "8", "--episode-length", "40", "--eval-episodes", "2",
        "--checkpoint-every", "0"]


@pytest.fixture(scope="module")
def repeated(tmp_path_factory):
    out = tmp_path_factory.mktemp("repeat")
    assert repeat.main(["--out", str(out), "--", *TINY]) == 0
    return out


def copy_of(run, tmp_path, name="changed"):
    return shutil.copytree(run, tmp_path / name)


def test_two_cpu_runs_of_one_config_are_identical(repeated):
    result = json.loads((repeated / "repeat.json").read_text())
    assert result["same"] and result["rows"] == 2 * 2  # 2 epochs x 2 agents
    assert result["columns"] == result["histograms"] == [] and result["first_difference"] is None
    assert result["train_args"] == TINY


def test_the_first_difference_is_found_and_every_differing_column_and_histogram_named(repeated, tmp_path):
    changed = copy_of(repeated / "run-2", tmp_path)
    metrics = pd.read_csv(changed / "metrics.csv")
    metrics.loc[3, "critic_loss"] += 1e-6  # epoch 1, the second agent
    metrics.loc[1, "entropy"] += 1e-6  # epoch 0, the second agent: the first difference
    metrics.to_csv(changed / "metrics.csv", index=False)
    histograms = dict(np.load(changed / "histograms.npz"))
    histograms["action_histogram"] = histograms["action_histogram"] + 1
    histograms["only_here"] = np.zeros(2)
    np.savez(changed / "histograms.npz", **histograms)

    result = repeat.differences(str(repeated / "run-1"), str(changed))
    assert not result["same"]
    assert result["columns"] == ["critic_loss", "entropy"]  # in metrics.csv's order
    assert result["histograms"] == ["action_histogram", "only_here"]
    first = result["first_difference"]
    assert (first["epoch"], first["agent"], first["column"]) == (0, metrics.loc[1, "agent"], "entropy")
    assert first["values"][1] - first["values"][0] == pytest.approx(1e-6)
    # the console's epochs count from 1, metrics.csv's from 0: the summary says both
    assert "first at epoch 1 (metrics.csv epoch 0)" in repeat.summary(result) and "only_here" in repeat.summary(result)


def test_runs_that_logged_different_numbers_of_rows_differ(repeated, tmp_path):
    cut = copy_of(repeated / "run-2", tmp_path)
    metrics = pd.read_csv(cut / "metrics.csv")
    metrics[metrics["epoch"] == 0].to_csv(cut / "metrics.csv", index=False)
    result = repeat.differences(str(repeated / "run-1"), str(cut))
    assert not result["same"] and (result["rows"], result["rows_of_the_second"]) == (4, 2)
    assert "metrics.csv holds 4 rows in one run, 2 in the other" in repeat.summary(result)
    extra = copy_of(repeated / "run-2", tmp_path, "extra")  # as many rows, one column more
    pd.read_csv(extra / "metrics.csv").assign(only_here=0.0).to_csv(extra / "metrics.csv", index=False)
    result = repeat.differences(str(repeated / "run-1"), str(extra))
    assert not result["same"] and "columns: only_here" in repeat.summary(result)


def test_timings_are_not_compared_and_a_nan_in_both_runs_agrees(repeated, tmp_path):
    first, second = copy_of(repeated / "run-1", tmp_path, "first"), copy_of(repeated / "run-2", tmp_path, "second")
    for run in (first, second):
        metrics = pd.read_csv(run / "metrics.csv")
        metrics["epoch_seconds"] *= 2 if run == first else 3
        metrics.loc[0, "temperature"] = np.nan
        metrics.to_csv(run / "metrics.csv", index=False)
    assert repeat.differences(str(first), str(second))["same"]


def test_a_nan_in_one_run_is_a_difference_json_can_keep(repeated, tmp_path):
    changed = copy_of(repeated / "run-2", tmp_path)
    metrics = pd.read_csv(changed / "metrics.csv")
    metrics.loc[0, "critic_loss"] = np.nan
    metrics.to_csv(changed / "metrics.csv", index=False)
    result = repeat.differences(str(repeated / "run-1"), str(changed))
    assert result["first_difference"]["values"][1] == "nan"
    json.dumps(result, allow_nan=False)


def fake_trainer(monkeypatch, source, codes):
    """subprocess.run in repeat.py replaced: each 'run' copies `source` into its --out and exits
    with the next of `codes`; returns the environments the runs got."""
    envs = []

    def run(command, env):
        envs.append(env)
        shutil.copytree(source, command[command.index("--out") + 1])
        return subprocess.CompletedProcess(command, codes[len(envs) - 1])

    monkeypatch.setattr(repeat.subprocess, "run", run)
    return envs


def test_each_run_compiles_its_own_programs_and_deterministic_ops_reach_both(repeated, tmp_path, monkeypatch):
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_something=1")
    envs = fake_trainer(monkeypatch, repeated / "run-1", [0, 0])
    assert repeat.main(["--out", str(tmp_path / "out"), "--deterministic-ops", "--", *TINY]) == 0
    assert len(envs) == 2
    for env in envs:
        assert "JAX_COMPILATION_CACHE_DIR" not in env
        assert env["XLA_FLAGS"] == "--xla_cpu_something=1 " + repeat.DETERMINISTIC_OPS
    result = json.loads((tmp_path / "out" / "repeat.json").read_text())
    assert result["same"] and result["xla_flags"].endswith(repeat.DETERMINISTIC_OPS)


def test_one_run_failing_is_a_difference_and_both_failing_an_error(repeated, tmp_path, monkeypatch, capsys):
    fake_trainer(monkeypatch, repeated / "run-1", [0, 3])
    out = tmp_path / "one"
    assert repeat.main(["--out", str(out), "--", *TINY]) == 0
    result = json.loads((out / "repeat.json").read_text())
    assert not result["same"] and result["failed"] == os.path.join(str(out), "run-2")
    assert result["returncodes"] == [0, 3] and "only" in capsys.readouterr().out

    fake_trainer(monkeypatch, repeated / "run-1", [3, 3])
    assert repeat.main(["--out", str(tmp_path / "both"), "--", *TINY]) == 1
    assert "both runs failed" in capsys.readouterr().err


def test_bad_trainer_options_are_refused_before_any_run(tmp_path, capsys):
    assert repeat.main(["--out", str(tmp_path), "--check", "--", *TINY, "--K", "-1"]) == 2
    assert "--K" in capsys.readouterr().err
    assert not (tmp_path / "run-1").exists()
    for own in (["--out", str(tmp_path / "elsewhere")], [f"--out={tmp_path / 'elsewhere'}"], ["--resume=x"]):
        with pytest.raises(SystemExit):
            repeat.main(["--out", str(tmp_path), "--", *TINY, *own])
    assert repeat.main(["--out", str(tmp_path), "--check", "--", *TINY]) == 0
    capsys.readouterr()
    # a time limit would stop the two runs at different epochs; inf is no limit
    assert repeat.main(["--out", str(tmp_path), "--check", "--", *TINY, "--time-limit", "60"]) == 2
    assert capsys.readouterr().err.strip() == (
        "error: --time-limit stops each run after the epoch that ends past it, so two runs would stop at "
        "different epochs: repeat.py compares whole runs; drop it")
    assert repeat.main(["--out", str(tmp_path), "--check", "--", *TINY, "--time-limit", "inf"]) == 0
    assert repeat.main(["--out", str(tmp_path), "--check", "--", *TINY, "--checkpoint-every", "-1"]) == 2
    assert capsys.readouterr().err.strip() == "error: --checkpoint-every must be an integer >= 0, got -1"
    with pytest.raises(SystemExit):  # the trainer's options before --
        repeat.main(["--out", str(tmp_path), "--check", "--algo", "sac"])
    assert "(the trainer's options go after --)" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    capsys.readouterr()
    assert repeat.main(["--out", str(tmp_path / "file"), "--check", "--", *TINY]) == 2
    assert capsys.readouterr().err.strip() == f"error: --out {tmp_path / 'file'}: {tmp_path / 'file'} is a file, not a directory"


def test_a_second_invocation_on_the_same_directory_trains_both_runs_again(repeated, tmp_path, monkeypatch):
    again = copy_of(repeated, tmp_path, "again")  # as an invocation cut short and started again finds it
    (again / "repeat.json").unlink()
    # The fake trainer's copytree raises if a run's directory from the first try is still there.
    envs = fake_trainer(monkeypatch, repeated / "run-1", [0, 0])
    assert repeat.main(["--out", str(again), "--", *TINY]) == 0
    assert len(envs) == 2 and json.loads((again / "repeat.json").read_text())["same"]
