"""--tensorboard: every metric of metrics.csv and the histograms of histograms.npz, read back as
TensorBoard reads them, one TensorBoard run per agent; a resumed run keeps one value per step."""

import os
import shutil

import numpy as np
import pandas as pd
import pytest
from tbparse import SummaryReader
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from jtroac.config import HISTOGRAM_BINS
from jtroac.rundir import checkpoint_dir
from jtroac.tensorboard import IDENTIFIERS
from jtroac.train import main

RUN = ["--algo", "sac", "troac", "--env", "pendulum", "--steps", "600", "--epoch-steps", "200", "--warmup", "100",
       "--hidden", "8", "8", "--batch-size", "8", "--episode-length", "20", "--eval-episodes", "2", "--tensorboard"]


def read_back(run_dir):
    reader = SummaryReader(os.path.join(run_dir, "tensorboard"), extra_columns={"dir_name"})
    return reader.scalars, reader.histograms


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tb") / "run"
    assert main([*RUN, "--out", str(out)]) == 0
    return out


def test_every_metric_of_every_agent_is_a_scalar_at_its_env_steps(run):
    scalars, _ = read_back(run)
    metrics = pd.read_csv(run / "metrics.csv")
    assert sorted(scalars["dir_name"].unique()) == ["sac-seed0", "troac-seed0"]
    columns = [c for c in metrics.columns if c not in IDENTIFIERS]
    for _, row in metrics.iterrows():
        mine = scalars[(scalars["dir_name"] == row["agent"]) & (scalars["step"] == row["env_steps"])]
        logged = dict(zip(mine["tag"], mine["value"]))
        expected = {f"{'timing' if c.endswith(('_seconds', '_per_s')) else 'metrics'}/{c}": row[c] for c in columns}
        assert set(logged) == set(expected)
        for tag, value in expected.items():  # float32 events of float64 figures; NaN (no episode) stays NaN
            np.testing.assert_allclose(logged[tag], value, rtol=1e-6, equal_nan=True, err_msg=tag)


def test_the_histograms_are_those_of_histograms_npz(run):
    _, histograms = read_back(run)
    saved = np.load(run / "histograms.npz")
    for i, agent in enumerate(saved["agents"]):
        mine = histograms[histograms["dir_name"] == agent]
        for epoch, steps in enumerate((200, 400, 600)):
            at = mine[mine["step"] == steps].set_index("tag")
            actions = saved["action_histogram"][epoch, i]  # [dims, bins]
            np.testing.assert_array_equal(np.asarray(at.loc["actions/dim0", "counts"]), actions[0])
            np.testing.assert_allclose(np.asarray(at.loc["actions/dim0", "limits"]),
                                       np.linspace(-1, 1, HISTOGRAM_BINS + 1)[1:], atol=1e-6)
            if agent.startswith("troac"):  # j = 0 .. K + 1 (the fallback), one bin each
                np.testing.assert_array_equal(np.asarray(at.loc["line_search/j", "counts"]), saved["j_histogram"][epoch, i])
                assert saved["j_histogram"][epoch, i].sum() > 0
            else:
                assert "line_search/j" not in at.index


def test_a_resumed_run_logs_each_step_once(tmp_path):
    # as if the run had stopped after epoch 3's logs but before its checkpoint: the resume trains epoch 3 again
    assert main([*RUN, "--out", str(tmp_path / "twice"), "--checkpoint-every", "2", "--steps", "600"]) == 0
    shutil.rmtree(os.path.join(checkpoint_dir(tmp_path / "twice"), "3"))
    assert main(["--resume", str(tmp_path / "twice")]) == 0
    final = pd.read_csv(tmp_path / "twice" / "metrics.csv").set_index(["agent", "env_steps"])["eval_return"]
    for agent in ("sac-seed0", "troac-seed0"):
        # TensorBoard reads a run's event files together, the resumed process's purge included
        # (tbparse reads file by file, and would show both values)
        events = EventAccumulator(str(tmp_path / "twice" / "tensorboard" / agent))
        events.Reload()
        returns = events.Scalars("metrics/eval_return")
        assert [e.step for e in returns] == [200, 400, 600]
        np.testing.assert_allclose([e.value for e in returns], [final[(agent, s)] for s in (200, 400, 600)], rtol=1e-6)
