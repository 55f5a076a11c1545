"""Figures from run directories, and the reproduction script's resumable flow and table."""

import os
import shutil

import numpy as np
import pandas as pd
import pytest

from jtroac.config import group_of
from jtroac.plot import action_density, curves, main as plot_main, styles
from jtroac.rundir import read_run as load_run
from jtroac.train import main as train_main


DOCS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs")
TINY = ["--warmup", "100", "--hidden", "8", "8", "--batch-size", "8", "--episode-length", "20", "--eval-episodes", "2"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("plot") / "run"
    args = ["--algo", "sac", "oac", "troac", "--seeds", "2", "--env", "pendulum", "--steps", "400", "--epoch-steps", "200",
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
    names = {"returns.png", "intervals.png", "actions-pendulum.png", "discontinuity-pendulum.png", "line-search-pendulum.png",
             "trust-region-pendulum.png"}
    assert set(os.listdir(out)) == names
    for name in names:
        with open(out / name, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_plot_writes_into_the_run_directory_unless_told_otherwise(run_dir, tmp_path, capsys):
    run = shutil.copytree(run_dir, tmp_path / "run")
    assert plot_main([str(run)]) == 0
    assert "returns.png" in os.listdir(run / "figures")
    assert capsys.readouterr().out.splitlines()[0] == str(run / "figures" / "returns.png")
    assert plot_main([str(run), str(run_dir)]) == 2  # several runs: which one's folder is not for plot to guess
    assert capsys.readouterr().err.strip() == ("error: --out is needed with several run directories: name one folder "
                                               "for their figures")


def test_the_figures_are_legible_at_their_saved_size(run_dir, tmp_path):
    import matplotlib.image

    assert plot_main([str(run_dir), "--out", str(tmp_path)]) == 0
    height, width = matplotlib.image.imread(tmp_path / "actions-pendulum.png").shape[:2]
    assert width >= 800 and height >= 300  # one action dimension still gets a full-width panel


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


def test_plot_all_checks_what_the_command_line_checks_and_takes_one_run_as_a_path(run_dir, tmp_path, capsys):
    from jtroac.plot import plot_all
    from jtroac.rundir import RunDirError

    with pytest.raises(RunDirError, match="^give one or more run directories"):
        plot_all([], str(tmp_path / "f"))
    with pytest.raises(RunDirError, match="is given twice: give each run once"):
        plot_all([run_dir, str(run_dir) + "/"], str(tmp_path / "f"))
    assert plot_main([str(run_dir), str(run_dir), "--out", str(tmp_path / "f")]) == 2
    assert capsys.readouterr().err.strip() == f"error: RUN_DIR {run_dir} is given twice: give each run once"
    (tmp_path / "file").write_text("")
    with pytest.raises(RunDirError, match="is a file, not a directory for the figures"):
        plot_all([run_dir], str(tmp_path / "file"))
    with pytest.raises(RunDirError, match="^--out is needed with several run directories"):
        plot_all([run_dir, tmp_path])
    assert not (tmp_path / "f").exists()
    assert plot_all(str(run_dir), str(tmp_path / "g"))  # one run as a plain path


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
    # two runs that both began at --seed 0: their spread must show, not be averaged away
    higher = shutil.copytree(run_dir, tmp_path / "higher")
    metrics = pd.read_csv(higher / "metrics.csv")
    metrics["eval_return"] += 200.0
    metrics.to_csv(higher / "metrics.csv", index=False)
    table = curves([load_run(str(run_dir)), load_run(str(higher))], "eval_return")["sac"]
    assert table.shape[1] == 2 * 2  # 2 runs x 2 seeds
    by_run = table.T.groupby(level="run").mean().T
    np.testing.assert_allclose(by_run[1] - by_run[0], 200.0)


def test_grid_points_of_one_algorithm_are_told_apart_in_the_figures():
    style = styles(["sac", "oac", "oac-delta5", "oac-delta23.53", "troac"])
    assert style["sac"] == {"color": "tab:blue", "linestyle": "-"}  # alone: the algorithm's colour
    assert style["troac"] == {"color": "tab:green", "linestyle": "-"}
    oac = [style[g] for g in ("oac", "oac-delta5", "oac-delta23.53")]
    assert len({s["linestyle"] for s in oac}) == 3 and len({tuple(s["color"]) for s in oac}) == 3
    assert all(s["color"][0] > s["color"][2] for s in oac)  # shades of orange: more red than blue


def test_a_sweep_of_one_option_is_recognised_with_its_values():
    from jtroac.plot import swept_option

    groups = ["sac", "oac-delta5", "oac-delta23.53", "troac-delta5", "troac-delta23.53"]
    option, points = swept_option(groups)
    assert option == "delta" and points["troac-delta23.53"] == ("troac", 23.53)
    assert swept_option(["sac", "oac", "troac"]) is None  # no grid
    assert swept_option(["oac-delta5-alpha0.3", "oac-delta6-alpha0.5"]) is None  # two options at once
    assert swept_option(["oac-beta_ub4.66", "oac-beta_ub1e-05"])[1]["oac-beta_ub1e-05"] == ("oac", 1e-05)


def test_plot_draws_a_sweep_against_its_option(tmp_path, capsys):
    out = tmp_path / "sweep"
    args = ["--algo", "oac", "troac", "--seeds", "2", "--delta", "5", "50", "--env", "pendulum", "--steps", "400",
            "--epoch-steps", "200", "--checkpoint-every", "0", "--out", str(out), *TINY]
    assert train_main(args) == 0
    capsys.readouterr()
    assert plot_main([str(out)]) == 0
    assert "sweep-pendulum.png" in os.listdir(out / "figures")


def test_records_of_earlier_versions_draw_no_trust_region_figure(tmp_path):
    from jtroac.plot import plot_all

    # a run recorded before the ensembles and the adaptive delta: no rho histogram, no delta column
    paths = plot_all([os.path.join(DOCS, "runs", "2026-12-15-h100-h200-reproduce", "hopper")], str(tmp_path))
    assert paths and not any("trust-region" in p for p in paths)
