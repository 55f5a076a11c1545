"""python -m jtroac.render: videos of a run's deterministic policy, and its one-line refusals.

Training even a few steps of an MJX env compiles for minutes on a CPU, so the run directories
here are written as the trainer writes them (config.json through RunWriter, a policy checkpoint
through checkpoint.save) around freshly initialised, untrained agents: only the shapes are
traced, nothing of the training program is compiled.
"""

import os
import re
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pytest

from jtroac.config import MJX_ENVS, ConfigError
from jtroac.render import main as render_main

STEPS, WIDTH, HEIGHT = 6, 162, 98  # even sides, neither a multiple of 16: written as given


def untrained_run(out, env: str, algos=("sac",)):
    """A run directory of untrained agents on `env`, with one checkpoint of their policies."""
    import jax

    from jtroac import checkpoint
    from jtroac.config import Config
    from jtroac.program import make_train
    from jtroac.rundir import RunWriter, checkpoint_dir
    from jtroac.sweep import make_agents, stack

    config = Config(env=env, total_steps=20, epoch_steps=20, warmup=10, hidden=(8, 8), batch_size=8,
                    episode_length=50, eval_episodes=1)
    agents = make_agents(algos)
    program = make_train(config)
    keys, hparams = stack(agents)
    shapes = jax.eval_shape(jax.vmap(program.init), keys, hparams)
    states = jax.tree_util.tree_map(lambda x: np.zeros(x.shape, x.dtype), shapes)
    obs = np.zeros((len(agents), program.env.observation_size), np.float32)
    actors = jax.vmap(program.nets.actor.init)(keys, obs)  # the actors as training starts them
    states = states.replace(learner=states.learner.replace(actor_params=actors))
    RunWriter(str(out), config, agents)
    checkpoint.save(checkpoint.manager(checkpoint_dir(str(out))), 1, states, with_buffer=False)
    return out


@pytest.fixture(scope="module")
def hopper_run(tmp_path_factory):
    return untrained_run(tmp_path_factory.mktemp("render") / "hopper", "hopper", ("sac", "troac"))


def without_mujoco_gl():
    """The environment with MUJOCO_GL unset: the command picks its own headless default."""
    return {key: value for key, value in os.environ.items() if key != "MUJOCO_GL"}


def frames_of(path):
    with imageio.get_reader(path) as reader:
        return [np.asarray(frame) for frame in reader]  # not list(reader): its length is inf


@pytest.mark.slow
def test_an_untrained_mjx_hopper_renders_to_an_mp4_of_every_step(hopper_run, tmp_path):
    out = tmp_path / "hopper.mp4"
    done = subprocess.run([sys.executable, "-m", "jtroac.render", str(hopper_run), "--agent", "troac-seed0", "--out",
                           str(out), "--episodes", "2", "--max-steps", str(STEPS), "--width", str(WIDTH), "--height",
                           str(HEIGHT)], capture_output=True, text=True, env=without_mujoco_gl(), timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    # every step of both episodes and each one's start state: the hopper cannot fall in 6 steps
    expected = 2 * (STEPS + 1)
    line = done.stdout.strip().splitlines()[-1]
    assert re.fullmatch(rf"{re.escape(str(out))}: {expected} frames, 2 episode\(s\), returns -?\d+\.\d, -?\d+\.\d",
                        line), line
    frames = frames_of(out)
    assert len(frames) == expected
    assert all(frame.shape == (HEIGHT, WIDTH, 3) for frame in frames)
    with imageio.get_reader(out) as reader:
        assert reader.get_meta_data()["fps"] == pytest.approx(125)  # real time: Brax's hopper steps 4 x 2 ms
    assert frames[0].std() > 10  # a scene, not a blank buffer
    assert not (tmp_path / "hopper.partial.mp4").exists()


@pytest.mark.slow
def test_a_deepmind_control_task_renders_from_its_playground_model(tmp_path):
    run, out = untrained_run(tmp_path / "cartpole", "dmc:CartpoleBalance"), tmp_path / "cartpole.gif"
    done = subprocess.run([sys.executable, "-m", "jtroac.render", str(run), "--out", str(out), "--max-steps", "10",
                           "--width", "64", "--height", "48"], capture_output=True, text=True, env=without_mujoco_gl(),
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    frames = frames_of(out)
    # a GIF frame per 2 steps of 10 ms (its shortest whole centiseconds of at least 20 ms), the start included
    assert len(frames) == 6 and frames[0].shape[:2] == (48, 64)
    assert done.stdout.strip().splitlines()[-1].startswith(f"{out}: 6 frames, 1 episode(s), returns ")
    assert frames[0].std() > 10


def test_missing_video_packages_are_named_before_the_policy_loads(hopper_run, tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a))
    out = tmp_path / "x.mp4"
    assert error_of(capsys, hopper_run, "--out", out, "--agent", "sac-seed0") == (
        f'error: --out {out} needs imageio_ffmpeg: pip install "jtroac[render]"')


def test_a_gif_keeps_every_few_steps_at_whole_centiseconds(tmp_path):
    from PIL import Image

    from jtroac.render import Video, gif_stride

    # Brax's and Gymnasium's step lengths: 8 ms (hopper, walker2d), 15 ms (humanoid), 50 ms (the others)
    assert [gif_stride(dt) for dt in (0.008, 0.015, 0.05)] == [5, 2, 1]
    with Video(str(tmp_path / "x.gif"), fps=1 / (0.008 * 5)) as video:
        for shade in (0, 120, 240):
            video.append(Image.new("RGB", (81, 61), (shade, shade, shade)))
    frames = frames_of(tmp_path / "x.gif")
    assert len(frames) == 3 and frames[0].shape[:2] == (61, 81)
    assert Image.open(tmp_path / "x.gif").info["duration"] == 40


def test_an_interrupted_video_leaves_no_file(tmp_path):
    from PIL import Image

    from jtroac.render import Video

    with pytest.raises(KeyboardInterrupt):
        with Video(str(tmp_path / "x.mp4"), fps=25) as video:
            video.append(Image.new("RGB", (64, 48)))
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


DRAW_TWICE = """
import sys
import numpy as np
from jtroac.render import Frames, choose_gl_backend
choose_gl_backend()
import mujoco
from mujoco import mjx
from jtroac.gymnasium_envs import model_path
model = mujoco.MjModel.from_xml_path(model_path("Hopper-v5"))
data = mujoco.MjData(model)
mujoco.mj_forward(model, data)
with Frames(model, 200, 120) as draw:
    first, second = (np.asarray(draw(mjx.put_data(model, data), text)) for text in sys.argv[2:])
np.savez(sys.argv[1], first=first, second=second)
"""


def test_each_frame_carries_its_text_in_the_top_left_corner_only(tmp_path):
    done = subprocess.run([sys.executable, "-c", DRAW_TWICE, tmp_path / "frames.npz", "step 1  return 0.50",
                           "step 2  return 1.25"], capture_output=True, text=True, env=without_mujoco_gl(), timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    frames = np.load(tmp_path / "frames.npz")
    first, second = frames["first"], frames["second"]
    assert first.shape == (120, 200, 3)
    rows, columns = np.nonzero((first != second).any(-1))  # the same state: only the text differs
    assert rows.size > 0 and rows.max() < 120 // 4 and columns.max() < 200 // 2, (rows, columns)


def error_of(capsys, *argv) -> str:
    assert render_main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    return err.strip()


def test_a_pendulum_run_is_refused_naming_the_envs_that_render(tmp_path, capsys):
    run = untrained_run(tmp_path / "pendulum", "pendulum")
    assert error_of(capsys, run, "--out", tmp_path / "p.mp4") == (
        f"error: RUN_DIR {run} trained on pendulum, which has no MuJoCo model to render; the envs that render: "
        f"{', '.join(MJX_ENVS)} and the dmc:TASK tasks")
    assert "hopper" in MJX_ENVS and "Hopper-v5" in MJX_ENVS


def test_the_agent_must_be_named_where_there_are_several_and_must_exist(hopper_run, tmp_path, capsys):
    run, out = hopper_run, tmp_path / "x.mp4"
    assert error_of(capsys, run, "--out", out) == f"error: --agent is needed: RUN_DIR {run} has 2 agents, sac-seed0, troac-seed0"
    assert error_of(capsys, run, "--out", out, "--agent", "oac") == (
        f"error: --agent oac: no such agent in RUN_DIR {run}; its agents: sac-seed0, troac-seed0")
    assert not out.exists()


def test_bad_paths_and_options_are_refused_in_one_line(hopper_run, tmp_path, capsys):
    run = hopper_run
    assert error_of(capsys, tmp_path, "--out", tmp_path / "x.mp4") == (
        f"error: RUN_DIR {tmp_path}: not a run directory (no config.json)")
    assert error_of(capsys, run, "--out", tmp_path / "x.avi") == (
        f"error: --out must name a .mp4 or .gif file, got {str(tmp_path / 'x.avi')!r}")
    assert error_of(capsys, run, "--out", tmp_path / "nowhere" / "x.mp4") == (
        f"error: --out {tmp_path / 'nowhere' / 'x.mp4'}: the directory {tmp_path / 'nowhere'} does not exist")
    assert error_of(capsys, run, "--out", tmp_path / "x.mp4", "--width", 81) == (
        "error: --width must be even for an .mp4 (H.264), got 81")
    assert error_of(capsys, run, "--out", tmp_path / "x.mp4", "--max-steps", 0) == (
        "error: --max-steps must be an integer >= 1 and below 2**31, got 0")
    assert error_of(capsys, run, "--out", tmp_path / "x.mp4", "--episodes", 0) == (
        "error: --episodes must be an integer >= 1 and below 2**31, got 0")


def test_a_run_without_a_checkpoint_is_refused_in_one_line(hopper_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "no-checkpoint"
    shutil.copytree(hopper_run, run, ignore=shutil.ignore_patterns("checkpoints"))
    error = error_of(capsys, run, "--out", tmp_path / "x.mp4", "--agent", "sac-seed0")
    assert error.startswith(f"error: RUN_DIR {run}: no checkpoint in "), error


def test_the_python_api_names_values_of_the_wrong_type_before_reading_the_run(tmp_path):
    from jtroac.render import render_policy

    out = str(tmp_path / "x.mp4")
    (tmp_path / "afile").write_text("")
    for kwargs, message in (({"episodes": 1.5}, "--episodes must be an integer >= 1 and below 2**31, got 1.5"),
                            ({"seed": "1"}, "--seed must be an integer in [0, 2**32) (a 32-bit PRNG key), got '1'"),
                            ({"width": 64.0}, "--width must be an integer in [1, 8192] pixels, got 64.0"),
                            ({"max_steps": 1.5}, "--max-steps must be an integer >= 1 and below 2**31, got 1.5"),
                            ({"out": None}, "--out must name a .mp4 or .gif file, got None"),
                            ({"out": str(tmp_path / "afile" / "v.mp4")}, f"{tmp_path / 'afile'} is a file, not a directory")):
        with pytest.raises(ConfigError) as error:
            render_policy(str(tmp_path / "no-run"), **{"out": out, **kwargs})
        assert message in str(error.value), (kwargs, str(error.value))
