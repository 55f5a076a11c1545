"""experiments/gpu_session.sh, run with a stand-in python3 that records its arguments: every
stage runs, in order, and every command it would give the GPU parses and validates, so that a
typo is found here and not in a scarce GPU lease."""

import os
import re
import subprocess
import time

import bench  # experiments/ is on the path: conftest.py
import repeat
import reproduce

SCRIPT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments", "gpu_session.sh")


POLL = os.path.join(os.path.dirname(SCRIPT), "gpu_poll.sh")


def fake_bin(tmp_path, python3_body: str) -> dict:
    """PATH with a python3 and nvidia-smi that run `python3_body` (sh) instead."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, body in (("python3", python3_body), ("nvidia-smi", "exit 0")):
        (bin_dir / name).write_text(f"#!/bin/sh\n{body}\n")
        (bin_dir / name).chmod(0o755)
    return dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}")


def wait_until(condition, seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.1)
    return condition()


def poll(out, tarball, seconds: int = 600, timeout: float = 120) -> subprocess.CompletedProcess:
    """One gpu_poll.sh of up to `seconds`; the subprocess limit `timeout` fails a test whose poll
    does not return early."""
    return subprocess.run(["bash", POLL, str(out), str(seconds), str(tarball)], capture_output=True, text=True,
                          timeout=timeout)


def packed(tarball) -> str:
    """The paths the poll packed."""
    return subprocess.run(["tar", "tzf", str(tarball)], capture_output=True, text=True, check=True).stdout


def recorded_commands(tmp_path) -> tuple[list[list[str]], str]:
    calls = tmp_path / "calls.txt"
    env = fake_bin(tmp_path, f'echo "python3 $*" >> {calls}')
    result = subprocess.run(["bash", SCRIPT, str(tmp_path / "gpu")], env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    lines = calls.read_text().splitlines()
    return [line.split()[1:] for line in lines if line.startswith("python3 experiments/")], result.stdout


def test_every_stage_runs_once_in_order_and_its_command_validates(tmp_path, capsys):
    commands, log = recorded_commands(tmp_path)
    stages = re.findall(r"^stage (\S+) ", open(SCRIPT).read(), re.M)
    assert stages[:4] == ["bench-brax", "bench-xla", "bench-ceiling", "reproduce-halfcheetah"]  # the next lease's plan
    assert re.findall(r"^== \S+ (\S+): exit 0", log, re.M) == stages
    assert len(commands) == len(stages)
    for command in commands:
        script, args = command[0], command[1:]
        if script == "experiments/reproduce.py":
            assert reproduce.main(args + ["--check"]) == 0, " ".join(command)
        elif script == "experiments/repeat.py":
            assert repeat.main(["--check", *args]) == 0, " ".join(command)
        else:
            assert script == "experiments/bench.py"
            assert bench.main(args + ["--check"]) == 0, " ".join(command)
    assert "error" not in capsys.readouterr().err


def test_stages_named_run_in_the_order_given(tmp_path):
    env = fake_bin(tmp_path, "exit 0")
    result = subprocess.run(["bash", SCRIPT, str(tmp_path / "gpu"), "bench-ceiling", "reproduce-hopper-256",
                             "bench-paper"], env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout
    assert re.findall(r"^== \S+ (\S+): exit 0", result.stdout, re.M) == ["bench-ceiling", "reproduce-hopper-256",
                                                                        "bench-paper"]


def test_a_second_session_in_the_same_directory_is_refused_while_the_first_runs(tmp_path):
    env = fake_bin(tmp_path, 'case "$1" in -c) exit 0;; esac; sleep 60')
    out = tmp_path / "gpu"
    first = subprocess.Popen(["bash", SCRIPT, str(out), "bench-ceiling"], env=env, stdout=subprocess.DEVNULL,
                             start_new_session=True)
    try:
        assert wait_until(lambda: (out / "bench-ceiling.log").exists())  # its stage runs
        second = subprocess.run(["bash", SCRIPT, str(out), "bench-paper"], env=env, capture_output=True, text=True)
        assert second.returncode == 3
        assert second.stdout.strip() == (f"a session already runs in {out} (pid {first.pid}): poll it with "
                                         f"experiments/gpu_poll.sh, or stop it with kill {first.pid}")
        assert (out / "session.pid").read_text().strip() == str(first.pid)  # the first's, kept
        assert not (out / "bench-paper.log").exists()
    finally:
        os.killpg(first.pid, 15)
        first.wait(timeout=30)
    # a session.pid left by one that was killed (-9) names no session: the next starts
    (out / "session.pid").write_text(str(first.pid))
    (tmp_path / "ok").mkdir()
    assert subprocess.run(["bash", SCRIPT, str(out), "bench-paper"], env=fake_bin(tmp_path / "ok", "exit 0"),
                          capture_output=True).returncode == 0


def test_a_session_that_finds_no_gpu_stops_at_once(tmp_path):
    env = fake_bin(tmp_path, 'case "$1" in -c) echo "0.11.2 [CpuDevice(id=0)]"; exit 3;; esac')
    result = subprocess.run(["bash", SCRIPT, str(tmp_path / "gpu")], env=env, capture_output=True, text=True)
    assert result.returncode == 2
    assert f"jax finds no GPU (see {tmp_path / 'gpu' / 'device.txt'})" in result.stdout
    assert not list((tmp_path / "gpu").glob("*.rc"))  # no stage ran


def test_a_stage_that_does_not_exist_is_refused(tmp_path):
    result = subprocess.run(["bash", SCRIPT, str(tmp_path / "gpu"), "bench-paper", "reproduce-everything"],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert "unknown stage 'reproduce-everything'" in result.stdout


def gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as status:
            return "\nState:\tZ" in status.read()  # a zombie has ended
    except FileNotFoundError:
        return True


def test_a_poll_returns_as_soon_as_a_stage_fails_and_a_term_stops_the_session_and_its_stage(tmp_path):
    # the imports check passes, reproduce.py fails at once, the bench stage after it runs for a minute
    pids = tmp_path / "pids"
    env = fake_bin(tmp_path, f'case "$1" in -c) exit 0;; experiments/reproduce.py) echo no module; exit 1;; esac\n'
                             f'echo $$ >> {pids}; sleep 60')
    out, tarball = tmp_path / "gpu", tmp_path / "gpu.tgz"
    session = subprocess.Popen(["bash", SCRIPT, str(out), "reproduce-hopper-256", "bench-ceiling"], env=env,
                               stdout=subprocess.DEVNULL, start_new_session=True)
    try:
        # a poll of 10 minutes: its subprocess limit fails the test unless the failure ends it early
        result = poll(out, tarball)
        assert result.returncode == 0, result.stderr
        assert "== poll: a stage failed" in result.stdout
        assert "reproduce-hopper-256: exit 1" in result.stdout and "no module" in result.stdout
        listed = packed(tarball)
        assert "gpu/session.log" in listed and "gpu/reproduce-hopper-256.log" in listed
        assert wait_until(lambda: pids.exists() and pids.read_text().strip())  # the first bench stage runs
        stage = int(pids.read_text().split()[0])
        session.terminate()  # SIGTERM, as `kill $(cat OUT/session.pid)`
        assert session.wait(timeout=30) == 143
        assert wait_until(lambda: gone(stage)), "the stage outlived its session"
        assert not (out / "session.pid").exists()
    finally:
        if session.poll() is None:
            os.killpg(session.pid, 9)
            session.wait()


def test_the_first_poll_reports_a_stage_that_failed_before_it_began(tmp_path):
    # reproduce.py fails at once, the bench stage after it runs for a minute; the poll starts only after the
    # failure, as it may when the session's first stage fails in its first moments
    env = fake_bin(tmp_path, 'case "$1" in -c) exit 0;; experiments/reproduce.py) exit 1;; esac; sleep 60')
    out = tmp_path / "gpu"
    session = subprocess.Popen(["bash", SCRIPT, str(out), "reproduce-hopper-256", "bench-ceiling"], env=env,
                               stdout=subprocess.DEVNULL, start_new_session=True)
    try:
        assert wait_until(lambda: (out / "reproduce-hopper-256.rc").exists())
        result = poll(out, tmp_path / "gpu.tgz", timeout=60)  # within a minute: before the bench stage ends
        assert "== poll: a stage failed" in result.stdout and "reproduce-hopper-256: exit 1" in result.stdout
    finally:
        if session.poll() is None:
            os.killpg(session.pid, 9)
            session.wait()


def test_a_poll_returns_when_a_stage_ends_so_its_results_come_back_while_the_next_runs(tmp_path):
    # reproduce.py succeeds at once, every bench runs for a minute
    env = fake_bin(tmp_path, 'case "$1" in -c) exit 0;; experiments/reproduce.py) echo trained; exit 0;; esac; sleep 60')
    out, tarball = tmp_path / "gpu", tmp_path / "gpu.tgz"
    session = subprocess.Popen(["bash", SCRIPT, str(out), "reproduce-hopper-256", "bench-ceiling"], env=env,
                               stdout=subprocess.DEVNULL, start_new_session=True)
    try:
        result = poll(out, tarball)
        assert "== poll: a stage ended" in result.stdout and "reproduce-hopper-256: exit 0" in result.stdout
        assert session.poll() is None  # bench-ceiling still runs
        assert "gpu/reproduce-hopper-256.log" in packed(tarball)
    finally:
        os.killpg(session.pid, 15)
        session.wait(timeout=30)


def test_a_stage_stops_at_its_limit_and_the_session_goes_on(tmp_path):
    env = dict(fake_bin(tmp_path, 'case "$1" in -c) exit 0;; esac; sleep 60'), JTROAC_STAGE_LIMIT="1")
    result = subprocess.run(["bash", SCRIPT, str(tmp_path / "gpu"), "bench-ceiling", "bench-profile-brax"], env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 1
    assert "bench-ceiling (at most 1 s)" in result.stdout
    assert "== bench-ceiling: stopped at its limit of 1 s" in result.stdout
    assert "bench-profile-brax: exit 124" in result.stdout  # the next stage ran, and stopped at the limit too
    assert (tmp_path / "gpu" / "bench-ceiling.rc").read_text().strip() == "124"


def test_the_session_puts_the_repository_and_the_wheels_on_the_path_itself(tmp_path):
    seen = tmp_path / "pythonpath"
    env = fake_bin(tmp_path, f'echo "$PYTHONPATH" >> {seen}')
    env.pop("PYTHONPATH", None)  # a fresh device call's shell
    subprocess.run(["bash", SCRIPT, str(tmp_path / "gpu"), "bench-ceiling"], env=env, check=True, capture_output=True)
    repo = os.path.dirname(os.path.dirname(SCRIPT))
    for line in seen.read_text().splitlines():  # the imports check, then the stage
        assert line.split(":")[:2] == [repo, "/tmp/site"]


def test_a_poll_of_a_finished_session_returns_at_once_and_a_missing_one_is_named(tmp_path, monkeypatch):
    # a poll waits this long for a session's pid; the subprocess limit fails a poll of a finished
    # session (its log is there, its pid gone) that waits for it
    monkeypatch.setenv("JTROAC_POLL_START_WAIT", "600")
    env = fake_bin(tmp_path, "exit 0")
    out = tmp_path / "gpu"
    subprocess.run(["bash", SCRIPT, str(out), "bench-ceiling"], env=env, check=True, capture_output=True)
    finished = poll(out, tmp_path / "gpu.tgz", timeout=60)
    assert "== poll: the session is not running" in finished.stdout and "bench-ceiling: exit 0" in finished.stdout
    monkeypatch.setenv("JTROAC_POLL_START_WAIT", "1")
    missing = poll(tmp_path / "none", tmp_path / "x.tgz", seconds=1, timeout=60)
    assert missing.returncode == 2 and "no session in" in missing.stdout


def test_a_session_whose_packages_do_not_import_stops_at_once_and_says_why(tmp_path):
    env = fake_bin(tmp_path, 'case "$1" in -c) echo "No module named jtroac"; exit 1;; esac')
    result = subprocess.run(["bash", SCRIPT, str(tmp_path / "gpu")], env=env, capture_output=True, text=True)
    assert result.returncode == 2
    assert "cannot import jax, mujoco, brax and jtroac" in result.stdout
    assert "No module named jtroac" in (tmp_path / "gpu" / "device.txt").read_text()
