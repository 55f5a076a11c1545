"""The agents of a sweep: algorithms x grid points x seeds, named, and stacked on one axis.

Every agent of a run is one slice of the same compiled program; what sets it apart is its
seed and its HParams. Agents are named by the algorithm, the grid values that vary among
them and the seed (`troac-beta_ub4.66-K5-seed0`); a field an algorithm ignores neither
names it nor multiplies it (SAC appears once per seed in a delta grid).
"""

from __future__ import annotations

import dataclasses
import itertools

from jtroac.config import ALGOS, Config, check, group_of, is_integer, is_number
from jtroac.hparams import HParams

# Grid name -> HParams field(s) it sets. The names are the command line's options (`--K`, `--lr`).
GRID = {
    "delta": ("delta",),
    "beta_ub": ("beta_ub",),
    "beta_lb": ("beta_lb",),
    "alpha": ("alpha",),
    "K": ("max_backtracks",),
    "gamma": ("gamma",),
    "tau": ("tau",),
    "lr": ("lr_actor", "lr_critic", "lr_temperature"),
    "reward_scale": ("reward_scale",),
    "targets": ("independent_targets",),
    "delta_rule": ("adaptive_delta",),
    "delta_min": ("delta_min",),
    "delta_max": ("delta_max",),
    "rho_low": ("rho_low",),
    "rho_high": ("rho_high",),
    "delta_grow": ("delta_grow",),
    "delta_shrink": ("delta_shrink",),
}
# Grid options whose values are words: each word's value of the field.
CHOICES = {"targets": {"shared": False, "independent": True}, "delta_rule": {"fixed": False, "adaptive": True}}
# The adaptive delta's own options, which a fixed delta ignores.
TRUST_REGION = {"delta_min", "delta_max", "rho_low", "rho_high", "delta_grow", "delta_shrink"}
# Grid names that do not change an algorithm's behaviour, so are left out of its agents' names.
IGNORED = {"sac": {"delta", "beta_ub", "alpha", "K", "delta_rule"} | TRUST_REGION, "oac": {"alpha", "K"},
           "troac": set()}
SEED_LIMIT = 2**32  # seeds are 32-bit PRNG keys


@dataclasses.dataclass(frozen=True)
class Agent:
    name: str  # ALGO, the grid point's varied values, then -seedN
    algo: str
    seed: int
    hparams: HParams

    @property
    def group(self) -> str:
        """The algorithm and grid point its seeds share: the name without `-seedN`."""
        return group_of(self.name)


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def make_agents(algos=("troac",), seeds: int = 1, seed: int = 0, **grid) -> list[Agent]:
    """Every algorithm x grid point x seed as an Agent, validated. `grid` maps the names of GRID
    to a value or a tuple of values (`delta=(5.0, 23.53)`); agent i of a grid point has seed
    `seed + i`, so an agent draws the same random numbers alone or in a sweep."""
    check(isinstance(algos, (str, tuple, list)), f"--algo must be one or more of {', '.join(ALGOS)}, got {algos!r}")
    algos = (algos,) if isinstance(algos, str) else tuple(algos)
    check(bool(algos), f"--algo needs at least one of {', '.join(ALGOS)}")
    for algo in algos:
        check(isinstance(algo, str) and algo in ALGOS, f"--algo must be one or more of {', '.join(ALGOS)}, got {algo!r}")
    check(len(set(algos)) == len(algos), f"--algo lists an algorithm twice: {' '.join(algos)}")
    check(is_integer(seeds) and seeds >= 1, f"--seeds must be an integer >= 1, got {seeds!r}")
    check(is_integer(seed), f"--seed must be an integer, got {seed!r}")
    check(0 <= seed and seed + seeds <= SEED_LIMIT,
          f"--seed must be in [0, 2**32 - --seeds] (seeds are 32-bit PRNG keys), got --seed {seed} with --seeds {seeds}")
    unknown = sorted(set(grid) - set(GRID))
    check(not unknown, f"unknown grid option {', '.join(unknown)}: the grid options are {', '.join(GRID)}")
    values = {name: _values(name, grid[name]) for name in GRID if name in grid}
    varied = [name for name, vals in values.items() if len(vals) > 1]
    result: dict[str, Agent] = {}
    for algo in algos:
        for combo in itertools.product(*values.values()):
            point = dict(zip(values, combo))
            fields = {field: CHOICES[name][v] if name in CHOICES else v for name, v in point.items()
                      for field in GRID[name]}
            hp = HParams.create(algo, **fields)
            ignored = ignored_options(algo, hp)
            label = "".join(_label(name, point[name]) for name in varied if name not in ignored)
            for i in range(seeds):
                name = f"{algo}{label}-seed{seed + i}"
                result.setdefault(name, Agent(name, algo, seed + i, hp))
    return list(result.values())


def ignored_options(algo: str, hp: HParams) -> set[str]:
    """The grid options that change nothing for an agent: its algorithm's, and the adaptive
    delta's own where its delta is fixed."""
    return IGNORED[algo] | (set() if bool(hp.adaptive_delta) else TRUST_REGION)


# CHOICES backwards: the word each field's value stands for.
WORDS = {field: {v: word for word, v in CHOICES[name].items()} for name in CHOICES for field in GRID[name]}


def value_text(field: str, value) -> str:
    """A field's value as the command line gives it: a number, or the word of a choice."""
    return WORDS[field][bool(value)] if field in WORDS else f"{value:g}"


def _label(name: str, value) -> str:
    """A grid value in an agent's name: `-delta5`, and a word as itself, `-independent`."""
    return f"-{value}" if name in CHOICES else f"-{name}{value:g}"


def _values(name: str, given) -> tuple:
    """A grid option's values as a tuple, each once, each printing apart in agent names."""
    vals = tuple(given) if isinstance(given, (tuple, list)) else (given,)
    check(bool(vals), f"{_option(name)} needs at least one value")
    for v in vals:
        if name in CHOICES:
            check(isinstance(v, str) and v in CHOICES[name],
                  f"{_option(name)} must be one or more of {', '.join(CHOICES[name])}, got {v!r}")
        else:
            check(is_number(v), f"{_option(name)} must be a number or a tuple of numbers, got {v!r}")
    twice = [v for i, v in enumerate(vals) if isinstance(v, str) and v in vals[:i]]
    check(not twice, f"{_option(name)} lists {twice[0] if twice else ''} twice: give each choice once")
    labels = [f"{v:g}" if not isinstance(v, str) else v for v in vals]
    for i, label in enumerate(labels):  # agent names print values with :g (6 significant digits)
        check(label not in labels[:i], f"{_option(name)} lists values that name one agent "
              f"({vals[labels.index(label)]!r} and {vals[i]!r} both print as {label}): give each value once, "
              "differing within 6 significant digits")
    return vals


def largest_k(agents: list[Agent]) -> int:
    """The j histogram's size (Config.k_max) these agents need: the largest K of those that
    search (TROAC's); without any, Config's default, so that a K that SAC and OAC ignore
    changes nothing."""
    return max((int(a.hparams.max_backtracks) for a in agents if bool(a.hparams.line_search)),
               default=Config.k_max)


def check_fits(config: Config, agents: list[Agent]):
    """The agents can share config's program: there is at least one, each is an Agent (make_agents
    builds them) and has a name of its own, and the j histogram holds every searching agent's K."""
    check(bool(agents), "no agents to train: make_agents builds them")
    for agent in agents:
        check(isinstance(agent, Agent), f"agents must be Agents (make_agents builds them), got {agent!r}")
    names = [a.name for a in agents]
    twice = sorted({n for n in names if names.count(n) > 1})
    check(not twice, f"agents must have names of their own, and these come twice: {', '.join(twice)}")
    needed = largest_k(agents)
    check(needed <= config.k_max or not any(bool(a.hparams.line_search) for a in agents),
          f"an agent's K ({needed}) exceeds config.k_max ({config.k_max}): the j histogram needs k_max >= K")


def stack(agents: list[Agent]):
    """Per-agent PRNG keys (from each agent's own seed) and hyperparameters, stacked on axis 0."""
    import jax
    import jax.numpy as jnp

    keys = jnp.stack([jax.random.PRNGKey(a.seed) for a in agents])
    hp = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[a.hparams.as_arrays() for a in agents])
    return keys, hp
