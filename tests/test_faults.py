"""Faults injected into real runs (pendulum, small networks): nothing is lost, every failure is one line.

Each interrupted run is resumed until it is complete and must then equal, bit for bit, the run
that was never interrupted: every metric but the timings, and every histogram.
"""

import errno
import os
import random
import re
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from jtroac import checkpoint
from jtroac.rundir import checkpoint_dir, learning_metrics
from jtroac.train import main

FAULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "faults.py")
RUN = ["--algo", "sac", "troac", "--env", "pendulum", "--steps", "1200", "--epoch-steps", "200", "--warmup", "100",
       "--hidden", "8", "8", "--batch-size", "8", "--episode-length", "20", "--eval-episodes", "2",
       "--checkpoint-every", "1"]
# Faults in a save strike at a share of its file operations, a number that depends on the
# orbax-checkpoint installed (0.11 and 0.12 make different ones): each is counted once per
# module (`python tests/faults.py count ...`), and the share resolved against it.


def fault_points(seed: int = 2026, n: int = 12) -> list[str]:
    """Seeded fault points: SIGKILL or SIGINT at a file operation of a save, as a share of its
    operations (a third of them in the first save, where an interrupted run has no checkpoint
    yet), or while an epoch trains."""
    rng = random.Random(seed)
    points = []
    while len(points) < n:
        i, sig = len(points), rng.choice(("kill", "int"))
        if i % 4 == 3:
            point = f"epoch:{rng.randint(1, 6)}:{sig}"
        else:
            save = 1 if i % 3 == 0 else rng.randint(2, 6)
            point = f"save:{save}:{rng.randint(1, 100) / 100:.2f}:{sig}"
        if point not in points:
            points.append(point)
    return points


@pytest.fixture(scope="module")
def operations(tmp_path_factory):
    """{save: its file operations} of RUN's six saves, as this machine's orbax makes them."""
    out = tmp_path_factory.mktemp("count") / "run"
    counted = subprocess.run([sys.executable, FAULTS, "count", *RUN, "--out", str(out)], capture_output=True, text=True,
                             timeout=300)
    assert counted.returncode == 0, counted.stdout + counted.stderr
    found = {int(m[0]): int(m[1]) for m in re.findall(r"save (\d+): (\d+) operations", counted.stderr)}
    assert sorted(found) == [1, 2, 3, 4, 5, 6], counted.stderr
    return found


def resolved(fault: str, operations: dict) -> str:
    """save:M:SHARE:SIG as save:M:K:SIG, K the operation at that share of save M's; epoch faults as they are."""
    kind, *where = fault.split(":")
    if kind != "save":
        return fault
    save, share, sig = int(where[0]), float(where[1]), where[2]
    return f"save:{save}:{max(1, round(share * operations[save]))}:{sig}"


def run(args, timeout=300, fault=None, **kwargs):
    command = [sys.executable, FAULTS, fault, *args] if fault else [sys.executable, "-m", "jtroac.train", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, **kwargs)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference") / "run"
    assert run([*RUN, "--out", str(out)]).returncode == 0
    return out


def same_run(a, b):
    np.testing.assert_array_equal(learning_metrics(a).to_numpy(), learning_metrics(b).to_numpy())
    with np.load(a / "histograms.npz") as x, np.load(b / "histograms.npz") as y:
        assert x.files == y.files
        for name in x.files:
            np.testing.assert_array_equal(x[name], y[name], err_msg=name)


@pytest.mark.slow
@pytest.mark.parametrize("fault", fault_points())
def test_an_interrupted_run_resumes_to_the_run_never_interrupted(fault, reference, operations, tmp_path):
    out = tmp_path / "run"
    first = run([*RUN, "--out", str(out)], fault=resolved(fault, operations))
    last_epoch = fault.split(":")[1] == "6"  # Ctrl-C in the last epoch or save: the run is done when it stops
    expected = {"kill": [-9], "int": [0] if last_epoch else [130]}[fault.rsplit(":", 1)[1]]
    assert first.returncode in expected, first.stdout + first.stderr
    if first.returncode == 130:  # Ctrl-C: it stops after the epoch and its checkpoint, in one line
        last = first.stderr.strip().splitlines()[-1]
        assert re.fullmatch(r"error: interrupted \(Ctrl-C\) after epoch \d+; the last good checkpoint \(after "
                            rf"epoch \d+\) is kept: continue with python -m jtroac.train --resume {re.escape(str(out))}",
                            last), first.stderr
        assert "Traceback" not in first.stdout + first.stderr
    assert not [name for name in os.listdir(checkpoint_dir(out)) if not name.isdigit()] or first.returncode == -9
    resumed = run(["--resume", str(out)])
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "Traceback" not in resumed.stdout + resumed.stderr
    same_run(reference, out)
    # what a save cut short left is gone once a later save was made
    assert all(name.isdigit() for name in os.listdir(checkpoint_dir(out)))


@pytest.mark.slow
def test_a_second_run_into_a_live_run_directory_is_refused_naming_the_owner(tmp_path):
    out = tmp_path / "run"
    longer = [("120000" if arg == "1200" else arg) for arg in RUN]  # still running when SIGTERM comes
    first = subprocess.Popen([sys.executable, "-m", "jtroac.train", *longer, "--out", str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 300
        while not (checkpoint_dir(out) and os.path.isdir(os.path.join(checkpoint_dir(out), "1"))):
            assert first.poll() is None and time.monotonic() < deadline, first.stdout.read() if first.stdout else ""
            time.sleep(0.2)
        for args in ([*RUN, "--seed", "1", "--out", str(out)], ["--resume", str(out)]):
            second = run(args)
            assert second.returncode == 2
            option = "--resume" if "--resume" in args else "--out"
            assert second.stderr.strip().splitlines()[-1] == (
                f"error: {option} {out} is in use by another training process (PID {first.pid}): wait for it to end, "
                "or choose another directory")
    finally:
        first.terminate()
        first.wait(timeout=120)
    # the directory is the first run's alone: stopped by SIGTERM after an epoch, with a checkpoint
    assert first.returncode == 143
    assert set(pd.read_csv(out / "metrics.csv")["seed"]) == {0}
    assert os.path.isdir(os.path.join(checkpoint_dir(out), str(len(pd.read_csv(out / "metrics.csv")) // 2)))


def nobody_can_run_python() -> str | None:
    """Why the test below cannot drop root's privileges here, or None."""
    if os.geteuid() != 0:
        return None if os.access(sys.executable, os.X_OK) else "the interpreter is not executable"
    try:
        done = subprocess.run([sys.executable, "-c", "import jtroac.train"], capture_output=True, timeout=120,
                              preexec_fn=as_nobody)
    except OSError as error:
        return f"cannot run as nobody ({error})"
    return None if done.returncode == 0 else "user nobody cannot read the interpreter or the package here"


def as_nobody():
    if os.geteuid() == 0:
        os.setgid(65534)
        os.setuid(65534)


def test_an_out_that_cannot_be_written_is_refused_in_one_line_before_compiling(tmp_path):
    why = nobody_can_run_python()
    if why:
        pytest.skip(why)
    locked = tmp_path / "read-only"
    locked.mkdir()
    os.chmod(tmp_path, 0o755)
    os.chmod(locked, 0o555)
    for out in (locked / "run", locked):
        done = run([*RUN, "--out", str(out)], preexec_fn=as_nobody)
        assert done.returncode == 2, done.stdout + done.stderr
        assert done.stderr.strip().splitlines() == [f"error: --out {out} cannot be written (Permission denied)"]
        assert "compiled" not in done.stdout


def test_a_full_disk_at_a_save_keeps_the_last_good_checkpoint_and_ends_in_one_line(tmp_path, monkeypatch, capsys):
    save, saves = checkpoint.ocp.CheckpointManager.save, []

    def disk_full_at_the_second(self, step, *args, **kwargs):
        saves.append(step)
        if len(saves) == 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "run" / "checkpoints"))
        return save(self, step, *args, **kwargs)

    monkeypatch.setattr(checkpoint.ocp.CheckpointManager, "save", disk_full_at_the_second)
    out = tmp_path / "run"
    assert main([*RUN, "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: the checkpoint after epoch 2 could not be written ({out / 'checkpoints'}: No space left "
                   "on device); stopping: the last good checkpoint (after epoch 1) is kept"]
    monkeypatch.undo()
    mngr = checkpoint.manager(checkpoint_dir(out), read_only=True)
    assert checkpoint.latest(mngr) == 1 and checkpoint.restore_meta(mngr, 1)["with_buffer"]


def test_a_full_disk_when_writing_the_metrics_ends_in_one_line(tmp_path, monkeypatch, capsys):
    from jtroac import rundir

    write, writes = rundir.write_atomically, []

    def disk_full(path, *args, **kwargs):
        writes.append(path)
        if path.endswith("metrics.csv") and len([p for p in writes if p.endswith("metrics.csv")]) == 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), path + ".tmp")
        return write(path, *args, **kwargs)

    monkeypatch.setattr(rundir, "write_atomically", disk_full)
    out = tmp_path / "run"
    assert main([*RUN, "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: the run's files of epoch 2 could not be written ({out / 'metrics.csv.tmp'}: No space "
                   "left on device); stopping: the last good checkpoint (after epoch 1) is kept"]
