"""Command line: typed options (tyro), one-line validation errors, and the agents of a sweep.

Options that take comma-separated values (`--algo sac,oac,troac`, `--delta 5,10`) make a
grid; every combination times every seed is one agent of the same compiled program.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import sys
from typing import Optional

import numpy as np

from jtroac.config import ALGOS, Config, HParams, preset
from jtroac.envs import ENVS, default_episode_length, physics_error
from jtroac.paths import file_in_the_way
from jtroac.rundir import checkpoint_dir, hparams_dict


class UsageError(ValueError):
    """Bad command-line input: printed as one line, never as a traceback."""


@dataclasses.dataclass
class Args:
    """Train SAC, OAC or TROAC on an MJX locomotion task (or pendulum), many agents in one program.
    The options given as lists (--delta, --beta-ub, --beta-lb, --alpha, --K, --gamma, --tau, --lr,
    --reward-scale) take comma-separated grids: --delta 5,23.53 trains each value."""

    algo: str = "troac"
    """sac, oac or troac; a comma-separated list trains each (e.g. sac,oac,troac)."""
    env: str = "hopper"
    """hopper, halfcheetah, ant, walker2d, humanoid (MJX) or pendulum (pure JAX, for CPUs)."""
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
    delta: str = "23.5298"
    """KL bound of the optimistic shift (Eq. 3); ignored by sac. A grid: comma-separated values."""
    beta_ub: str = "4.66"
    """Optimism of the exploration UCB (Eq. 1); ignored by sac. A grid."""
    beta_lb: str = "-1.0"
    """Pessimism of the critic target and actor loss; -1 is min(Q1, Q2). A grid."""
    alpha: str = "0.5"
    """TROAC's backtracking coefficient, in (0, 1). A grid."""
    K: str = "10"
    """TROAC's maximum number of backtracking steps (K + 1 candidates), >= 0. A grid."""
    gamma: str = "0.99"
    """Discount, in [0, 1]. A grid."""
    tau: str = "0.005"
    """Polyak coefficient of the target critics, in (0, 1]. A grid."""
    lr: str = "3e-4"
    """Learning rate of actor, critics and temperature. A grid."""
    reward_scale: str = "1.0"
    """Multiplies rewards in the critic target (Brax's hopper settings use 30). A grid."""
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
    time_limit: Optional[float] = None
    """Stop after the first epoch that ends past this many seconds, with a checkpoint (continue with --resume);
    inf: no limit."""


# CLI option -> HParams field, for the options that may be grids.
GRID_OPTIONS = {
    "delta": "delta",
    "beta_ub": "beta_ub",
    "beta_lb": "beta_lb",
    "alpha": "alpha",
    "K": "max_backtracks",
    "gamma": "gamma",
    "tau": "tau",
    "lr": "lr",
    "reward_scale": "reward_scale",
}
# Fields that do not change an algorithm's behaviour, so are left out of its agents' names.
IRRELEVANT = {"sac": {"delta", "beta_ub", "alpha", "K"}, "oac": {"alpha", "K"}, "troac": set()}


@dataclasses.dataclass(frozen=True)
class Agent:
    name: str  # ALGO, the grid point's varied options, then -seedN (agents() below)
    algo: str
    seed: int
    hparams: HParams

    @property
    def group(self) -> str:
        """The algorithm and grid point its seeds share: the name without `-seedN`
        (jtroac.plot.group_of does the same for the names in metrics.csv, without importing jax)."""
        return self.name.removesuffix(f"-seed{self.seed}")


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def _parse_list(name: str, text: str, kind=float) -> list:
    try:
        values = [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{_option(name)} takes {kind.__name__} values separated by commas, got {text!r}") from None
    if not values:
        raise UsageError(f"{_option(name)} needs at least one value")
    return values


def _check(condition: bool, message: str):
    if not condition:
        raise UsageError(message)


def check_physics(physics: str, env: str):
    """--physics names one of the solver settings of jtroac.envs, for an env that has a solver."""
    error = physics_error(env, physics)
    _check(error is None, error)


def time_limit_s(time_limit: float | None) -> float | None:
    """--time-limit as the trainer takes it: inf, like no --time-limit, is no limit at all."""
    return None if time_limit is None or math.isinf(time_limit) else time_limit


def check_time_limit(time_limit: float | None, checkpoint_buffer: bool, continued: str = "with --resume"):
    """A run stopped by its time limit is continued from its checkpoint, which needs the buffers.
    `continued` says how the caller's runs are continued."""
    _check(
        time_limit_s(time_limit) is None or checkpoint_buffer,
        f"--time-limit stops a run to be continued {continued}, which needs the replay buffers in the "
        "checkpoint: drop --no-checkpoint-buffer",
    )


# The largest --K: the j histogram of every agent has K + 2 bins (j = 0..K and the fallback).
MAX_K = 1000


def as_float32(value: float) -> float:
    """`value` as the device holds it: float32, with subnormals flushed to zero as GPUs do."""
    with np.errstate(over="ignore"):  # beyond float32's range is inf, which the rules refuse where they must
        held = float(np.float32(value))
    return 0.0 if abs(held) < np.finfo(np.float32).tiny else held


# Each float grid option's valid values: (test, the rule a message states). A value must pass
# as given and as float32, which may round it onto a bound: --alpha 0.99999999 is 1.0 there, and
# --lr 1e-46 is 0, a run that trains nothing.
FLOAT_RULES = {
    "alpha": (lambda a: 0.0 < a < 1.0, "must be in (0, 1) (the backtracking coefficient)"),
    "delta": (lambda d: 0.0 <= d < math.inf, "must be a finite number >= 0 (0 is SAC's exploration)"),
    "gamma": (lambda g: 0.0 <= g <= 1.0, "must be in [0, 1]"),
    "tau": (lambda t: 0.0 < t <= 1.0, "must be in (0, 1]"),
    "lr": (lambda lr: 0.0 < lr < math.inf, "must be a finite number > 0"),
    "beta_ub": (math.isfinite, "must be a finite number"),
    "beta_lb": (math.isfinite, "must be a finite number"),
    "reward_scale": (lambda r: 0.0 < r < math.inf, "must be a finite number > 0"),
}


def grids(args: Args) -> dict[str, list]:
    """Each grid option's values, validated."""
    values = {name: _parse_list(name, getattr(args, name), int if name == "K" else float) for name in GRID_OPTIONS}
    for name, (valid, rule) in FLOAT_RULES.items():
        for v in values[name]:
            _check(valid(v), f"{_option(name)} {rule}, got {v:g}")
            _check(valid(as_float32(v)), f"{_option(name)} {rule}, got {v!r}, which float32 (the device's "
                   f"precision) holds as {as_float32(v):g}")
    for k in values["K"]:
        _check(k >= 0, f"--K must be an integer >= 0 (the number of backtracking steps), got {k}")
        _check(k <= MAX_K, f"--K must be at most {MAX_K} (the j histogram keeps K + 2 counts per agent), got {k}")
    for name, vals in values.items():  # agent names print grid values with :g (6 significant digits)
        labels = [f"{v:g}" for v in vals]
        for i, label in enumerate(labels):
            _check(label not in labels[:i], f"{_option(name)} lists values that name one agent "
                   f"({vals[labels.index(label)]!r} and {vals[i]!r} both print as {label}): give each value once, "
                   "differing within 6 significant digits")
    return values


def algo_list(args: Args) -> list[str]:
    """The algorithms --algo names, in order (validated by agents())."""
    return [a.strip() for a in args.algo.split(",") if a.strip()]


def agents(args: Args) -> list[Agent]:
    """Every algorithm x grid point x seed, deduplicated where a field does not apply."""
    algos = algo_list(args)
    _check(bool(algos), f"--algo needs at least one of {', '.join(ALGOS)}, got {args.algo!r}")
    for algo in algos:
        _check(algo in ALGOS, f"--algo must be one or more of {', '.join(ALGOS)} (comma-separated), got {algo!r}")
    _check(len(set(algos)) == len(algos), f"--algo lists an algorithm twice: {args.algo!r}")
    _check(args.seeds >= 1, f"--seeds must be >= 1, got {args.seeds}")
    _check(0 <= args.seed and args.seed + args.seeds <= 2**32,
           f"--seed must be in [0, 2**32 - --seeds] (seeds are 32-bit PRNG keys), got {args.seed}")
    values = grids(args)
    varied = [name for name, vals in values.items() if len(vals) > 1]
    result: dict[str, Agent] = {}
    for algo in algos:
        for combo in itertools.product(*values.values()):
            point = dict(zip(values, combo))
            fields = {GRID_OPTIONS[n]: v for n, v in point.items() if n != "lr"}
            lr = point["lr"]
            hparams = preset(algo, lr_actor=lr, lr_critic=lr, lr_temperature=lr, **fields)
            label = "".join(f"-{n}{point[n]:g}" for n in varied if n not in IRRELEVANT[algo])
            for i in range(args.seeds):
                seed = args.seed + i
                name = f"{algo}{label}-seed{seed}"
                result.setdefault(name, Agent(name, algo, seed, hparams))
    return list(result.values())


def largest_k(args: Args) -> int:
    """The j histogram's size (Config.k_max): the largest --K of TROAC, the one algorithm that
    searches. Without TROAC, the default, so that --K, which SAC and OAC ignore, changes nothing."""
    return max(grids(args)["K"]) if "troac" in algo_list(args) else Config.k_max


def config(args: Args) -> Config:
    """The static configuration, validated."""
    _check(args.env in ENVS, f"--env must be one of {', '.join(ENVS)}, got {args.env!r}")
    check_physics(args.physics, args.env)
    _check(args.num_envs >= 1, f"--num-envs must be >= 1, got {args.num_envs}")
    _check(0 < args.utd < math.inf, f"--utd must be a finite number > 0, got {args.utd:g}")
    updates = args.num_envs * args.utd
    _check(
        updates >= 1 and math.isclose(updates, round(updates)),
        f"--num-envs * --utd must be a whole number >= 1 (gradient steps per vector step), "
        f"got {args.num_envs} * {args.utd:g} = {updates:g}",
    )
    _check(args.warmup >= 0, f"--warmup must be >= 0, got {args.warmup}")
    _check(args.steps > 0, f"--steps must be > 0, got {args.steps}")
    _check(args.steps >= args.warmup, f"--steps must be at least --warmup ({args.warmup}), got {args.steps}")
    _check(args.steps < 2**31, f"--steps must be below 2**31 (steps are counted in int32), got {args.steps}")
    _check(args.out is None or args.out.strip() != "", f"--out must name a directory, got {args.out!r}")
    epoch_steps = min(args.epoch_steps, args.steps)
    _check(epoch_steps > 0, f"--epoch-steps must be > 0, got {args.epoch_steps}")
    _check(
        epoch_steps % args.num_envs == 0,
        f"--epoch-steps must be a multiple of --num-envs ({args.num_envs}), got {epoch_steps}",
    )
    _check(
        args.steps % epoch_steps == 0,
        f"--steps must be a multiple of --epoch-steps ({epoch_steps}), got {args.steps}",
    )
    _check(args.batch_size >= 1, f"--batch-size must be >= 1, got {args.batch_size}")
    buffer_size = args.buffer_size if args.buffer_size is not None else min(1_000_000, args.steps)
    _check(
        buffer_size >= args.num_envs,
        f"--buffer-size must be at least --num-envs ({args.num_envs}), got {buffer_size}",
    )
    _check(args.time_limit is None or args.time_limit > 0, f"--time-limit must be > 0 seconds, got {args.time_limit}")
    check_time_limit(args.time_limit, args.checkpoint_buffer)
    _check(args.checkpoint_every >= 0, f"--checkpoint-every must be >= 0, got {args.checkpoint_every}")
    _check(args.eval_episodes >= 1, f"--eval-episodes must be >= 1, got {args.eval_episodes}")
    _check(all(w >= 1 for w in args.hidden) and args.hidden, f"--hidden must be positive widths, got {args.hidden}")
    episode_length = args.episode_length if args.episode_length is not None else default_episode_length(args.env)
    _check(episode_length >= 1, f"--episode-length must be >= 1, got {episode_length}")
    for option, value in (("--batch-size", args.batch_size), ("--buffer-size", buffer_size),
                          ("--episode-length", episode_length), ("--eval-episodes", args.eval_episodes)):
        _check(value < 2**31, f"{option} must be below 2**31 (the trainer counts in int32), got {value}")
    return Config(
        env=args.env,
        total_steps=args.steps,
        num_envs=args.num_envs,
        utd=args.utd,
        batch_size=args.batch_size,
        buffer_size=buffer_size,
        warmup=args.warmup,
        hidden=tuple(args.hidden),
        episode_length=episode_length,
        epoch_steps=epoch_steps,
        eval_episodes=args.eval_episodes,
        k_max=largest_k(args),
        physics=args.physics,
        normalize_observations=args.normalize_observations,
    )


def _given(argv, option: str) -> str | None:
    """The value of `option` on the command line (`--option VALUE` or `--option=VALUE`), if given;
    the last one where it is given twice, as tyro takes it."""
    value = None
    for i, arg in enumerate(argv):
        if arg == option and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith(option + "="):
            value = arg.split("=", 1)[1]
    return value


def options_among(argv, options) -> list[str]:
    """Which of `options` argv gives (`--option VALUE` or `--option=VALUE`), in argv's order."""
    return [name for name in (arg.split("=", 1)[0] for arg in argv) if name in options]


def saved_run(run_dir: str, option: str = "--resume") -> dict:
    """config.json of a run made by `python -m jtroac.train`, which records its options; errors
    name the run directory as `option` gave it."""
    path = os.path.join(run_dir, "config.json")
    if not os.path.exists(path):
        raise UsageError(f"{option} {run_dir}: not a run directory (no config.json)")
    try:
        with open(path) as f:
            run = json.load(f)
    except (OSError, ValueError) as error:
        raise UsageError(f"{option} {run_dir}: config.json cannot be read ({error})") from None
    if not isinstance(run, dict) or not {"args", "config", "agents"} <= run.keys():
        raise UsageError(f"{option} {run_dir}: config.json was not written by python -m jtroac.train "
                         "(it lacks the options the run was started with)")
    if not isinstance(run["agents"], list) or not run["agents"]:
        raise UsageError(f"{option} {run_dir}: config.json lists no agents")
    return run


def parse(argv=None) -> Args:
    """The options; with --resume DIR, options not given on the command line are DIR's own."""
    import tyro

    argv = sys.argv[1:] if argv is None else list(argv)
    resume = _given(argv, "--resume")
    default = None
    if resume is not None:
        out = _given(argv, "--out")
        _check(
            out is None or os.path.realpath(out) == os.path.realpath(resume),
            f"--out {out} with --resume {resume}: a resumed run continues in its own directory; drop --out",
        )
        run = saved_run(resume)
        fields = {f.name for f in dataclasses.fields(Args)}
        saved = {k: (tuple(v) if k == "hidden" else v) for k, v in run["args"].items() if k in fields}
        # the buffer's default follows --steps: pin it, so that a longer run keeps its buffer
        saved["buffer_size"] = run["config"]["buffer_size"]
        saved["epoch_steps"] = run["config"]["epoch_steps"]  # likewise capped by --steps
        saved["out"] = resume  # where it writes now, as config.json records it
        default = Args(**saved)
    return tyro.cli(Args, args=argv, default=default, prog="python -m jtroac.train")


# Fields a resumed run may change: a longer --steps continues the same run for more epochs.
RESUMABLE_CHANGES = {"total_steps"}


def config_option(field: str) -> str:
    """The option that sets a Config field, for messages."""
    return {"total_steps": "--steps", "k_max": "--K (its largest for TROAC)"}.get(field, _option(field))


def hparam_option(field: str) -> str:
    """The option that sets an HParams field, for messages."""
    if field.startswith("lr_"):
        return "--lr"
    return {"max_backtracks": "--K"}.get(field, _option(field))


def check_resumable(run_dir: str, config: Config, agents: list[Agent]):
    """Stops with the differing options when the run in run_dir was not made with this config."""
    saved = saved_run(run_dir)
    differences = []
    for key, value in dataclasses.asdict(config).items():
        old = saved["config"].get(key)
        old = tuple(old) if isinstance(old, list) else old
        if key not in RESUMABLE_CHANGES and old != value:
            differences.append(f"{config_option(key)} {old} -> {value}")
    old_steps = saved["config"]["total_steps"]
    if config.total_steps < old_steps:
        differences.append(f"--steps {old_steps} -> {config.total_steps} (a resumed run may be lengthened, not cut)")
    old_agents = {a["name"]: a["hparams"] for a in saved["agents"]}
    new_agents = {a.name: hparams_dict(a.hparams) for a in agents}
    if list(old_agents) != list(new_agents):
        differences.append(f"agents {list(old_agents)} -> {list(new_agents)}")
    else:
        for agent in agents:  # the fields its algorithm ignores may change: they change nothing
            ignored = {GRID_OPTIONS[option] for option in IRRELEVANT[agent.algo]}
            old = old_agents[agent.name]
            for key, value in new_agents[agent.name].items():
                if key not in ignored and not math.isclose(old[key], value, rel_tol=1e-6):
                    differences.append(f"{agent.name} {hparam_option(key)} {old[key]:g} -> {value:g}")
    if differences:  # once each: --lr sets three fields
        raise UsageError(f"--resume {run_dir}: the config differs from the run's: "
                         f"{'; '.join(dict.fromkeys(differences))}")


def has_checkpoints(run_dir: str) -> bool:
    """Whether run_dir's checkpoint folder holds anything (complete or not: train() tells)."""
    path = checkpoint_dir(run_dir)
    return os.path.isdir(path) and bool(os.listdir(path))


def check_has_checkpoint(run_dir: str):
    """A run to continue needs a checkpoint (train() then checks that one is complete)."""
    if not has_checkpoints(run_dir):
        raise UsageError(f"--resume {run_dir}: the run saved no checkpoint (it ran with --checkpoint-every 0, "
                         "or stopped before its first), so it cannot continue")


def check_not_a_file(out: str):
    """An --out to create or write into must not be a file, or lie below one."""
    existing = file_in_the_way(out)
    if existing is not None:
        raise UsageError(f"--out {out}: {existing} is a file, not a directory")


def check_fresh(out: str):
    """A new run must not land on another run: its checkpoints would be mixed with the new run's,
    and its metrics.csv overwritten. Nor on a file."""
    check_not_a_file(out)
    if has_checkpoints(out):
        raise UsageError(f"--out {out} already holds a run with checkpoints: continue it with --resume {out}, "
                         "or choose another --out")
    if os.path.exists(os.path.join(out, "metrics.csv")):
        raise UsageError(f"--out {out} already holds a run (its metrics.csv): choose another --out, or delete it")


def several_hosts() -> bool:
    """Whether the usual variables (a coordinator address and a process count) join hosts."""
    return bool(os.environ.get("JAX_COORDINATOR_ADDRESS") and os.environ.get("JAX_NUM_PROCESSES"))


def check_out_for_hosts(args: Args):
    """Hosts that run one sweep write one run directory: each would stamp its own default name."""
    _check(not several_hosts() or args.out is not None or args.resume is not None,
           "--out is needed when several hosts run (JAX_COORDINATOR_ADDRESS and JAX_NUM_PROCESSES are set): "
           "give every host the same directory, on a filesystem they share")


def initialize_distributed():
    """Joins several hosts when the usual variables are set (see several_hosts)."""
    import jax

    if several_hosts():
        jax.distributed.initialize(
            coordinator_address=os.environ["JAX_COORDINATOR_ADDRESS"],
            num_processes=int(os.environ["JAX_NUM_PROCESSES"]),
            process_id=int(os.environ.get("JAX_PROCESS_ID", "0")),
        )
