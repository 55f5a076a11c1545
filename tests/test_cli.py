"""The command line: a complete run directory, and one-line errors for bad options."""

import datetime
import json
import os

import jax
import numpy as np
import pandas as pd
import pytest

from jtroac import cli
from jtroac.train import main

TINY = [
    "--env", "pendulum", "--steps", "300", "--epoch-steps", "150", "--warmup", "100",
    "--hidden", "16", "16", "--batch-size", "16", "--episode-length", "40", "--eval-episodes", "2",
]


def test_cli_writes_a_complete_run_directory(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    # read only when the backend starts (already, here): the manifest must record it all the same
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_deterministic_ops=true")
    assert main(["--algo", "sac", "troac", "--seeds", "2", "--K", "3", "--matmul-precision", "highest",
                 "--out", str(out), *TINY]) == 0
    progress = capsys.readouterr().out
    assert "epoch 2/2" in progress and "env steps/s" in progress
    # it ends saying where it wrote, and how to evaluate, plot and continue the run
    assert progress.rstrip().endswith(f"wrote {out}\n  evaluate: python -m jtroac.evaluate {out}\n"
                                      f"  plot:     python -m jtroac.plot {out}\n"
                                      f"  continue: python -m jtroac.train --resume {out} --steps N (more than now)")

    manifest = json.loads((out / "config.json").read_text())
    assert manifest["config"]["env"] == "pendulum"
    assert manifest["config"]["matmul_precision"] == "highest"
    assert [a["name"] for a in manifest["agents"]] == ["sac-seed0", "sac-seed1", "troac-seed0", "troac-seed1"]
    assert manifest["agents"][0]["hparams"]["delta"] == 0.0
    assert manifest["agents"][2]["hparams"]["max_backtracks"] == 3
    assert manifest["device_kind"] == jax.devices()[0].device_kind  # "cpu" here, "NVIDIA H200" there
    assert manifest["date"] == datetime.datetime.now(datetime.timezone.utc).date().isoformat()
    assert manifest["xla_flags"] == "--xla_gpu_deterministic_ops=true"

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
        (["--env", "cartpole"], "--env must be one of hopper, halfcheetah, ant, walker2d, humanoid, Hopper-v5, "
                                "HalfCheetah-v5, Ant-v5, Walker2d-v5, pendulum"),
        (["--algo", "ddpg"], "--algo must be one or more of sac, oac, troac"),
        (["--alpha", "1.5"], "--alpha must be in (0, 1)"),
        (["--alpha", "0"], "--alpha must be in (0, 1)"),
        (["--K", "-1"], "--K must be an integer >= 0"),
        (["--delta", "-2"], "--delta must be a finite number >= 0"),
        (["--lr", "inf"], "--lr must be a finite number > 0, got inf"),
        (["--beta-ub", "nan"], "--beta-ub must be a finite number, got nan"),
        (["--reward-scale", "nan"], "--reward-scale must be a finite number > 0, got nan"),
        (["--reward-scale", "0"], "--reward-scale must be a finite number > 0, got 0"),
        (["--physics", "fast"], "--physics fast sets MJX's solver, and pendulum has none: only --physics brax"),
        (["--utd", "inf"], "--utd must be a finite number > 0, got inf"),
        (["--steps", "50", "--warmup", "100"], "--steps must be at least --warmup (100)"),
        (["--num-envs", "1", "--utd", "0.5"], "--num-envs * --utd must be a whole number"),
        (["--steps", "1000", "--epoch-steps", "300"], "--steps must be a multiple of --epoch-steps (300)"),
        (["--physics", "slow"], "--physics must be one of brax, fast"),
        (["--time-limit", "60", "--no-checkpoint-buffer"], "--time-limit stops a run to be continued with --resume"),
        (["--gamma", "0.9999999", "0.99999999"], "--gamma lists values that name one agent (0.9999999 and 0.99999999 "
                                              "both print as 1)"),
        (["--algo", "sac", "oac", "--delta", "5", "5"], "--delta lists values that name one agent (5.0 and 5.0"),
        (["--seed", "-1"], "--seed must be in [0, 2**32 - --seeds] (seeds are 32-bit PRNG keys), got --seed -1 with --seeds 1"),
        (["--seed", "4294967295", "--seeds", "2"], "--seed must be in [0, 2**32 - --seeds]"),
        (["--K", "1001"], "--K must be at most 1000"),
        (["--steps", "4294967600", "--epoch-steps", "4294967600"], "--steps must be below 2**31"),
        (["--out", ""], "--out must name a directory, got ''"),
        # values that pass as given, but not as the device holds them (float32)
        (["--alpha", "0.99999999"], "--alpha must be in (0, 1) (the backtracking coefficient), got 0.99999999, "
                                    "which float32 (the device's precision) holds as 1"),
        (["--lr", "1e-46"], "--lr must be a finite number > 0, got 1e-46, which float32 (the device's precision) "
                            "holds as 0"),
        (["--tau", "1e-40"], "holds as 0"),  # a subnormal, which GPUs flush to zero
        (["--delta", "1e39"], "--delta must be a finite number >= 0 (0 is SAC's exploration), got 1e+39, which "
                              "float32 (the device's precision) holds as inf"),
        (["--steps", "-5"], "--steps must be > 0, got -5"),
        (["--episode-length", "3000000000"], "--episode-length must be below 2**31 (the trainer counts in int32)"),
        (["--buffer-size", "3000000000"], "--buffer-size must be below 2**31"),
        (["--batch-size", "2147483648"], "--batch-size must be below 2**31"),
        (["--critics", "1"], "--critics must be an integer in [2, 64] (an ensemble needs two members to disagree), got 1"),
        (["--targets", "own"], "--targets must be one or more of shared, independent, got 'own'"),
        (["--delta-rule", "fixed", "grow"], "--delta-rule must be one or more of fixed, adaptive, got 'grow'"),
        (["--delta-rule", "adaptive", "--delta-min", "50", "--delta-max", "10"],
         "--delta-min (50) must not exceed --delta-max (10)"),
        (["--delta-shrink", "0"], "--delta-shrink must be in (0, 1), got 0"),
    ],
)
def test_bad_options_give_one_line_errors(options, fragment, capsys, tmp_path):
    args = ["--env", "pendulum", "--steps", "300", "--epoch-steps", "150", "--warmup", "100", "--out", str(tmp_path / "r")]
    assert main(args + options) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and fragment in err
    assert len(err.splitlines()) == 1
    assert not os.path.exists(tmp_path / "r")


@pytest.mark.parametrize("options", [["--delta", "abc"], ["--delta", "5,,6"], ["--K", "2.5"], ["--steps", "many"]])
def test_a_value_of_the_wrong_type_is_refused_by_the_parser_in_one_line(options, capsys):
    assert main(["--env", "pendulum", *options]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: Error parsing {options[0]}: ") and len(err.splitlines()) == 1, err
    assert err.endswith("(python -m jtroac.train --help lists the options)")


def test_an_unknown_option_is_named_in_one_line_by_every_command(capsys):
    from jtroac import evaluate, export, plot, render

    for module, prog, given in ((evaluate, "evaluate", []), (export, "export", ["--out", "x"]), (plot, "plot", []),
                                (render, "render", ["--out", "x.mp4"])):
        assert module.main(["RUN", *given, "--foo", "3"]) == 2
        assert capsys.readouterr().err.strip() == (
            f"error: Unrecognized options: --foo, 3 (python -m jtroac.{prog} --help lists the options)")
    assert main(["--foo", "3"]) == 2
    assert capsys.readouterr().err.strip().startswith("error: Unrecognized options: --foo, 3")


def test_help_still_prints_and_exits_0(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0 and "--algo" in capsys.readouterr().out


def test_a_sac_agent_ignores_a_delta_grid(tmp_path):
    from jtroac.cli import agents, parse

    names = [a.name for a in agents(parse(["--algo", "sac", "oac", "--delta", "5", "10", "--seeds", "2"]))]
    assert names == ["sac-seed0", "sac-seed1", "oac-delta5-seed0", "oac-delta5-seed1", "oac-delta10-seed0", "oac-delta10-seed1"]


# 100-step epochs and 200 warm-up steps: epoch 0 takes no gradient step, so no losses
WARMUP_EPOCH = ["--env", "pendulum", "--steps", "400", "--epoch-steps", "100", "--warmup", "200", "--hidden", "8",
                "8", "--batch-size", "8", "--eval-episodes", "2", "--checkpoint-every", "0"]


@pytest.fixture(scope="module")
def run_without_checkpoints(tmp_path_factory):
    out = tmp_path_factory.mktemp("warmup") / "r"
    # --time-limit inf is no limit: it needs no checkpoint buffers, and leaves no checkpoint
    assert main(WARMUP_EPOCH + ["--out", str(out), "--time-limit", "inf", "--no-checkpoint-buffer"]) == 0
    return out


def test_epochs_of_warmup_only_are_not_mistaken_for_divergence(run_without_checkpoints):
    metrics = pd.read_csv(run_without_checkpoints / "metrics.csv")
    assert metrics["gradient_steps"].tolist() == [0, 1, 100, 100]  # learning from t = 199
    assert not (run_without_checkpoints / "checkpoints").exists()  # --checkpoint-every 0, an infinite limit: none


def test_a_finished_run_without_checkpoints_is_neither_overwritten_nor_resumed(run_without_checkpoints, capsys):
    before = (run_without_checkpoints / "metrics.csv").read_text()
    capsys.readouterr()
    assert main(WARMUP_EPOCH + ["--out", str(run_without_checkpoints), "--seed", "3"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: --out {run_without_checkpoints} already holds a run (its metrics.csv): choose another --out, "
        "or delete it")
    assert main(["--resume", str(run_without_checkpoints), "--steps", "800"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: --resume {run_without_checkpoints}: the run saved no checkpoint (it ran with --checkpoint-every 0), so it "
        "cannot continue")
    from jtroac.evaluate import main as evaluate_main

    assert evaluate_main([str(run_without_checkpoints)]) == 2  # nor evaluated, with the same reason
    assert capsys.readouterr().err.strip() == (
        f"error: RUN_DIR {run_without_checkpoints}: no checkpoint in {run_without_checkpoints / 'checkpoints'} (the "
        "run saved none: it was trained with --checkpoint-every 0, or stopped before its first)")
    assert (run_without_checkpoints / "metrics.csv").read_text() == before
    assert not (run_without_checkpoints / "checkpoints").exists()


@pytest.mark.parametrize(
    "content, reason",
    [("{not json", "config.json cannot be read"),
     ('{"config": {}, "agents": [{"name": "sac-seed0"}]}', "config.json was not written by python -m jtroac.train")],
)
def test_resume_of_an_unreadable_config_json_is_a_one_line_error(tmp_path, capsys, content, reason):
    (tmp_path / "config.json").write_text(content)
    assert main(["--resume", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"error: --resume {tmp_path}: {reason}")


def test_k_max_is_troacs_largest_k_and_ignores_a_k_only_sac_and_oac_are_given():
    assert cli.config(cli.parse(["--algo", "sac", "oac", "troac", "--K", "3", "7"])).k_max == 7
    default = cli.config(cli.parse(["--algo", "sac", "oac"])).k_max
    assert cli.config(cli.parse(["--algo", "sac", "oac", "--K", "3", "7"])).k_max == default


def test_a_new_run_refuses_a_directory_that_holds_checkpoints(tmp_path, capsys):
    args = ["--env", "pendulum", "--steps", "200", "--warmup", "100", "--hidden", "8", "8", "--batch-size", "8",
            "--eval-episodes", "2", "--checkpoint-every", "1", "--out", str(tmp_path / "r")]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args + ["--seed", "7"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "already holds a run with checkpoints" in err and "--resume" in err


def test_an_out_that_is_a_file_or_below_one_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    for out in (tmp_path / "file", tmp_path / "file" / "run"):
        assert main(["--env", "pendulum", "--steps", "200", "--warmup", "100", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert err == f"error: --out {out}: {tmp_path / 'file'} is a file, not a directory"


def test_an_empty_algorithm_list_is_a_one_line_error(capsys):
    assert main(["--algo", "--env", "pendulum", "--steps", "200", "--warmup", "100"]) == 2
    assert capsys.readouterr().err.strip() == "error: --algo needs at least one of sac, oac, troac"


def test_a_short_run_can_be_lengthened_and_a_time_limit_always_leaves_a_checkpoint(tmp_path, capsys):
    from jtroac import checkpoint
    from jtroac.rundir import checkpoint_dir

    run = tmp_path / "r"
    # --epoch-steps defaults to 30 000 and is capped by --steps 200; --checkpoint-every 0, yet the
    # time limit must leave a checkpoint to continue from
    args = ["--env", "pendulum", "--steps", "400", "--epoch-steps", "200", "--warmup", "100", "--hidden", "8", "8",
            "--batch-size", "8", "--eval-episodes", "2", "--checkpoint-every", "0", "--time-limit", "0.001",
            "--out", str(run)]
    assert main(args) == 3  # stopped at the time limit, after epoch 1 of 2
    assert "stopping after epoch 1 at the time limit" in capsys.readouterr().out
    assert checkpoint.latest(checkpoint.manager(checkpoint_dir(run))) == 1
    assert main(["--resume", str(run), "--steps", "600", "--time-limit", "None"]) == 0  # no limit, still 0
    assert sorted(set(pd.read_csv(run / "metrics.csv")["epoch"])) == [0, 1, 2]
    assert checkpoint.latest(checkpoint.manager(checkpoint_dir(run))) == 3  # a resumed run saves its end: found complete
    short = tmp_path / "short"
    assert main(["--env", "pendulum", "--steps", "200", "--warmup", "100", "--hidden", "8", "8", "--batch-size", "8",
                 "--eval-episodes", "2", "--checkpoint-every", "1", "--out", str(short)]) == 0
    assert main(["--resume", str(short), "--steps", "400"]) == 0
    # a time limit passed on the last epoch stops nothing: the run finished
    last = tmp_path / "last"
    assert main(["--env", "pendulum", "--steps", "200", "--warmup", "100", "--hidden", "8", "8", "--batch-size", "8",
                 "--eval-episodes", "2", "--time-limit", "0.001", "--out", str(last)]) == 0
    assert len(pd.read_csv(short / "metrics.csv")) == 2
    capsys.readouterr()
    assert main(["--resume", str(short)]) == 0  # finished: nothing to train, and it says so
    assert f"{short} is already complete: all 2 epochs are done" in capsys.readouterr().out
    assert len(pd.read_csv(short / "metrics.csv")) == 2


def test_several_hosts_need_one_out_directory(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("JAX_COORDINATOR_ADDRESS", "localhost:1234")
    monkeypatch.setenv("JAX_NUM_PROCESSES", "2")
    assert main(["--env", "pendulum", "--steps", "300", "--epoch-steps", "150", "--warmup", "100"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("error: --out is needed when several hosts run (JAX_COORDINATOR_ADDRESS and JAX_NUM_PROCESSES "
                   "are set): give every host the same directory, on a filesystem they share")
    from jtroac import sharding

    assert sharding.check_one_out(given=True) is None


def test_only_the_first_of_several_hosts_writes_the_run_files(monkeypatch, tmp_path):
    from jtroac import loop
    from jtroac.config import Config
    from jtroac.hparams import HParams
    from jtroac.sweep import Agent

    monkeypatch.setattr(loop.jax, "process_index", lambda: 1)  # as on a host other than the first
    config = Config(env="pendulum", total_steps=100, hidden=(8, 8), batch_size=8, buffer_size=200, warmup=50,
                    episode_length=20, epoch_steps=100, eval_episodes=2)
    run_dir = tmp_path / "r"
    rows = loop.train_agents(config, [Agent("sac-seed0", "sac", 0, HParams.create("sac"))], run_dir=str(run_dir),
                              log=lambda line: None)
    assert len(rows) == 1 and not run_dir.exists()


def test_help_answers_without_importing_jax():
    import subprocess
    import sys

    code = ("import sys, contextlib, io\n"
            "from jtroac.train import main\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
            "    main(['--help'])\n"
            "print('jax' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"


def test_mjxs_missing_warp_backend_is_not_announced():
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-c", "import jtroac.envs"], capture_output=True, text=True, check=True)
    assert "Failed to import" not in result.stdout + result.stderr


def test_an_out_holding_files_that_are_not_a_jtroac_run_is_refused(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    args = ["--env", "pendulum", "--steps", "200", "--warmup", "100", "--out", str(out)]
    assert main(args) == 2
    assert capsys.readouterr().err.strip() == (f"error: --out {out} holds files that are not a jtroac run's "
                                               "(notes.txt): choose a new or empty directory")
    (out / "notes.txt").unlink()
    (out / "config.json").write_text('{"model": "someone else\'s"}')
    assert main(args) == 2
    assert "holds files that are not a jtroac run's (config.json)" in capsys.readouterr().err
    assert (out / "config.json").read_text() == '{"model": "someone else\'s"}'


def test_a_new_run_inside_another_runs_directory_is_refused(tmp_path, capsys):
    outer = tmp_path / "outer"
    assert main(["--env", "pendulum", "--steps", "200", "--warmup", "100", "--checkpoint-every", "0",
                 "--out", str(outer)]) == 0
    capsys.readouterr()
    inner = outer / "inner"
    assert main(["--env", "pendulum", "--steps", "200", "--warmup", "100", "--out", str(inner)]) == 2
    assert capsys.readouterr().err.strip() == f"error: --out {inner} lies inside the run in {outer}: choose a directory outside it"
    assert not inner.exists()
    # a config.json above that jtroac did not write is someone else's project, not a run
    (tmp_path / "project").mkdir()
    (tmp_path / "project" / "config.json").write_text('{"model": "someone else\'s"}')
    assert main(["--env", "pendulum", "--steps", "200", "--warmup", "100", "--checkpoint-every", "0",
                 "--out", str(tmp_path / "project" / "run")]) == 0
