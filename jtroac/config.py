"""The static configuration of a run (shapes and loop lengths), validated where it is built.

Everything here is plain Python, without JAX, so that the command line answers `--help` and
refuses a bad option at once. The vmappable hyperparameters live in `jtroac.hparams`. Defaults
are the paper's Appendix B; `PRESETS` names other published settings as data.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import numbers
import re
import typing

ALGOS = ("sac", "oac", "troac")
BRAX_ENVS = ("hopper", "halfcheetah", "ant", "walker2d", "humanoid")  # Brax's MJX versions
GYMNASIUM_ENVS = ("Hopper-v5", "HalfCheetah-v5", "Ant-v5", "Walker2d-v5")  # Gymnasium's own models, on MJX
MJX_ENVS = BRAX_ENVS + GYMNASIUM_ENVS
ENVS = MJX_ENVS + ("pendulum",)  # pendulum: a pure-JAX task that learns on a CPU in a minute
PHYSICS = ("brax", "fast")
# MJX's two implementations of the same physics: its own JAX code, and MuJoCo Warp (jtroac.warp_physics).
PHYSICS_IMPLS = ("jax", "warp")
# Tasks that MuJoCo Warp cannot run as jtroac defines them, and why.
NOT_ON_WARP = {
    "Ant-v5": "Ant-v5's reward and observation take the contact forces of MJX's rne_postconstraint, which only "
              "MJX's jax implementation has",
}
# jax's default_matmul_precision for the trainer's float32 matmuls. On NVIDIA GPUs from Ampere on,
# default and high run them in TF32 (10-bit mantissa), highest in full float32; CPUs always do the latter.
# default: on hopper full float32 cost 1.38x the training time and moved only the share of states
# where TROAC's search rejects every candidate (0.12 % to 0.013 %; docs/benchmarks.md).
MATMUL_PRECISIONS = ("default", "high", "highest")
# Gymnasium tasks that MJX cannot run as Gymnasium defines them, and why (jtroac.gymnasium_envs).
NOT_ON_MJX = {
    "Humanoid-v5": ": Humanoid-v5's model asks for MuJoCo's PGS solver, which MJX lacks",
}
# MuJoCo Playground's DeepMind Control Suite tasks, as --env dmc:NAME (jtroac.dmc_envs), on MJX's JAX
# implementation. Named here, not read from Playground's registry, so that a command line is checked
# without importing it (tests/test_dmc_envs.py checks the names against the registry).
DMC_PREFIX = "dmc:"
DMC_TASKS = (
    "AcrobotSwingup", "AcrobotSwingupSparse", "BallInCup", "CartpoleBalance", "CartpoleBalanceSparse",
    "CartpoleSwingup", "CartpoleSwingupSparse", "CheetahRun", "FingerSpin", "FingerTurnEasy", "FingerTurnHard",
    "FishSwim", "HopperHop", "HopperStand", "HumanoidStand", "HumanoidWalk", "HumanoidRun", "PendulumSwingup",
    "PointMass", "SwimmerSwimmer6", "WalkerRun", "WalkerStand", "WalkerWalk",
)
DMC_ENVS = tuple(DMC_PREFIX + task for task in DMC_TASKS)
# Playground's DMC tasks that do not run here, and why.
DMC_NOT_OFFERED = {
    task: "it fails to load: playground 0.2's reacher compares MuJoCo versions as strings ('3.17.0' < "
          "'3.3.0'), so it calls MjSpec.find_body, which MuJoCo has replaced by MjSpec.body"
    for task in ("ReacherEasy", "ReacherHard")
}
DMC_EPISODE_LENGTH = 1000  # Playground's episode_length for every DMC task
DMC_INSTALL = 'pip install "jtroac[dmc]"'
MIN_CRITICS, MAX_CRITICS = 2, 64  # --critics: the ensemble's size
INT32_LIMIT = 2**31  # the trainer counts steps, episodes and rows in int32
HISTOGRAM_BINS = 41  # the action histograms: 41 equal bins on [-1, 1]
# The histogram of the trust region's ratio rho (jtroac.trust_region): 12 equal bins on [-1, 2],
# with one below and one above (rho = 1: the UCB's linearisation was exact; rho < 0: the step lowered it).
RHO_EDGES = tuple(-1.0 + 0.25 * i for i in range(13))


class ConfigError(ValueError):
    """A configuration or hyperparameter that cannot run: one line naming the option and its valid values."""


def check(condition: bool, message: str):
    if not condition:
        raise ConfigError(message)


def group_of(agent: str) -> str:
    """An agent's name without its seed, the algorithm and grid point its seeds share:
    'troac-alpha0.3-seed2' -> 'troac-alpha0.3'. (jtroac.sweep names agents.)"""
    return re.sub(r"-seed\d+$", "", agent)


def default_episode_length(env: str) -> int:
    """Gymnasium's time limits: 1000 steps for the locomotion tasks, 200 for Pendulum-v1; a DMC
    task's own (Playground's episode_length: 1000 for each)."""
    return 200 if env == "pendulum" else DMC_EPISODE_LENGTH if env.startswith(DMC_PREFIX) else 1000


def dmc_install_error(env: str) -> str:
    return f"--env {env} needs MuJoCo Playground, which is not installed: {DMC_INSTALL}"


def env_error(env: str) -> str | None:
    """Why `env` cannot be trained on (one line naming the choices), or None. A dmc: task is
    checked against DMC_TASKS, and Playground is looked for without importing it."""
    if not env.startswith(DMC_PREFIX):
        if env in ENVS:
            return None
        return (f"--env must be one of {', '.join(ENVS)}, or {DMC_PREFIX}TASK for a DeepMind Control Suite task "
                f"(e.g. {DMC_PREFIX}CheetahRun), got {env!r}" + NOT_ON_MJX.get(env, ""))
    task = env[len(DMC_PREFIX):]
    if task not in DMC_TASKS:
        reason = f": {DMC_NOT_OFFERED[task]}" if task in DMC_NOT_OFFERED else ""
        return f"--env must be one of {', '.join(DMC_ENVS)} for a DeepMind Control Suite task, got {env!r}{reason}"
    if importlib.util.find_spec("mujoco_playground") is None:
        return dmc_install_error(env)
    return None


def physics_error(env: str, physics: str) -> str | None:
    """Why `physics` cannot be used with `env` (one line naming the choices), or None."""
    if physics not in PHYSICS:
        return f"--physics must be one of {', '.join(PHYSICS)}, got {physics!r}"
    if physics != "brax" and env.startswith(DMC_PREFIX):
        return (f"--physics {physics} rewrites the MJX solver options of Brax's and Gymnasium's tasks, and {env} "
                "keeps its DeepMind Control Suite model's own: only --physics brax applies to it")
    if physics != "brax" and env not in MJX_ENVS:
        return f"--physics {physics} sets MJX's solver, and {env} has none: only --physics brax applies to it"
    return None


def physics_impl_error(env: str, impl: str) -> str | None:
    """Why `impl` cannot step `env`'s physics (one line naming the choices), or None. Whether warp-lang
    is installed is asked where the physics is built (jtroac.warp_physics.unavailable)."""
    if impl not in PHYSICS_IMPLS:
        return f"--physics-impl must be one of {', '.join(PHYSICS_IMPLS)}, got {impl!r}"
    if impl == "warp" and env not in MJX_ENVS:
        on_warp = [name for name in MJX_ENVS if name not in NOT_ON_WARP]
        return f"--physics-impl warp runs the tasks {', '.join(on_warp)}; {env} has only --physics-impl jax"
    if impl == "warp" and env in NOT_ON_WARP:
        return f"--physics-impl warp cannot run {env}: {NOT_ON_WARP[env]}; use --physics-impl jax"
    return None


def field_option(field: str) -> str:
    """The option that sets a Config field, for messages."""
    return {"total_steps": "--steps", "k_max": "--K (its largest for TROAC)"}.get(field, "--" + field.replace("_", "-"))


def is_integer(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclasses.dataclass(frozen=True)
class Config:
    """Everything that sets a shape or a loop length, hence is static under jit. A field left
    None takes the default that depends on the others (see each)."""

    env: str = "hopper"
    total_steps: int = 1_500_000  # env steps per agent, warm-up included: a multiple of epoch_steps
    num_envs: int = 1  # environments per agent (the paper: 1)
    utd: float = 1.0  # gradient steps per environment step; num_envs * utd must be whole
    batch_size: int = 256  # Appendix B
    buffer_size: int | None = None  # replay capacity per agent; None: min(1e6 (Appendix B), total_steps)
    warmup: int = 10_000  # Appendix B: warm-up transitions, from the unshifted policy
    hidden: tuple[int, ...] = (256, 256)  # Appendix B: [256, 256] ReLU
    episode_length: int | None = None  # None: Gym's time limit (1000; pendulum 200), a dmc: task's own
    epoch_steps: int = 30_000  # env steps per agent per epoch (50 epochs make 1.5M); capped at total_steps
    eval_episodes: int = 10  # Appendix B: episodes per evaluation, run as one batch
    k_max: int = 10  # largest K of the run: the line-search histogram has k_max + 2 bins
    physics: str = "brax"  # 'brax' as Brax defines the env; 'fast' Brax's MJX ant solver settings
    physics_impl: str = "jax"  # one of PHYSICS_IMPLS: MJX's jax implementation, or MuJoCo Warp's
    normalize_observations: bool = False  # running mean/std of observations (Brax's option; not the paper's)
    matmul_precision: str = "default"  # one of MATMUL_PRECISIONS
    critics: int = 2  # members of the critic ensemble (the paper's twin critics: 2)

    def __post_init__(self):
        self._check_types()
        derived = {
            "hidden": tuple(self.hidden),
            "buffer_size": min(1_000_000, self.total_steps) if self.buffer_size is None else self.buffer_size,
            "episode_length": (default_episode_length(self.env) if self.episode_length is None
                               else self.episode_length),
            "epoch_steps": min(self.epoch_steps, self.total_steps),
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)
        self._validate()

    def _check_types(self):
        """Each field of the type it is declared with (the Python API takes what the command line
        would have parsed): a float where a shape is counted, or a string for a number, would
        otherwise fail deep inside JAX, or be taken for True."""
        hints = typing.get_type_hints(Config)
        for field in dataclasses.fields(self):
            value, hint = getattr(self, field.name), hints[field.name]
            optional = type(None) in typing.get_args(hint)  # `int | None`: None takes the derived default
            if value is None and optional:
                continue
            if typing.get_origin(hint) is tuple:
                fits = isinstance(value, (tuple, list)) and all(is_integer(w) for w in value)
                wanted = "a sequence of integers"
            else:
                kind = typing.get_args(hint)[0] if optional else hint
                fits = {int: is_integer, float: is_number, str: lambda v: isinstance(v, str),
                        bool: lambda v: isinstance(v, bool)}[kind](value)
                wanted = {int: "an integer", float: "a number", str: "a string", bool: "True or False"}[kind]
            check(fits, f"{field_option(field.name)} must be {wanted}, got {value!r}")

    def _validate(self):
        error = env_error(self.env)
        check(error is None, error)
        error = physics_error(self.env, self.physics) or physics_impl_error(self.env, self.physics_impl)
        check(error is None, error)
        check(self.matmul_precision in MATMUL_PRECISIONS, f"--matmul-precision must be one of "
              f"{', '.join(MATMUL_PRECISIONS)}, got {self.matmul_precision!r}")
        # first: a count past int32 would be blamed on a default it outgrows
        for option, value in (("--steps", self.total_steps), ("--num-envs", self.num_envs),
                              ("--epoch-steps", self.epoch_steps), ("--batch-size", self.batch_size),
                              ("--buffer-size", self.buffer_size), ("--episode-length", self.episode_length),
                              ("--eval-episodes", self.eval_episodes)):
            check(value < INT32_LIMIT, f"{option} must be below 2**31 (the trainer counts in int32), got {value}")
        check(self.num_envs >= 1, f"--num-envs must be >= 1, got {self.num_envs}")
        check(0 < self.utd < math.inf, f"--utd must be a finite number > 0, got {self.utd:g}")
        updates = self.num_envs * self.utd
        check(updates >= 1 and math.isclose(updates, round(updates)),
              f"--num-envs * --utd must be a whole number >= 1 (gradient steps per vector step), "
              f"got {self.num_envs} * {self.utd:g} = {updates:g}")
        check(self.warmup >= 0, f"--warmup must be >= 0, got {self.warmup}")
        check(self.total_steps > 0, f"--steps must be > 0, got {self.total_steps}")
        check(self.total_steps >= self.warmup, f"--steps must be at least --warmup ({self.warmup}), got {self.total_steps}")
        check(self.epoch_steps > 0, f"--epoch-steps must be > 0, got {self.epoch_steps}")
        check(self.epoch_steps % self.num_envs == 0,
              f"--epoch-steps must be a multiple of --num-envs ({self.num_envs}), got {self.epoch_steps}")
        check(self.total_steps % self.epoch_steps == 0,
              f"--steps must be a multiple of --epoch-steps ({self.epoch_steps}), got {self.total_steps}")
        check(self.batch_size >= 1, f"--batch-size must be >= 1, got {self.batch_size}")
        check(self.buffer_size >= self.num_envs,
              f"--buffer-size must be at least --num-envs ({self.num_envs}), got {self.buffer_size}")
        check(self.eval_episodes >= 1, f"--eval-episodes must be >= 1, got {self.eval_episodes}")
        check(bool(self.hidden) and all(w >= 1 for w in self.hidden), f"--hidden must be positive widths, got {self.hidden}")
        check(MIN_CRITICS <= self.critics <= MAX_CRITICS,
              f"--critics must be an integer in [{MIN_CRITICS}, {MAX_CRITICS}] (an ensemble needs two members to "
              f"disagree), got {self.critics!r}")
        check(self.episode_length >= 1, f"--episode-length must be >= 1, got {self.episode_length}")
        check(0 <= self.k_max <= MAX_K, f"--K must be in [0, {MAX_K}] (the j histogram keeps K + 2 counts per agent), "
              f"got {self.k_max}")

    @property
    def updates_per_step(self) -> int:
        """Gradient steps per vector step (num_envs * utd, validated to be whole)."""
        return int(round(self.num_envs * self.utd))

    @property
    def num_epochs(self) -> int:
        return self.total_steps // self.epoch_steps

    @property
    def steps_per_epoch(self) -> int:
        """Vector steps per epoch."""
        return self.epoch_steps // self.num_envs


# The largest K: the j histogram of every agent has K + 2 bins (j = 0..K and the fallback).
MAX_K = 1000


@dataclasses.dataclass(frozen=True)
class Preset:
    """Published settings as data: Config fields and HParams fields (`lr` sets all three rates)."""

    description: str
    config: dict
    hparams: dict


PRESETS = {
    "paper": Preset("the TROAC paper's Appendix B: 1 env per agent, one gradient step per env step", {}, {}),
    # brax/training/agents/sac's published hopper settings: 128 envs, batch 512, 64 gradient steps
    # per 128-env step, min_replay_size 8192, discounting 0.997, learning rate 6e-4, reward scaling 30.
    # Epochs of 128 000 steps (1000 vector steps), 12 of them: about the paper's 1.5M.
    "brax-hopper": Preset(
        "Brax's published SAC settings for hopper",
        {"num_envs": 128, "utd": 0.5, "batch_size": 512, "warmup": 8192, "normalize_observations": True,
         "total_steps": 1_536_000, "epoch_steps": 128_000},
        {"gamma": 0.997, "lr": 6e-4, "reward_scale": 30.0},
    ),
}


def preset_config(name: str, **fields) -> Config:
    """The preset's Config, with `fields` given explicitly taking precedence."""
    check(name in PRESETS, f"--preset must be one of {', '.join(PRESETS)}, got {name!r}")
    known = [field.name for field in dataclasses.fields(Config)]
    unknown = [field for field in fields if field not in known]
    check(not unknown, f"no such Config field: {', '.join(unknown)}; the fields: {', '.join(known)}")
    return Config(**{**PRESETS[name].config, **fields})
