"""Videos of a trained policy: python -m jtroac.render RUN_DIR --agent NAME --out FILE.mp4.

Rolls one agent's deterministic policy tanh(mu), from the run's latest checkpoint, out in the
run's own MJX environment (on the default JAX device), one episode after another from the start
states that `python -m jtroac.evaluate` draws with the same --seed, and renders every step with
MuJoCo's renderer through the model's tracking camera, each frame marked with the episode's step
count and return so far. An .mp4 (H.264, through imageio-ffmpeg) plays in real time, one frame
per env step; a .gif, whose frame times are whole centiseconds, keeps every few steps so that it
does too (and holds its frames in memory until written: for short clips). Without a display,
MUJOCO_GL=egl (the default here when it is unset) renders headless, on a CPU-only machine
through Mesa's EGL.
"""

from __future__ import annotations

import ctypes.util
import dataclasses
import importlib.util
import math
import os
import sys
from typing import NamedTuple, Optional

import tyro

from jtroac.cli import parse_options
from jtroac.config import DMC_PREFIX, INT32_LIMIT, MJX_ENVS, ConfigError, check, is_integer

FORMATS = (".mp4", ".gif")
MAX_SIDE = 8192  # pixels: beyond what offscreen OpenGL buffers commonly allow
GIF_MIN_FRAME_S = 0.02  # browsers show GIF frames shorter than 2 cs for 10 cs


@dataclasses.dataclass
class Args:
    """Render one agent of a run directory, its deterministic policy tanh(mu), to a video."""

    run_dir: tyro.conf.Positional[str]
    """A run directory written by python -m jtroac.train (on an MJX environment)."""
    out: str
    """The video to write: FILE.mp4 (H.264) or FILE.gif, in an existing directory."""
    agent: Optional[str] = None
    """The agent to render, by name (may be left out when the run has one)."""
    episodes: int = 1
    """Episodes, one after another in one file."""
    seed: int = 12345
    """Seed of the episodes' start states (python -m jtroac.evaluate's with the same --seed)."""
    width: int = 640
    """Frame width in pixels (even, for .mp4)."""
    height: int = 480
    """Frame height in pixels (even, for .mp4)."""
    max_steps: Optional[int] = None
    """Steps per episode at most (default: the run's episode length)."""


class RenderResult(NamedTuple):
    path: str  # the video written
    frames: int  # in the file, every episode's start included
    returns: list  # each episode's return, in order


def render_policy(run_dir: str, out: str, agent: str | None = None, episodes: int = 1, seed: int = 12345,
                  width: int = 640, height: int = 480, max_steps: int | None = None) -> RenderResult:
    """Writes `episodes` episodes of the agent's deterministic policy to `out` (.mp4 or .gif); a
    ConfigError (one line) for an option that does not fit, or a run that cannot be read or
    rendered."""
    from jtroac.rundir import read_config

    check_options(out, episodes, seed, width, height, max_steps)
    saved = read_config(run_dir, option="RUN_DIR")
    name, index = chosen_agent(run_dir, saved, agent)
    choose_gl_backend()
    import jax

    from jtroac.envs import step_keeping_types, strip_weak_types
    from jtroac.evaluate import deterministic_actor, load_policies

    config, agents, program, policy, _ = load_policies(run_dir, saved)
    env = program.env.env  # the raw env under the trainer's AutoReset: episodes end here, not there
    act = deterministic_actor(program, config)
    params, stats = jax.tree_util.tree_map(lambda x: x[index], (policy["actor"], policy["obs_stats"]))
    reset = jax.jit(lambda key: strip_weak_types(env.reset(key)))
    step = jax.jit(lambda params, stats, state: step_keeping_types(env, state, act(params, stats, state.obs)))
    # evaluate's start states: its key for this agent, split into one per episode
    agent_key = jax.random.split(jax.random.PRNGKey(seed), len(agents))[index]
    keys = jax.random.split(agent_key, episodes)
    max_steps = config.episode_length if max_steps is None else max_steps

    model = mj_model_of(env)
    # a DMC task carries its MJX data inside Playground's state; the others' state is the data
    mjx_data = getattr(env, "mjx_data", lambda pipeline_state: pipeline_state)
    # Seconds of simulated time per env step, timestep * frame skip, in float64: Brax's env.dt is
    # float32, and 1 / its 0.008 asks ffmpeg for 124.99999 frames per second.
    frame_skip = round(float(env.dt) / model.opt.timestep)
    dt = model.opt.timestep * frame_skip
    stride = 1 if out.lower().endswith(".mp4") else gif_stride(dt)
    returns, frames = [], 0
    with Frames(model, width, height) as draw, Video(out, 1.0 / (dt * stride)) as video:
        for episode, key in enumerate(keys):
            state, total, steps = reset(key), 0.0, 0
            label = f"{name}  episode {episode + 1}/{episodes}" if episodes > 1 else name
            while True:
                if steps % stride == 0:
                    video.append(draw(mjx_data(state.pipeline_state), f"{label}  step {steps}  return {total:.2f}"))
                    frames += 1
                if steps >= max_steps or float(state.done) > 0:
                    break
                state = step(params, stats, state)
                total, steps = total + float(state.reward), steps + 1
            returns.append(total)
    return RenderResult(out, frames, returns)


def check_options(out, episodes, seed, width, height, max_steps):
    """The options that need no run, checked before anything is read or compiled."""
    from jtroac.rundir import check_not_below_a_file

    check(isinstance(out, (str, os.PathLike)), f"--out must name a {' or '.join(FORMATS)} file, got {out!r}")
    suffix = os.path.splitext(out)[1].lower()
    check(suffix in FORMATS, f"--out must name a {' or '.join(FORMATS)} file, got {out!r}")
    # the render extra's packages, looked for before the policy loads and compiles
    needed = ("imageio", "PIL") + (("imageio_ffmpeg",) if suffix == ".mp4" else ())
    missing = [name for name in needed if importlib.util.find_spec(name) is None]
    check(not missing, f"--out {out} needs {', '.join(missing)}: pip install \"jtroac[render]\"")
    directory = os.path.dirname(os.path.abspath(out))
    check_not_below_a_file(out)
    check(os.path.isdir(directory), f"--out {out}: the directory {directory} does not exist")
    check(not os.path.isdir(out), f"--out {out} is a directory")
    check(os.access(directory, os.W_OK), f"--out {out}: the directory {directory} cannot be written")
    check(is_integer(episodes) and 1 <= episodes < INT32_LIMIT,
          f"--episodes must be an integer >= 1 and below 2**31, got {episodes!r}")
    check(is_integer(seed) and 0 <= seed < 2**32, f"--seed must be an integer in [0, 2**32) (a 32-bit PRNG key), "
          f"got {seed!r}")
    for option, side in (("--width", width), ("--height", height)):
        check(is_integer(side) and 1 <= side <= MAX_SIDE, f"{option} must be an integer in [1, {MAX_SIDE}] pixels, "
              f"got {side!r}")
        # H.264 in yuv420p stores colour at half resolution: odd sides do not encode
        check(suffix != ".mp4" or side % 2 == 0, f"{option} must be even for an .mp4 (H.264), got {side}")
    check(max_steps is None or (is_integer(max_steps) and 1 <= max_steps < INT32_LIMIT),
          f"--max-steps must be an integer >= 1 and below 2**31, got {max_steps!r}")


def chosen_agent(run_dir: str, saved: dict, agent: str | None) -> tuple[str, int]:
    """The agent's name and index in the run (`saved`: its config.json); the run must be on an env
    with a MuJoCo model."""
    from jtroac.rundir import agent_index

    env = saved["config"].get("env")
    check(env in MJX_ENVS or env.startswith(DMC_PREFIX), f"RUN_DIR {run_dir} trained on {env}, which has no "
          f"MuJoCo model to render; the envs that render: {', '.join(MJX_ENVS)} and the {DMC_PREFIX}TASK tasks")
    index = agent_index(saved, agent, run_dir)
    return saved["agents"][index]["name"], index


def choose_gl_backend():
    """MUJOCO_GL, where the user set none, to a headless backend: EGL, else OSMesa. MuJoCo reads it
    when it is first imported; once it is, the backend it chose stays."""
    if "MUJOCO_GL" in os.environ or "mujoco" in sys.modules:
        return
    has_egl = ctypes.util.find_library("EGL") is not None
    os.environ["MUJOCO_GL"] = "egl" if has_egl or ctypes.util.find_library("OSMesa") is None else "osmesa"


def gif_stride(dt: float) -> int:
    """Env steps per GIF frame: frames of at least GIF_MIN_FRAME_S, preferring a stride whose
    frame time is a whole number of centiseconds (GIF's unit), so the GIF plays in real time."""
    shortest = math.ceil(GIF_MIN_FRAME_S / dt - 1e-9)
    for stride in range(shortest, shortest + 10):
        centiseconds = stride * dt * 100
        if abs(centiseconds - round(centiseconds)) <= 0.05 * centiseconds:
            return stride
    return shortest


def mj_model_of(env):
    """The C model of the env: the Gymnasium tasks keep it, Brax's keep it in their System."""
    import copy

    model = getattr(env, "mj_model", None)
    # A copy: its offscreen buffer is resized for the frames, leaving the env's own model as it was.
    return copy.copy(model if model is not None else env.sys.mj_model)


class Frames:
    """draw(mjx_data, text) -> an RGB frame [height, width, 3] of the state, with `text` on it."""

    def __init__(self, model, width: int, height: int):
        import mujoco
        from PIL import ImageFont

        self.model, self.width, self.height = model, width, height
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self.data = mujoco.MjData(model)
        self.camera = tracking_camera(model)
        self.font = ImageFont.load_default(size=max(10, height // 28))
        self.renderer = opened_renderer(model, width, height)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.renderer.close()  # now, not at interpreter exit, when EGL is already torn down

    def __call__(self, mjx_data, text: str):
        from mujoco import mjx
        from PIL import Image, ImageDraw

        # MJX's state as it is, no mj_forward: the poses its step computed, one physics substep
        # before its final qpos, are what its observation and reward saw.
        mjx.get_data_into(self.data, self.model, mjx_data)
        self.renderer.update_scene(self.data, self.camera)
        image = Image.fromarray(self.renderer.render())
        margin = max(4, self.height // 80)
        ImageDraw.Draw(image).text((margin, margin), text, fill="white", font=self.font, stroke_width=1,
                                   stroke_fill="black")
        return image


def opened_renderer(model, width: int, height: int):
    """mujoco.Renderer, or a ConfigError naming the GL backend where no OpenGL context opens."""
    import gc
    import warnings

    import mujoco

    failure, hook = None, sys.unraisablehook
    # A backend that cannot start warns (GLFW without a display), and the half-made context
    # fails again in __del__ as it is freed: one line below says it all.
    sys.unraisablehook = lambda unraisable: None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                return mujoco.Renderer(model, height, width)
            except Exception as error:  # the GL libraries raise what they raise
                failure = (str(error).strip().splitlines() or [type(error).__name__])[0]
            gc.collect()  # the failed context, freed here while its __del__'s error is ignored
    finally:
        sys.unraisablehook = hook
    raise ConfigError(f"cannot render with MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} ({failure}); without a "
                      "display set MUJOCO_GL=egl (Mesa's libEGL on a CPU-only machine) or osmesa, before mujoco is "
                      "imported")


def tracking_camera(model):
    """The model's own camera that follows the body, if it has one; else one tracking the root body."""
    import mujoco

    camera = mujoco.MjvCamera()
    following = (mujoco.mjtCamLight.mjCAMLIGHT_TRACK, mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM)
    own = [i for i in range(model.ncam) if model.cam_mode[i] in following]
    if own:
        camera.type, camera.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, own[0]
    else:
        mujoco.mjv_defaultFreeCamera(model, camera)
        camera.type, camera.trackbodyid = mujoco.mjtCamera.mjCAMERA_TRACKING, min(1, model.nbody - 1)
    return camera


class Video:
    """append(PIL image) to a video at `fps`, written to a temporary file beside `path` and
    renamed into place when complete: an interrupted render leaves no half-written video."""

    def __init__(self, path: str, fps: float):
        import imageio.v2 as imageio

        self.path = path
        stem, suffix = os.path.splitext(path)
        self.partial = f"{stem}.partial{suffix}"
        if suffix.lower() == ".mp4":
            # macro_block_size 1: frames as given (sides are checked even), not padded to 16
            self.writer = imageio.get_writer(self.partial, fps=fps, codec="libx264", macro_block_size=1)
        else:
            self.writer = imageio.get_writer(self.partial, mode="I", duration=1000.0 / fps, loop=0)

    def __enter__(self):
        return self

    def append(self, image):
        import numpy as np

        self.writer.append_data(np.asarray(image))

    def __exit__(self, exc_type, *exc):
        self.writer.close()
        if exc_type is None:
            os.replace(self.partial, self.path)
        elif os.path.exists(self.partial):
            os.remove(self.partial)


def main(argv=None) -> int:
    try:
        args = parse_options(Args, argv, "python -m jtroac.render")
        result = render_policy(args.run_dir, args.out, args.agent, args.episodes, args.seed, args.width, args.height,
                               args.max_steps)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    returns = ", ".join(f"{r:.1f}" for r in result.returns)
    print(f"{result.path}: {result.frames} frames, {len(result.returns)} episode(s), returns {returns}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
