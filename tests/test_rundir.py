"""The run directory's files survive a kill in the middle of writing them."""

import csv

import numpy as np
import pytest

from jtroac import cli
from jtroac.rundir import RunWriter, epoch_rows


def summaries(epoch: int) -> dict:
    """One epoch's summaries for two agents: the per-epoch arrays and one scalar each."""
    return {"action_histogram": np.full((2, 1, 4), epoch), "j_histogram": np.full((2, 3), epoch),
            "rho_histogram": np.full((2, 14), epoch),
            "boundary_fraction_per_dim": np.full((2, 1), 0.1 * epoch), "eval_return": np.array([epoch, -epoch])}


def write(writer, agents, epoch: int):
    writer.write_epoch(epoch_rows(agents, epoch, 200 * (epoch + 1), {"epoch_seconds": 1.0}, summaries(epoch)),
                       summaries(epoch))


def test_a_write_killed_midway_leaves_the_last_epoch_whole_and_the_run_resumes(tmp_path, monkeypatch):
    args = cli.parse(["--env", "pendulum", "--algo", "sac", "troac", "--steps", "400", "--epoch-steps", "200",
                      "--warmup", "100", "--out", str(tmp_path)])
    config, agents = cli.config(args), cli.agents(args)
    write(RunWriter(str(tmp_path), config, agents), agents, 0)
    histograms = (tmp_path / "histograms.npz").read_bytes()

    def killed_midway(f, **arrays):  # half a zip written, then the process is gone
        f.write(b"PK\x03\x04 half")
        raise KeyboardInterrupt

    writer = RunWriter(str(tmp_path), config, agents, resume_epoch=1)
    monkeypatch.setattr(np, "savez", killed_midway)
    with pytest.raises(KeyboardInterrupt):
        write(writer, agents, 1)
    monkeypatch.undo()
    assert (tmp_path / "histograms.npz").read_bytes() == histograms  # the old file, whole

    # epoch 1's checkpoint was never saved: the run resumes after epoch 0
    resumed = RunWriter(str(tmp_path), config, agents, resume_epoch=1)
    with open(tmp_path / "metrics.csv", newline="") as f:
        assert [(r["epoch"], r["agent"]) for r in csv.DictReader(f)] == [("0", "sac-seed0"), ("0", "troac-seed0")]
    write(resumed, agents, 1)
    saved = np.load(tmp_path / "histograms.npz")
    np.testing.assert_array_equal(saved["j_histogram"][:, 0, 0], [0, 1])
    with open(tmp_path / "metrics.csv", newline="") as f:
        assert [r["epoch"] for r in csv.DictReader(f)] == ["0", "0", "1", "1"]


def test_a_directory_that_cannot_be_written_is_named_with_the_reason(tmp_path, monkeypatch):
    import builtins
    import errno
    import os

    from jtroac import rundir

    real_open = builtins.open

    def read_only(path, mode="r", *args, **kwargs):  # as a read-only filesystem answers, also to root
        if any(c in mode for c in "wax+"):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), path)
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", read_only)
    with pytest.raises(rundir.RunDirError) as error:
        rundir.check_writable(str(tmp_path), "--out")
    assert str(error.value) == f"--out {tmp_path} cannot be written (Permission denied)"


def test_a_run_directory_has_one_owner_at_a_time(tmp_path):
    from jtroac import rundir

    with rundir.owned(str(tmp_path)):
        assert (tmp_path / ".lock").read_text().strip() == str(__import__("os").getpid())
        with pytest.raises(rundir.RunDirError, match=r"is in use by another training process \(PID \d+\)"):
            with rundir.owned(str(tmp_path)):  # another open file description: flock refuses it too
                pass
        with pytest.raises(rundir.RunDirError, match="in use"):
            rundir.check_not_in_use(str(tmp_path))
    rundir.check_not_in_use(str(tmp_path))  # released
    with rundir.owned(str(tmp_path)):
        pass
