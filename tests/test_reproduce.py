"""experiments/reproduce.py: resumable across invocations, and its results tables from run records."""

import json
import os
import shutil

import pandas as pd
import pytest

import jtroac
import reproduce  # experiments/ is on the path: conftest.py

DOCS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs")
# The committed records of the reproduction (run directories without their checkpoints).
RECORDS = os.path.join(DOCS, "runs", "2026-12-15-h100-h200-reproduce")
# Their options: reproduce.py counts the records as finished with these, and trains nothing.
RECORDED = ["--steps", "320000", "--epoch-steps", "64000", "--num-envs", "128", "--seeds", "5"]
TINY = ["--warmup", "100", "--hidden", "8", "8", "--batch-size", "8", "--episode-length", "20", "--eval-episodes", "2"]


def one_seed(tmp_path, steps: int = 600) -> list[str]:
    """reproduce.py's options for a tiny pendulum run, one seed, epochs of 200 steps."""
    return ["--envs", "pendulum", "--steps", str(steps), "--epoch-steps", "200", "--seeds", "1", "--num-envs", "1",
            "--out", str(tmp_path / "runs"), "--results", str(tmp_path / "results.md"), *TINY]


def no_training(monkeypatch):
    monkeypatch.setattr(jtroac, "train_agents", lambda *a, **k: pytest.fail("a finished run was trained again"))


def test_reproduce_resumes_across_invocations_and_writes_the_table(tmp_path, monkeypatch):
    common = ["--envs", "pendulum", "--steps", "600", "--epoch-steps", "200", "--seeds", "2", "--num-envs", "1",
              "--out", str(tmp_path / "runs"), "--results", str(tmp_path / "docs" / "results.md"), *TINY]
    assert reproduce.main(common + ["--time-limit", "0.001"]) == 3  # stops after its first epoch
    assert reproduce.epochs_done(str(tmp_path / "runs" / "pendulum")) == 1
    assert reproduce.main(common) == 0
    assert reproduce.epochs_done(str(tmp_path / "runs" / "pendulum")) == 3
    results = (tmp_path / "docs" / "results.md").read_text()
    for algo in ("| sac |", "| oac |", "| troac |"):
        assert algo in results
    assert "the paper's 1,500,000 env steps per agent would take" in results
    assert os.path.exists(tmp_path / "docs" / "figures" / "actions-pendulum.png")
    assert reproduce.main(common) == 0  # a finished environment is skipped, the table rewritten
    reads = []  # deciding that it is finished reads its checkpoints once
    read = jtroac.rundir.latest_checkpoint
    monkeypatch.setattr(jtroac.rundir, "latest_checkpoint", lambda run_dir: reads.append(run_dir) or read(run_dir))
    assert reproduce.run_env("pendulum", reproduce.parse_args(common), None)
    assert reads == [str(tmp_path / "runs" / "pendulum")]
    monkeypatch.undo()
    # a longer --steps continues it and keeps its replay capacity (whose default follows --steps)
    longer = [("800" if arg == "600" else arg) for arg in common]
    assert reproduce.main(longer) == 0
    assert reproduce.epochs_done(str(tmp_path / "runs" / "pendulum")) == 4
    saved = json.loads((tmp_path / "runs" / "pendulum" / "config.json").read_text())
    assert saved["config"]["buffer_size"] == 600 and saved["config"]["total_steps"] == 800
    assert [a["name"] for a in saved["agents"]] == ["sac-seed0", "sac-seed1", "oac-seed0", "oac-seed1",
                                                    "troac-seed0", "troac-seed1"]


def test_paper_length_extrapolates_the_steady_epochs_and_adds_one_compile():
    # Two agents, three epochs of 1000 steps: the first (warm-up) 5 s, then 20 s and 30 s; 60 s compile.
    metrics = pd.DataFrame({"epoch": [0, 0, 1, 1, 2, 2], "env_steps": [1000, 1000, 2000, 2000, 3000, 3000],
                            "epoch_seconds": [5.0, 5.0, 20.0, 20.0, 30.0, 30.0], "compile_seconds": [60.0] * 6})
    # 1.5M / 1000 epochs of 25 s, plus 60 s: 37560 s.
    assert reproduce.paper_length_minutes(metrics) == pytest.approx(37560 / 60)
    assert reproduce.paper_length_minutes(metrics[metrics["epoch"] == 0]) is None


# The tables of the committed records, row by row: IQM over 5 seeds [95 % bootstrap interval]
# of the final return, the area under the curve, and over training the boundary fraction and the
# discontinuity cost; TROAC's fallback rate; then claims with their probability of improvement.
RECORDED_TABLES = {
    "hopper": ["| sac | 2953.5 [1305.4, 3245.9] | 1368.5 [978.1, 1641.5] | 0.117 [0.111, 0.130] | 1.045 [1.002, 1.102] | - |",
               "| troac | 3165.7 [2004.3, 3377.3] | 1664.8 [1253.2, 1967.0] | 0.386 [0.359, 0.400] | 1.696 [1.641, 1.703] "
               "| 0.0021 |",
               "| troac > oac | area under the curve | 0.04 [0.00, 0.24] | refuted |",
               "| troac > sac | final return | 0.60 [0.20, 0.92] | undecided |"],
    "halfcheetah": ["| oac | 4770.5 [2286.7, 7117.3] | 3048.1 [1616.0, 4658.4] | 0.556 [0.524, 0.578] "
                    "| 2.768 [2.665, 2.811] | - |"],
    "ant": ["| sac | 786.3 [594.2, 825.2] | 645.3 [568.7, 706.0] | 0.004 [0.004, 0.005] | 0.729 [0.719, 0.780] | - |"],
}


def test_reproduce_rebuilds_the_tables_of_the_committed_records_without_training(tmp_path, monkeypatch):
    """The committed records hold the GPU runs without their checkpoints: reproduce.py counts
    them as finished (no training) and rebuilds the tables from them, under a heading that says
    the file is generated and by which command."""
    shutil.copytree(RECORDS, tmp_path / "runs")
    no_training(monkeypatch)
    results = tmp_path / "results-tables.md"
    envs = list(RECORDED_TABLES)
    argv = ["--envs", ",".join(envs), *RECORDED, "--out", str(tmp_path / "runs"), "--results", str(results),
            "--no-checkpoint-buffer"]
    assert reproduce.main(argv) == 0
    written = results.read_text()
    heading = written.splitlines()[:3]
    assert heading[0] == "# Results tables (generated)"
    assert heading[2].startswith(f"Generated by `python experiments/reproduce.py {' '.join(argv)}` on ")
    for env, rows in RECORDED_TABLES.items():
        table = written.split(f"## {env}\n")[1].split("![returns]")[0]
        for row in rows:
            assert row in table, (env, row)
        assert "320000 env steps per agent, 5 seeds;" in table
    assert "on NVIDIA H100 80GB HBM3, 2026-12-15; physics brax, MJX's jax implementation." in written.split(
        "## halfcheetah\n")[1]
    assert reproduce.main(argv) == 0  # its own file: written again


# The paper's budget: SAC, OAC and TROAC x 10 seeds, 1.5M env steps, 50 evaluations, one program a task.
FULL_RECORDS = os.path.join(DOCS, "runs", "2026-12-25-h200-reproduce")
FULL = ["--num-envs", "120", "--physics-impl", "warp"]
FULL_TABLES = {
    "hopper": ["| oac | 3534.1 [3450.0, 3569.2] | 3139.3 [2994.9, 3224.9] | 0.442 [0.427, 0.455] | 1.788 [1.777, 1.795] | - |",
               "| troac > sac | area under the curve | 0.85 [0.63, 1.00] | reproduced |",
               "| troac > oac | final return | 0.48 [0.22, 0.76] | undecided |",
               "| troac < oac | discontinuity cost | 1.00 [1.00, 1.00] | reproduced |"],
    "halfcheetah": ["| troac | 12649.0 [12367.5, 12849.0] | 9428.2 [8776.5, 9848.4] | 0.477 [0.464, 0.489] | 2.500 [2.479, 2.528] | 0.0018 |",
                    "| troac > oac | final return | 0.78 [0.54, 0.96] | reproduced |",
                    "| troac > oac | area under the curve | 0.61 [0.34, 0.87] | undecided |",
                    "| troac > sac | final return | 0.92 [0.78, 1.00] | reproduced |"],
}


def test_the_tables_of_the_paper_length_runs_are_rebuilt_from_their_records(tmp_path, monkeypatch):
    for env in FULL_TABLES:
        shutil.copytree(os.path.join(FULL_RECORDS, env), tmp_path / "runs" / env)
    no_training(monkeypatch)
    results = tmp_path / "results.md"
    assert reproduce.main(["--envs", ",".join(FULL_TABLES), *FULL, "--out", str(tmp_path / "runs"),
                           "--results", str(results)]) == 0
    written = results.read_text()
    for env, rows in FULL_TABLES.items():
        table = written.split(f"## {env}\n")[1].split("![returns]")[0]
        for row in rows:
            assert row in table, (env, row)
        assert "1500000 env steps per agent, 10 seeds;" in table and "extrapolation" not in table
        assert "on NVIDIA H200, 2026-12-25; physics brax, MJX's warp implementation." in table


def test_finished_runs_table_together_whichever_implementation_stepped_them(tmp_path, monkeypatch, capsys):
    # hopper ran on MuJoCo Warp; asked with MJX's jax implementation (as ant trains), it counts as done
    shutil.copytree(os.path.join(FULL_RECORDS, "hopper"), tmp_path / "runs" / "hopper")
    no_training(monkeypatch)
    results = tmp_path / "results.md"
    argv = ["--envs", "hopper", "--num-envs", "120", "--physics-impl", "jax", "--out", str(tmp_path / "runs")]
    assert reproduce.main([*argv, "--results", str(results)]) == 0
    assert "hopper: done (50 epochs)" in capsys.readouterr().out
    assert "physics brax, MJX's warp implementation." in results.read_text()
    assert reproduce.main([*argv, "--tau", "0.01", "--results", str(results)]) == 2  # any other difference refuses it
    assert "the config differs from the run's: sac-seed0 --tau 0.005 -> 0.01" in capsys.readouterr().err


def test_reproduce_never_overwrites_a_file_it_did_not_write(tmp_path, monkeypatch, capsys):
    shutil.copytree(os.path.join(RECORDS, "hopper"), tmp_path / "runs" / "hopper")
    no_training(monkeypatch)
    reading = tmp_path / "results.md"  # a hand-written reading, as docs/results.md
    reading.write_text("# Results: what the reproduction shows\n\nWritten by hand.\n")
    argv = ["--envs", "hopper", *RECORDED, "--out", str(tmp_path / "runs"), "--no-checkpoint-buffer"]
    for extra in (["--check"], []):
        assert reproduce.main(argv + ["--results", str(reading)] + extra) == 2
        assert capsys.readouterr().err.strip() == (
            f"error: --results {reading} is a file this script did not write (it lacks the line 'Generated by "
            "`python experiments/reproduce.py ...'): give another file, such as docs/results-tables.md")
    assert reading.read_text() == "# Results: what the reproduction shows\n\nWritten by hand.\n"
    assert reproduce.parse_args([]).results == "docs/results-tables.md"
    assert reproduce.main(argv + ["--results", os.path.join(DOCS, "results.md"), "--check"]) == 2


def test_reproduce_writes_its_results_beside_its_runs(tmp_path, monkeypatch):
    # --results inside --out: the figures it copies beside the table are already there
    shutil.copytree(os.path.join(RECORDS, "hopper"), tmp_path / "runs" / "hopper")
    no_training(monkeypatch)
    assert reproduce.main(["--envs", "hopper", *RECORDED, "--out", str(tmp_path / "runs"),
                           "--results", str(tmp_path / "runs" / "results.md"), "--no-checkpoint-buffer"]) == 0
    assert "| troac | 3165.7 [2004.3, 3377.3] |" in (tmp_path / "runs" / "results.md").read_text()
    assert (tmp_path / "runs" / "figures" / "actions-hopper.png").exists()


def test_reproduce_refuses_a_time_limit_it_could_not_continue_from(tmp_path, capsys):
    argv = ["--envs", "pendulum", "--steps", "600", "--epoch-steps", "200", "--out", str(tmp_path),
            "--time-limit", "60", "--no-checkpoint-buffer"]
    for extra in (["--check"], []):
        assert reproduce.main(argv + extra) == 2
        err = capsys.readouterr().err.strip()
        assert err == ("error: pendulum: --time-limit stops a run to be continued by running this script again, "
                       "which needs the replay buffers in the checkpoint: drop --no-checkpoint-buffer")
    assert not os.path.exists(tmp_path / "pendulum")
    # inf, like no --time-limit, never stops a run, so nothing needs the buffers
    argv[argv.index("60")] = "inf"
    assert reproduce.main(argv + ["--num-envs", "8", "--warmup", "100", "--check"]) == 0


@pytest.mark.parametrize(
    "options, message",
    [(["--envs", ","], "--envs needs at least one environment, got ','"),
     (["--envs", "hopper,hopper"], "--envs lists hopper twice: 'hopper,hopper'"),
     (["--time-limit", "nan"], "--time-limit must be > 0 seconds, got nan"),
     (["--time-limit", "0"], "--time-limit must be > 0 seconds, got 0.0"),
     (["--env", "pendulum"], "--env is this script's to set for each environment's run (--algo, --env, --out, "
                             "--resume); use --algos, --envs and --out"),
     (["--algo=sac"], "--algo is this script's to set"),
     (["--algo", "sac", "oac"], "--algo is this script's to set"),
     (["--resume", "x"], "--resume is this script's to set"),
     (["--algos", "sac,ppo"], "--algos must list each of sac, oac, troac at most once, comma-separated, got 'sac,ppo'"),
     (["--algos", "oac,oac"], "--algos must list each of sac, oac, troac at most once"),
     (["--envs", "pendulum,,hopper"], "--envs lists an empty name (two commas, or one at an end)"),
     (["--results", ""], "--results must name the markdown file to write, got ''"),
     (["--results", "{file}/x.md"], "--results {file}/x.md: {file} is a file, not a directory"),
     (["--out", "{file}"], "--out {file}: {file} is a file, not a directory"),
     (["--out", " "], "--out must name a directory for the runs, got ' '")],
)
def test_reproduce_refuses_its_bad_options_in_one_line_before_any_run(tmp_path, capsys, options, message):
    file = tmp_path / "afile"  # where an option names a file in the way
    file.write_text("")
    options, message = [o.format(file=file) for o in options], message.format(file=file)
    argv = ["--envs", "pendulum", "--steps", "600", "--epoch-steps", "200", "--out", str(tmp_path / "runs"), *options]
    for extra in (["--check"], []):
        assert reproduce.main(argv + extra) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith(f"error: {message}")
    assert not os.path.exists(tmp_path / "runs")


def test_reproduce_refuses_a_bad_trainer_option_in_one_line(tmp_path, capsys):
    argv = ["--envs", "pendulum", "--steps", "600", "--epoch-steps", "200", "--out", str(tmp_path / "runs")]
    for extra in (["--check"], []):
        assert reproduce.main(argv + ["--K", "3", "-1"] + extra) == 2
        err = capsys.readouterr().err.strip()
        assert err == "error: pendulum: --K must be an integer >= 0 (the number of backtracking steps), got -1"
    assert not os.path.exists(tmp_path / "runs")


def test_reproduce_passes_seed_and_grids_to_the_trainer_and_refuses_a_results_directory(tmp_path, capsys):
    argv = ["--envs", "pendulum", "--steps", "600", "--epoch-steps", "200", "--num-envs", "1", "--warmup", "100",
            "--out", str(tmp_path)]
    assert reproduce.main(argv + ["--seed", "3", "--check"]) == 0  # not --seeds 3: the trainer's first seed
    _, parsed, _, agents = reproduce.parse_env("pendulum", reproduce.parse_args(argv + ["--seed", "3"]))
    assert parsed.seed == 3 and parsed.seeds == 10 and agents[0].name == "sac-seed3"
    # a grid option takes its values space-separated, as the trainer does
    _, parsed, config, agents = reproduce.parse_env("pendulum", reproduce.parse_args(
        argv + ["--seeds", "1", "--delta", "5", "23.53", "--K", "3"]))
    assert parsed.algo == ("sac", "oac", "troac") and parsed.delta == (5.0, 23.53)
    assert [a.name for a in agents] == ["sac-seed0", "oac-delta5-seed0", "oac-delta23.53-seed0",
                                        "troac-delta5-seed0", "troac-delta23.53-seed0"]
    assert config.k_max == 3
    # the KL bound's sweep: OAC and TROAC only
    _, parsed, _, agents = reproduce.parse_env("pendulum", reproduce.parse_args(
        argv + ["--algos", "oac,troac", "--seeds", "1", "--delta", "5", "50"]))
    assert [a.name for a in agents] == ["oac-delta5-seed0", "oac-delta50-seed0", "troac-delta5-seed0",
                                        "troac-delta50-seed0"]
    assert reproduce.main(argv + ["--results", str(tmp_path), "--check"]) == 2
    assert capsys.readouterr().err.strip().endswith(f"--results {tmp_path} is a directory: give the markdown file "
                                                    "to write")


def test_the_table_of_one_seed_shows_no_spread(tmp_path):
    run = tmp_path / "hopper"
    shutil.copytree(os.path.join(RECORDS, "hopper"), run)
    metrics = pd.read_csv(run / "metrics.csv")
    metrics[metrics["seed"] == metrics["seed"].min()].to_csv(run / "metrics.csv", index=False)
    table = reproduce.summary_table(str(run))
    assert "| troac | " in table and " (one seed) |" in table and "+- nan" not in table
    assert "env steps per agent, 1 seed;" in table


def test_reproduce_refuses_a_finished_run_of_another_config(tmp_path, capsys):
    shutil.copytree(RECORDS, tmp_path / "runs")
    assert reproduce.main(["--envs", "hopper", "--steps", "320000", "--epoch-steps", "64000", "--num-envs", "64",
                           "--out", str(tmp_path / "runs"), "--results", str(tmp_path / "results.md")]) == 2
    assert "--num-envs 128 -> 64" in capsys.readouterr().err


def test_reproduce_stops_on_a_brought_back_run_that_did_not_finish(tmp_path, capsys):
    common = one_seed(tmp_path)
    assert reproduce.main(common + ["--time-limit", "0.001"]) == 3
    run = tmp_path / "runs" / "pendulum"
    shutil.rmtree(run / "checkpoints")  # left behind on another machine
    assert reproduce.epochs_done(str(run)) == 1  # from metrics.csv
    logged = (run / "metrics.csv").read_text()
    for _ in range(2):  # and again: a refusal leaves nothing that would start the run afresh
        assert reproduce.main(common) == 2
        assert capsys.readouterr().err.strip() == (
            f"error: pendulum: {run} logged 1 of 3 epochs but holds no complete checkpoint (it stopped before its "
            "first, or came back without them): remove it to train it again, or bring back its checkpoints")
    assert (run / "metrics.csv").read_text() == logged


def test_reproduce_passes_the_checkpoint_options_to_the_trainer(tmp_path, capsys):
    common = one_seed(tmp_path, steps=1000)  # 5 epochs
    assert reproduce.main(common + ["--checkpoint-every", "0"]) == 2
    assert "--checkpoint-every must be >= 1 here" in capsys.readouterr().err
    assert reproduce.main(common + ["--no-checkpoint-buffer", "--checkpoint-every", "3"]) == 0
    run = tmp_path / "runs" / "pendulum"
    saved = jtroac.checkpoint.manager(jtroac.rundir.checkpoint_dir(str(run)), read_only=True)
    assert list(saved.all_steps()) == [3, 5]  # every third epoch and the last (every epoch would leave 4, 5)
    assert jtroac.checkpoint.restore_meta(saved, 5)["with_buffer"] is False
    saved.close()
    shutil.rmtree(run / "checkpoints" / "5")  # as if killed in epoch 4: its checkpoints cannot continue it exactly
    assert reproduce.main(common + ["--no-checkpoint-buffer", "--checkpoint-every", "3"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: pendulum: {run} stopped after epoch 3 of 5, and its checkpoints were saved with "
        "--no-checkpoint-buffer, so it cannot continue exactly: remove it to train it again")


def test_reproduce_reports_a_diverged_run_in_one_line(tmp_path, monkeypatch, capsys):
    def diverge(*args, **kwargs):
        raise jtroac.Diverged("agent sac-seed0 produced a non-finite eval_return in epoch 2; stopping")

    monkeypatch.setattr(jtroac, "train_agents", diverge)
    assert reproduce.main(one_seed(tmp_path)) == 1
    assert capsys.readouterr().err == ("error: pendulum: agent sac-seed0 produced a non-finite eval_return in epoch 2;"
                                       " stopping\n")


def test_groups_compare_with_a_baseline_measure_by_measure():
    rows = []
    for group, final, boundary in (("troac-shared-fixed", 100.0, 0.5), ("troac-independent-fixed", 200.0, 0.5),
                                   ("troac-shared-adaptive", 100.0, 0.1)):
        for seed in range(5):
            for epoch in range(2):
                rows.append({"group": group, "seed": seed, "epoch": epoch, "env_steps": 100 * (epoch + 1),
                             "eval_return": final + seed + epoch, "exploration_steps": 100,
                             "boundary_fraction": boundary + 0.01 * seed, "discontinuity_cost": 1.0 + 0.01 * seed,
                             "td_calibration": 0.1 * seed})
    table = reproduce.comparison_table(reproduce.measures(pd.DataFrame(rows)), "troac-shared-fixed")
    lines = table.splitlines()
    assert lines[2] == ("| group | final return (higher) | area under the curve (higher) | boundary fraction (lower) | "
                        "discontinuity cost (lower) | TD calibration (higher) |")
    independent, adaptive = lines[4], lines[5]
    # every seed of the independent targets' group returns more: P = 1; boundary and cost the same seeds': P = 1/2
    assert independent.startswith("| troac-independent-fixed | 1.00 [1.00, 1.00] better | 1.00 [1.00, 1.00] better | ")
    assert "0.50 [" in independent and "undecided" in independent and "worse" not in independent
    assert adaptive.split(" | ")[3].endswith("better")  # its boundary fraction is lower
    assert "troac-shared-fixed |" not in table.split("\n", 2)[2]  # the baseline is not compared with itself


def test_a_baseline_that_is_no_group_of_the_run_is_refused_before_training(tmp_path, capsys):
    assert reproduce.main([*one_seed(tmp_path), "--baseline", "troac-independent", "--check"]) == 2
    assert capsys.readouterr().err.strip() == (
        "error: pendulum: --baseline troac-independent is not an agent group of pendulum's run; its groups: sac, oac, "
        "troac")
