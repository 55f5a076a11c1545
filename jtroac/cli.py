"""The trainer's command line: typed options (tyro), translated into Config, agents and the
host loop's options. Validation lives where those are built (jtroac.config, jtroac.hparams,
jtroac.sweep, jtroac.loop); this module adds none of its own. Importing it needs no JAX, so
`--help` answers at once.

Options that take several values (`--algo sac oac troac`, `--delta 5 23.53`) make a grid;
every combination times every seed is one agent of the same compiled program.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import os
import sys
import time
from typing import Optional

from jtroac.config import PRESETS, Config, ConfigError, check


@dataclasses.dataclass
class Args:
    """Train SAC, OAC or TROAC on an MJX locomotion task (or pendulum), many agents in one program.
    The options that take several values (--algo, --delta, --beta-ub, --beta-lb, --alpha, --K,
    --gamma, --tau, --lr, --reward-scale, --targets, --delta-rule and the adaptive delta's) make a
    grid: --delta 5 23.53 trains each value."""

    algo: tuple[str, ...] = ("troac",)
    """sac, oac or troac; several train each (e.g. --algo sac oac troac)."""
    env: str = "hopper"
    """Gymnasium's Hopper-v5, HalfCheetah-v5, Ant-v5, Walker2d-v5 (on MJX, to compare with the paper);
    Brax's hopper, halfcheetah, ant, walker2d, humanoid (MJX); dmc:TASK, a DeepMind Control Suite task of
    MuJoCo Playground on MJX (e.g. dmc:CheetahRun, dmc:WalkerWalk, dmc:HopperHop; pip install "jtroac[dmc]");
    or pendulum (pure JAX, for CPUs)."""
    preset: str = "paper"
    """paper: Appendix B, 1 env per agent, one gradient step per env step; brax-hopper: Brax's published
    hopper settings (128 envs, --utd 0.5, batch 512, warm-up 8192, gamma 0.997, lr 6e-4, reward scale 30,
    normalised observations). Options given explicitly override the preset's."""
    seeds: int = 1
    """Independent agents per algorithm and grid point, vmapped in one compiled program."""
    seed: int = 0
    """First seed; agent i uses seed + i, so an agent draws the same random numbers alone or in a sweep."""
    steps: int = 1_500_000
    """Environment steps per agent, warm-up included (paper: 1.5M)."""
    out: Optional[str] = None
    """Run directory; unset (None): runs/ENV-ALGO-TIMESTAMP."""
    num_envs: int = 1
    """Environments per agent (paper: 1)."""
    utd: float = 1.0
    """Gradient steps per environment step; num-envs * utd must be a whole number."""
    epoch_steps: int = 30_000
    """Environment steps per agent between evaluations and logs (paper: 30 000, 50 epochs)."""
    episode_length: Optional[int] = None
    """Time limit in steps; unset (None): 1000, or 200 for pendulum."""
    warmup: int = 10_000
    """Warm-up transitions from the unshifted policy, no gradient steps; a multiple of --num-envs, rounded up."""
    batch_size: int = 256
    """Transitions per gradient step, sampled with replacement (paper: 256)."""
    buffer_size: Optional[int] = None
    """Replay capacity per agent; unset (None): min(1e6, steps)."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of actor and critics."""
    eval_episodes: int = 10
    """Episodes of the deterministic policy tanh(mu) per evaluation, one batch, after every epoch."""
    physics: str = "brax"
    """brax: the env as Brax defines it; fast: Newton, 1 iteration, 4 line-search iterations, no Euler damping."""
    physics_impl: str = "jax"
    """MJX's implementation of the physics: jax, or warp (MuJoCo Warp's kernels: needs warp-lang, one GPU)."""
    matmul_precision: str = "default"
    """float32 matmuls: default or high (TF32 on NVIDIA GPUs), highest (full float32, slower)."""
    delta: tuple[float, ...] = (23.5298,)
    """KL bound of the optimistic shift (Eq. 3); ignored by sac. A grid."""
    beta_ub: tuple[float, ...] = (4.66,)
    """Optimism of the exploration UCB (Eq. 1); ignored by sac. A grid."""
    beta_lb: tuple[float, ...] = (-1.0,)
    """Pessimism of the critic target and actor loss; -1 is min(Q1, Q2). A grid."""
    alpha: tuple[float, ...] = (0.5,)
    """TROAC's backtracking coefficient, in (0, 1). A grid."""
    K: tuple[int, ...] = (10,)
    """TROAC's maximum number of backtracking steps (K + 1 candidates), >= 0. A grid."""
    gamma: tuple[float, ...] = (0.99,)
    """Discount, in [0, 1]. A grid."""
    tau: tuple[float, ...] = (0.005,)
    """Polyak coefficient of the target critics, in (0, 1]. A grid."""
    lr: tuple[float, ...] = (3e-4,)
    """Learning rate of actor, critics and temperature. A grid."""
    reward_scale: tuple[float, ...] = (1.0,)
    """Multiplies rewards in the critic target (Brax's hopper settings use 30). A grid."""
    critics: int = 2
    """Members of the critic ensemble (the paper's twin critics: 2). Q_LB and Q_UB are its mean
    + beta std; with 2, mean + beta |Q1 - Q2| / 2 as in the paper."""
    targets: tuple[str, ...] = ("shared",)
    """shared: every critic bootstraps from the target ensemble's Q_LB (with 2 critics and beta_lb -1,
    clipped double Q); independent: each from its own target network (MSG). A grid."""
    delta_rule: tuple[str, ...] = ("fixed",)
    """fixed: delta as given; adaptive: delta is a trust region's radius, grown or shrunk by the ratio
    rho of the UCB's actual to predicted improvement (docs/algorithms.md); ignored by sac. A grid."""
    delta_min: tuple[float, ...] = (0.01,)
    """The adaptive delta's floor. A grid."""
    delta_max: tuple[float, ...] = (100.0,)
    """The adaptive delta's cap. A grid."""
    rho_low: tuple[float, ...] = (0.25,)
    """The adaptive delta shrinks when rho is below this, or the search fell back. A grid."""
    rho_high: tuple[float, ...] = (0.75,)
    """The adaptive delta grows when rho is above this and the first candidate was accepted. A grid."""
    delta_grow: tuple[float, ...] = (2.0,)
    """The adaptive delta's factor when it grows, > 1. A grid."""
    delta_shrink: tuple[float, ...] = (0.25,)
    """The adaptive delta's factor when it shrinks, in (0, 1). A grid."""
    normalize_observations: bool = False
    """Feed actor and critics observations normalised by running statistics (Brax's option)."""
    resume: Optional[str] = None
    """Continue the run in this directory (it writes there; another --out is refused) from its latest
    checkpoint; options not given are the run's own."""
    checkpoint_every: int = 5
    """Save the whole training state every N epochs and at the end; 0: none, unless --time-limit is set
    or the run is resumed (then where the limit stops it, and at the end)."""
    checkpoint_buffer: bool = True
    """Keep the replay buffers in checkpoints; without them checkpoints are small but cannot be resumed."""
    tensorboard: bool = False
    """Also log every epoch's metrics and action histograms as TensorBoard events, one TensorBoard run
    per agent under RUN_DIR/tensorboard/ (tensorboard --logdir RUN_DIR/tensorboard)."""
    time_limit: Optional[float] = None
    """Stop after the first epoch that ends past this many seconds, with a checkpoint (continue with --resume);
    inf: no limit."""


GRID_OPTIONS = ("delta", "beta_ub", "beta_lb", "alpha", "K", "gamma", "tau", "lr", "reward_scale", "targets",
                "delta_rule", "delta_min", "delta_max", "rho_low", "rho_high", "delta_grow", "delta_shrink")
PROG = "python -m jtroac.train"


def preset_args(name: str, base: Args | None = None) -> Args:
    """`base` (the defaults) with the preset's settings as options."""
    check(name in PRESETS, f"--preset must be one of {', '.join(PRESETS)}, got {name!r}")
    settings = PRESETS[name]
    options = {"steps" if k == "total_steps" else k: v for k, v in settings.config.items()}
    options.update({k: (v,) for k, v in settings.hparams.items()})
    return dataclasses.replace(base or Args(), preset=name, **options)


def saved_args(run_dir: str) -> Args:
    """The options a run in run_dir was started with, as config.json records them. Grids that runs
    of earlier versions recorded as comma-separated text are read as the tuples they meant."""
    from jtroac.rundir import RunDirError, read_config

    run = read_config(run_dir)
    if not isinstance(run.get("args"), dict):
        raise RunDirError(f"--resume {run_dir}: config.json was not written by {PROG} (it lacks the options "
                          "the run was started with)")
    fields = {f.name: f for f in dataclasses.fields(Args)}
    saved = {}
    for name, value in run["args"].items():
        if name not in fields:
            continue
        if name in GRID_OPTIONS + ("algo",) and isinstance(value, str):
            kind = str if name == "algo" else int if name == "K" else float
            value = [kind(v) for v in value.split(",") if v.strip()]
        saved[name] = tuple(value) if isinstance(value, list) else value
    # Defaults that follow --steps are pinned, so that a longer run keeps its buffer and epochs.
    saved["buffer_size"] = run["config"]["buffer_size"]
    saved["epoch_steps"] = run["config"]["epoch_steps"]
    saved["out"] = run_dir  # where it writes now, as config.json records it
    return Args(**saved)


def parse_options(cls, argv, prog: str, **kwargs):
    """tyro.cli(cls), with a usage error (a value that does not parse, an unknown option) as one
    ConfigError line: tyro draws it as a box of several lines, with the option's help."""
    import tyro

    drawn = io.StringIO()
    try:
        with contextlib.redirect_stderr(drawn):
            parsed = tyro.cli(cls, args=argv, prog=prog, **kwargs)
    except SystemExit as stop:
        if stop.code in (0, None):  # --help
            sys.stderr.write(drawn.getvalue())
            raise
        raise ConfigError(f"{boxed_message(drawn.getvalue())} ({prog} --help lists the options)") from None
    sys.stderr.write(drawn.getvalue())  # warnings, if any, as they were
    return parsed


def boxed_message(text: str) -> str:
    """The message of tyro's error box: the lines between its title (its first line) and its
    first rule, as one. The box is drawn in box characters on a terminal, in dashes elsewhere."""
    rule = set("─━-=+╭╮╰╯ ")
    lines = [line.strip().strip("│|").strip() for line in text.splitlines()]
    lines = [line for line in lines if line]
    body = []
    for line in lines[1:]:
        if set(line) <= rule:
            if body:
                break
            continue  # the rule under the title, where the box is drawn in dashes
        body.append(line)
    return " ".join(body) or text.strip()


def parse(argv=None) -> Args:
    """The options. Defaults are the preset's; with --resume DIR, the options not given on the
    command line are DIR's own."""
    argv = sys.argv[1:] if argv is None else list(argv)
    first = parse_options(Args, argv, PROG)  # what --resume and --preset say, and --help
    if first.resume is None:
        default = preset_args(first.preset)
    else:
        default = saved_args(first.resume)
    args = parse_options(Args, argv, PROG, default=default)
    if args.resume is not None:
        check(os.path.realpath(args.out) == os.path.realpath(args.resume),
              f"--out {args.out} with --resume {args.resume}: a resumed run continues in its own directory; drop --out")
        check(args.preset == default.preset,
              f"--preset {args.preset} with --resume {args.resume}: a resumed run keeps its preset ({default.preset})")
    return args


def time_limit_s(args: Args) -> float | None:
    """--time-limit as the loop takes it: inf, like no --time-limit, is no limit at all."""
    return None if args.time_limit is None or args.time_limit == math.inf else args.time_limit


def agents(args: Args):
    """Every algorithm x grid point x seed, as jtroac.sweep names and validates them."""
    from jtroac.sweep import make_agents

    return make_agents(args.algo, seeds=args.seeds, seed=args.seed, **{name: getattr(args, name) for name in GRID_OPTIONS})


def config(args: Args, agents_=None) -> Config:
    """The static configuration (validated by Config). The j histogram's size follows the
    agents' largest K (jtroac.sweep.largest_k)."""
    from jtroac.sweep import largest_k

    agents_ = agents(args) if agents_ is None else agents_
    return Config(
        env=args.env,
        total_steps=args.steps,
        num_envs=args.num_envs,
        utd=args.utd,
        batch_size=args.batch_size,
        buffer_size=args.buffer_size,
        warmup=args.warmup,
        hidden=tuple(args.hidden),
        episode_length=args.episode_length,
        epoch_steps=args.epoch_steps,
        eval_episodes=args.eval_episodes,
        k_max=largest_k(agents_),
        physics=args.physics,
        physics_impl=args.physics_impl,
        normalize_observations=args.normalize_observations,
        matmul_precision=args.matmul_precision,
        critics=args.critics,
    )


def out_dir(args: Args) -> str:
    """Where the run writes: --resume's directory, --out, or a fresh name under runs/."""
    if args.resume is not None:
        return args.resume
    check(args.out is None or args.out.strip() != "", f"--out must name a directory, got {args.out!r}")
    env = args.env.replace(":", "-")  # dmc:CheetahRun: a name every file system takes
    return args.out or os.path.join("runs", f"{env}-{'+'.join(args.algo)}-{time.strftime('%Y%m%d-%H%M%S')}")


def callbacks(args: Args, run_dir: str, log, total_steps: int) -> list:
    """The host loop's callbacks the options ask for: the console's progress (a live display on a
    terminal, else lines through `log`), and with --tensorboard the TensorBoard log of run_dir."""
    import jax

    from jtroac.progress import for_output
    from jtroac.tensorboard import TensorBoardLog

    # the first host alone writes the run directory, and so its events
    tensorboard = args.tensorboard and jax.process_index() == 0
    return [for_output(total_steps, log)] + ([TensorBoardLog(run_dir)] if tensorboard else [])
