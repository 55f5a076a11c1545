"""Figures from run directories, and the reproduction script's resumable flow and table."""

import json
import os
import shutil

import numpy as np
import pandas as pd
import pytest

from jtroac import checkpoint
from jtroac.plot import action_density, curves, group_of, load_run, main as plot_main, styles
from jtroac.train import Diverged, main as train_main

import reproduce  # experiments/ is on the path: conftest.py

DOCS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs")
TINY = ["--warmup", "100", "--hidden", "8", "8", "--batch-size", "8", "--episode-length", "20", "--eval-episodes", "2"]


def one_seed(tmp_path, steps: int = 600) -> list[str]:
    """reproduce.py's options for a tiny pendulum run, one seed, epochs of 200 steps."""
    return ["--envs", "pendulum", "--steps", str(steps), "--epoch-steps", "200", "--seeds", "1", "--num-envs", "1",
            "--out", str(tmp_path / "runs"), "--results", str(tmp_path / "results.md"), *TINY]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("plot") / "run"
    args = ["--algo", "sac,oac,troac", "--seeds", "2", "--env", "pendulum", "--steps", "400", "--epoch-steps", "200",
            "--checkpoint-every", "0", "--out", str(out), *TINY]
    assert train_main(args) == 0
    return out


def test_group_drops_only_the_seed():
    assert group_of("troac-alpha0.3-seed12") == "troac-alpha0.3"
    assert group_of("sac-seed0") == "sac"


def test_action_density_integrates_to_one_per_dimension(run_dir):
    edges, density = action_density([load_run(str(run_dir))])
    assert set(density) == {"sac", "oac", "troac"}
    for dens in density.values():
        np.testing.assert_allclose((dens * np.diff(edges)).sum(-1), 1.0, rtol=1e-6)


def test_plot_writes_every_figure(run_dir, tmp_path, capsys):
    out = tmp_path / "figs"
    assert plot_main([str(run_dir), "--out", str(out)]) == 0
    names = {"returns.png", "actions-pendulum.png", "discontinuity-pendulum.png", "line-search-pendulum.png"}
    assert set(os.listdir(out)) == names
    for name in names:
        with open(out / name, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_plot_without_run_directories_says_what_it_needs(capsys):
    assert plot_main([]) == 2
    assert capsys.readouterr().err.strip() == ("error: give one or more run directories: "
                                               "python -m jtroac.plot RUN_DIR [RUN_DIR ...]")


def test_plot_rejects_a_directory_without_metrics(tmp_path, capsys):
    assert plot_main([str(tmp_path), "--out", str(tmp_path / "f")]) == 2
    assert capsys.readouterr().err.strip() == (f"error: {tmp_path} is not a run directory with metrics "
                                               "(no config.json, metrics.csv, histograms.npz)")


def test_plot_refuses_a_damaged_run_or_a_file_as_out_in_one_line(run_dir, tmp_path, capsys):
    damaged = shutil.copytree(run_dir, tmp_path / "damaged")
    (damaged / "histograms.npz").unlink()
    assert plot_main([str(damaged), "--out", str(tmp_path / "f")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {damaged} is not a run directory with metrics (no histograms.npz)"
    shutil.copy(run_dir / "histograms.npz", damaged)
    (damaged / "metrics.csv").write_text("")
    assert plot_main([str(damaged), "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"error: {damaged}: its run files cannot be read (EmptyDataError")
    assert plot_main([str(run_dir), "--out", ""]) == 2
    assert capsys.readouterr().err.strip() == "error: --out must name a directory for the figures, got ''"
    file = tmp_path / "file"
    file.write_text("")
    for out in (file, file / "figures"):  # a file, or a folder below one
        assert plot_main([str(run_dir), "--out", str(out)]) == 2
        assert capsys.readouterr().err.strip() == f"error: --out {out}: {file} is a file, not a directory for the figures"
    assert not (tmp_path / "f").exists()


def test_plot_refuses_run_files_that_hold_not_what_the_figures_need(run_dir, tmp_path, capsys):
    header = (run_dir / "metrics.csv").read_text().splitlines()[0]
    without_returns = pd.read_csv(run_dir / "metrics.csv").drop(columns=["eval_return"])
    histograms = dict(np.load(run_dir / "histograms.npz"))
    del histograms["bin_edges"]
    for name, damage, message in [
        ("config.json", lambda path: path.write_text("[]"),
         "its config.json names no environment: it was not written by python -m jtroac.train"),
        ("metrics.csv", lambda path: path.write_text(header + "\n"), "its metrics.csv logs no epoch yet"),
        ("metrics.csv", lambda path: without_returns.to_csv(path, index=False),
         "its metrics.csv lacks the column eval_return"),
        ("histograms.npz", lambda path: np.savez(path, **histograms), "its histograms.npz lacks bin_edges"),
    ]:
        damaged = shutil.copytree(run_dir, tmp_path / "damaged", dirs_exist_ok=True)
        damage(damaged / name)
        # the undamaged run first: nothing is drawn until every run has been read
        assert plot_main([str(run_dir), str(damaged), "--out", str(tmp_path / "f")]) == 2
        assert capsys.readouterr().err.strip() == f"error: {damaged}: {message}"
        shutil.copy(run_dir / name, damaged / name)
    assert not (tmp_path / "f").exists()


def test_agents_of_the_same_name_in_two_runs_are_curves_of_their_own(run_dir, tmp_path):
    # two leases that both began at --seed 0: their spread must show, not be averaged away
    higher = shutil.copytree(run_dir, tmp_path / "higher")
    metrics = pd.read_csv(higher / "metrics.csv")
    metrics["eval_return"] += 200.0
    metrics.to_csv(higher / "metrics.csv", index=False)
    table = curves([load_run(str(run_dir)), load_run(str(higher))], "eval_return")["sac"]
    assert table.shape[1] == 2 * 2  # 2 runs x 2 seeds
    by_run = table.T.groupby(level="run").mean().T
    np.testing.assert_allclose(by_run[1] - by_run[0], 200.0)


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
    read = reproduce.latest_checkpoint
    monkeypatch.setattr(reproduce, "latest_checkpoint", lambda run_dir: reads.append(run_dir) or read(run_dir))
    assert reproduce.run_env("pendulum", reproduce.parse_args(common), None)
    assert reads == [str(tmp_path / "runs" / "pendulum")]
    monkeypatch.undo()
    # a longer --steps continues it and keeps its replay capacity (whose default follows --steps)
    longer = [("800" if arg == "600" else arg) for arg in common]
    assert reproduce.main(longer) == 0
    assert reproduce.epochs_done(str(tmp_path / "runs" / "pendulum")) == 4
    saved = json.loads((tmp_path / "runs" / "pendulum" / "config.json").read_text())
    assert saved["config"]["buffer_size"] == 600 and saved["config"]["total_steps"] == 800


def test_paper_length_extrapolates_the_steady_epochs_and_adds_one_compile():
    # Two agents, three epochs of 1000 steps: the first (warm-up) 5 s, then 20 s and 30 s; 60 s compile.
    metrics = pd.DataFrame({"epoch": [0, 0, 1, 1, 2, 2], "env_steps": [1000, 1000, 2000, 2000, 3000, 3000],
                            "epoch_seconds": [5.0, 5.0, 20.0, 20.0, 30.0, 30.0], "compile_seconds": [60.0] * 6})
    # 1.5M / 1000 epochs of 25 s, plus 60 s: 37560 s.
    assert reproduce.paper_length_minutes(metrics) == pytest.approx(37560 / 60)
    assert reproduce.paper_length_minutes(metrics[metrics["epoch"] == 0]) is None


def test_reproduce_rewrites_the_committed_results_from_their_run_data(tmp_path, monkeypatch):
    """docs/runs/reproduce holds the GPU runs without their checkpoints: reproduce.py counts them
    as finished (no training) and rebuilds docs/results.md's tables from them."""
    shutil.copytree(os.path.join(DOCS, "runs", "reproduce"), tmp_path / "runs")
    monkeypatch.setattr(reproduce, "train", lambda *a, **k: pytest.fail("a finished run was trained again"))
    results = tmp_path / "results.md"
    envs = ["hopper", "halfcheetah", "ant"]
    assert reproduce.main(["--envs", ",".join(envs), "--steps", "320000", "--epoch-steps", "64000", "--num-envs", "128",
                           "--out", str(tmp_path / "runs"), "--results", str(results), "--no-checkpoint-buffer"]) == 0
    with open(os.path.join(DOCS, "results.md")) as f:
        committed = f.read()
    written = results.read_text()
    for env in envs:
        table = written.split(f"## {env}\n")[1].split("![returns]")[0]
        assert f"## {env}\n{table}" in committed, env
    for row in ("| troac | 2876.2 +- 788.0 |", "| troac | 6323.6 +- 2429.7 |", "| troac | 690.2 +- 141.3 |"):
        assert row in written


def test_reproduce_writes_its_results_beside_its_runs(tmp_path, monkeypatch):
    # --results inside --out: the figures it copies beside the table are already there
    shutil.copytree(os.path.join(DOCS, "runs", "reproduce", "hopper"), tmp_path / "runs" / "hopper")
    monkeypatch.setattr(reproduce, "train", lambda *a, **k: pytest.fail("a finished run was trained again"))
    assert reproduce.main(["--envs", "hopper", "--steps", "320000", "--epoch-steps", "64000", "--num-envs", "128",
                           "--out", str(tmp_path / "runs"), "--results", str(tmp_path / "runs" / "results.md"),
                           "--no-checkpoint-buffer"]) == 0
    assert "| troac | 2876.2 +- 788.0 |" in (tmp_path / "runs" / "results.md").read_text()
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
                             "--resume); use --envs and --out"),
     (["--algo=sac"], "--algo is this script's to set"),
     (["--resume", "x"], "--resume is this script's to set")],
)
def test_reproduce_refuses_its_bad_options_in_one_line_before_any_run(tmp_path, capsys, options, message):
    argv = ["--envs", "pendulum", "--steps", "600", "--epoch-steps", "200", "--out", str(tmp_path / "runs"), *options]
    for extra in (["--check"], []):
        assert reproduce.main(argv + extra) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith(f"error: {message}")
    assert not os.path.exists(tmp_path / "runs")


def test_reproduce_passes_seed_to_the_trainer_and_refuses_a_results_directory(tmp_path, capsys):
    argv = ["--envs", "pendulum", "--steps", "600", "--epoch-steps", "200", "--num-envs", "1", "--warmup", "100",
            "--out", str(tmp_path)]
    assert reproduce.main(argv + ["--seed", "3", "--check"]) == 0  # not --seeds 3: the trainer's first seed
    _, parsed, _, agents = reproduce.parse_env("pendulum", reproduce.parse_args(argv + ["--seed", "3"]))
    assert parsed.seed == 3 and parsed.seeds == 5 and agents[0].name == "sac-seed3"
    assert reproduce.main(argv + ["--results", str(tmp_path), "--check"]) == 2
    assert capsys.readouterr().err.strip().endswith(f"--results {tmp_path} is a directory: give the markdown file "
                                                    "to write")


def test_the_table_of_one_seed_shows_no_spread(tmp_path):
    run = tmp_path / "hopper"
    shutil.copytree(os.path.join(DOCS, "runs", "reproduce", "hopper"), run)
    metrics = pd.read_csv(run / "metrics.csv")
    metrics[metrics["seed"] == metrics["seed"].min()].to_csv(run / "metrics.csv", index=False)
    table = reproduce.summary_table(str(run))
    assert "| troac | " in table and " (one seed) |" in table and "+- nan" not in table
    assert "env steps per agent, 1 seed;" in table


def test_reproduce_refuses_a_finished_run_of_another_config(tmp_path, capsys):
    shutil.copytree(os.path.join(DOCS, "runs", "reproduce"), tmp_path / "runs")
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
    saved = checkpoint.manager(str(run), read_only=True)
    assert list(saved.all_steps()) == [3, 5]  # every third epoch and the last (every epoch would leave 4, 5)
    assert checkpoint.restore_meta(saved, 5)["with_buffer"] is False
    saved.close()
    shutil.rmtree(run / "checkpoints" / "5")  # as if killed in epoch 4: its checkpoints cannot continue it exactly
    assert reproduce.main(common + ["--no-checkpoint-buffer", "--checkpoint-every", "3"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: pendulum: {run} stopped after epoch 3 of 5, and its checkpoints were saved with "
        "--no-checkpoint-buffer, so it cannot continue exactly: remove it to train it again")


def test_reproduce_reports_a_diverged_run_in_one_line(tmp_path, monkeypatch, capsys):
    def diverge(*args, **kwargs):
        raise Diverged("agent sac-seed0 produced a non-finite eval_return in epoch 2; stopping")

    monkeypatch.setattr(reproduce, "train", diverge)
    args = one_seed(tmp_path)
    assert reproduce.main(args) == 1
    assert capsys.readouterr().err == ("error: pendulum: agent sac-seed0 produced a non-finite eval_return in epoch 2;"
                                       " stopping\n")


def test_grid_points_of_one_algorithm_are_told_apart_in_the_figures():
    style = styles(["sac", "oac", "oac-delta5", "oac-delta23.53", "troac"])
    assert style["sac"] == {"color": "tab:blue", "linestyle": "-"}  # alone: the algorithm's colour
    assert style["troac"] == {"color": "tab:green", "linestyle": "-"}
    oac = [style[g] for g in ("oac", "oac-delta5", "oac-delta23.53")]
    assert len({s["linestyle"] for s in oac}) == 3 and len({tuple(s["color"]) for s in oac}) == 3
    assert all(s["color"][0] > s["color"][2] for s in oac)  # shades of orange: more red than blue
