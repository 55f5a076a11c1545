"""experiments/gpu_session.sh, run with a stand-in python3 that records its arguments: every
stage runs, in order, and every command it would give the GPU parses and validates, so that a
typo is found here and not in a scarce GPU lease."""

import os
import re
import subprocess

import bench  # experiments/ is on the path: conftest.py
import reproduce
from jtroac.cli import ALGOS

SCRIPT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments", "gpu_session.sh")


def recorded_commands(tmp_path) -> tuple[list[list[str]], str]:
    bin_dir, calls = tmp_path / "bin", tmp_path / "calls.txt"
    bin_dir.mkdir()
    for name in ("python3", "nvidia-smi"):
        fake = bin_dir / name
        fake.write_text(f'#!/bin/sh\necho "{name} $*" >> {calls}\n')
        fake.chmod(0o755)
    env = dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}")
    result = subprocess.run(["bash", SCRIPT, str(tmp_path / "gpu")], env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    lines = calls.read_text().splitlines()
    return [line.split()[1:] for line in lines if line.startswith("python3 experiments/")], result.stdout


def test_every_stage_runs_once_in_order_and_its_command_validates(tmp_path, capsys):
    commands, log = recorded_commands(tmp_path)
    stages = re.search(r'^stages="([^"]*)"', open(SCRIPT).read(), re.M).group(1).split()
    assert re.findall(r"^== \S+ (\S+): exit 0", log, re.M) == stages
    assert len(commands) == len(stages)
    for command in commands:
        script, args = command[0], command[1:]
        if script == "experiments/reproduce.py":
            assert reproduce.main(args + ["--check"]) == 0, " ".join(command)
        else:
            assert script == "experiments/bench.py"
            values = dict(zip(args[::2], args[1::2]))
            assert set(values["--parts"].split(",")) <= set(bench.PARTS), " ".join(command)
            assert set(values.get("--algos", "sac").split(",")) <= set(ALGOS), " ".join(command)
    assert "error" not in capsys.readouterr().err


def test_a_stage_that_does_not_exist_is_refused(tmp_path):
    result = subprocess.run(["bash", SCRIPT, str(tmp_path / "gpu"), "bench-paper", "reproduce-everything"],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert "unknown stage 'reproduce-everything'" in result.stdout
