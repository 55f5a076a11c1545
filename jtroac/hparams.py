"""The vmappable hyperparameters (HParams), and SAC, OAC and TROAC as presets of them.

Every field of HParams is a traced leaf, never a Python branch, so agents that differ only in
algorithm or hyperparameters are vmapped in one compiled program: SAC is delta = 0, OAC has
no line search, TROAC has it. Defaults are the paper's Appendix B (Tables 1-3).
`HParams.create(algo, ...)` builds and validates them; HParams() itself is a pytree node that JAX
also builds from tracers, so it checks nothing.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from flax import struct

from jtroac.config import ALGOS, MAX_K, check


@struct.dataclass
class HParams:
    """Hyperparameters that do not set shapes: traced leaves, vmapped like the seed."""

    delta: jnp.ndarray = 23.5298  # Table 2: KL bound of the optimistic shift (0 is SAC)
    beta_ub: jnp.ndarray = 4.66  # Table 2: optimism of the exploration UCB
    beta_lb: jnp.ndarray = -1.0  # Table 2: pessimism of critic target and actor loss (-1 = min)
    alpha: jnp.ndarray = 0.5  # Table 3: backtracking reduction coefficient
    max_backtracks: jnp.ndarray = 10  # Table 3: K, so at most K + 1 candidates
    line_search: jnp.ndarray = True  # TROAC's backtracking on (True) or OAC's single step
    gamma: jnp.ndarray = 0.99  # Table 1
    tau: jnp.ndarray = 0.005  # Table 1: Polyak coefficient of the target critics
    lr_actor: jnp.ndarray = 3e-4  # Table 1
    lr_critic: jnp.ndarray = 3e-4  # Table 1
    lr_temperature: jnp.ndarray = 3e-4  # the official OAC code uses the actor's rate
    reward_scale: jnp.ndarray = 1.0  # the official OAC code's default
    # Beyond the paper (its section 6.2): critics that bootstrap from their own targets, and a KL
    # bound that adapts as a trust region's radius does (jtroac.trust_region).
    independent_targets: jnp.ndarray = False  # each critic from its own target network (MSG), not the shared Q_LB
    adaptive_delta: jnp.ndarray = False  # delta follows the ratio of actual to predicted UCB improvement
    delta_min: jnp.ndarray = 0.01  # the adaptive delta's floor
    delta_max: jnp.ndarray = 100.0  # and its cap
    rho_low: jnp.ndarray = 0.25  # a ratio below it shrinks delta
    rho_high: jnp.ndarray = 0.75  # one above it, with the first candidate accepted, grows delta
    delta_grow: jnp.ndarray = 2.0  # delta's factor when it grows
    delta_shrink: jnp.ndarray = 0.25  # and when it shrinks

    def as_arrays(self) -> "HParams":
        """Concrete dtypes, so that presets of different algorithms stack into one pytree."""
        dtypes = {"max_backtracks": jnp.int32, **{name: jnp.bool_ for name in BOOLS}}
        return self.replace(**{name: jnp.asarray(getattr(self, name), dtypes.get(name, jnp.float32))
                               for name in FIELDS})

    @classmethod
    def create(cls, algo: str, lr: float | None = None, **fields) -> "HParams":
        """The algorithm's hyperparameters, Appendix B's unless given, validated. `lr` sets the
        three learning rates at once (the command line's --lr). The algorithm's defining fields
        come last, so a sweep-wide delta cannot turn SAC optimistic, nor line_search OAC into TROAC."""
        check(algo in ALGOS, f"--algo must be one of {', '.join(ALGOS)}, got {algo!r}")
        if lr is not None:
            fields = {"lr_actor": lr, "lr_critic": lr, "lr_temperature": lr, **fields}
        unknown = sorted(set(fields) - set(cls.__dataclass_fields__))
        check(not unknown, f"unknown hyperparameter {', '.join(unknown)}: the fields are "
              f"{', '.join(cls.__dataclass_fields__)}")
        for field, value in fields.items():
            check_value(field, value)
        hp = cls().replace(**{**fields, **DEFINING[algo]})
        if hp.adaptive_delta:  # the rule's own options, which a fixed delta ignores
            check(hp.delta_min <= hp.delta_max,
                  f"--delta-min ({hp.delta_min:g}) must not exceed --delta-max ({hp.delta_max:g})")
            check(hp.rho_low < hp.rho_high, f"--rho-low ({hp.rho_low:g}) must be below --rho-high ({hp.rho_high:g})")
            check(hp.delta_min <= hp.delta <= hp.delta_max,
                  f"--delta ({hp.delta:g}) must lie in [--delta-min, --delta-max] = [{hp.delta_min:g}, "
                  f"{hp.delta_max:g}] with --delta-rule adaptive: it is where the adaptive delta starts")
        return hp

    def as_dict(self) -> dict:
        """Plain Python numbers, as config.json records them."""
        return {name: np.asarray(getattr(self, name)).item() for name in FIELDS}


FIELDS = tuple(HParams.__dataclass_fields__)
BOOLS = ("line_search", "independent_targets", "adaptive_delta")

# The command-line option that sets each field, for messages.
OPTIONS = {"max_backtracks": "--K", "lr_actor": "--lr", "lr_critic": "--lr", "lr_temperature": "--lr",
           "independent_targets": "--targets", "adaptive_delta": "--delta-rule"}


def option(field: str) -> str:
    return OPTIONS.get(field, "--" + field.replace("_", "-"))


def as_float32(value: float) -> float:
    """`value` as the device holds it: float32, with subnormals flushed to zero as GPUs do."""
    with np.errstate(over="ignore"):  # beyond float32's range is inf, which the rules refuse where they must
        held = float(np.float32(value))
    return 0.0 if abs(held) < np.finfo(np.float32).tiny else held


def _positive_finite(x):
    return 0.0 < x < math.inf


# Each float field's valid values: (test, the rule a message states). A value must pass as given
# and as float32, which may round it onto a bound: alpha 0.99999999 is 1.0 there, and lr 1e-46
# is 0, a run that trains nothing.
RULES = {
    "delta": (lambda d: 0.0 <= d < math.inf, "must be a finite number >= 0 (0 is SAC's exploration)"),
    "beta_ub": (math.isfinite, "must be a finite number"),
    "beta_lb": (math.isfinite, "must be a finite number"),
    "alpha": (lambda a: 0.0 < a < 1.0, "must be in (0, 1) (the backtracking coefficient)"),
    "gamma": (lambda g: 0.0 <= g <= 1.0, "must be in [0, 1]"),
    "tau": (lambda t: 0.0 < t <= 1.0, "must be in (0, 1]"),
    "lr_actor": (_positive_finite, "must be a finite number > 0"),
    "lr_critic": (_positive_finite, "must be a finite number > 0"),
    "lr_temperature": (_positive_finite, "must be a finite number > 0"),
    "reward_scale": (_positive_finite, "must be a finite number > 0"),
    "delta_min": (_positive_finite, "must be a finite number > 0 (the adaptive delta's floor)"),
    "delta_max": (_positive_finite, "must be a finite number > 0 (the adaptive delta's cap)"),
    "rho_low": (math.isfinite, "must be a finite number"),
    "rho_high": (math.isfinite, "must be a finite number"),
    "delta_grow": (lambda g: 1.0 < g < math.inf, "must be a finite number > 1"),
    "delta_shrink": (lambda f: 0.0 < f < 1.0, "must be in (0, 1)"),
}


def check_value(field: str, value) -> None:
    """Raises ConfigError, naming the option, where `value` is not valid for `field`."""
    if field == "max_backtracks":
        check(isinstance(value, (int, np.integer)) and not isinstance(value, bool),
              f"--K must be an integer (the number of backtracking steps), got {value!r}")
        check(value >= 0, f"--K must be an integer >= 0 (the number of backtracking steps), got {value}")
        check(value <= MAX_K, f"--K must be at most {MAX_K} (the j histogram keeps K + 2 counts per agent), got {value}")
        return
    if field in BOOLS:
        check(isinstance(value, (bool, np.bool_)), f"{field} must be a bool, got {value!r}")
        return
    valid, rule = RULES[field]
    check(isinstance(value, (int, float, np.number)) and not isinstance(value, bool),
          f"{option(field)} must be a number, got {value!r}")
    check(valid(value), f"{option(field)} {rule}, got {value:g}")
    held = as_float32(value)
    check(valid(held), f"{option(field)} {rule}, got {value!r}, which float32 (the device's precision) holds as {held:g}")


# What makes each algorithm itself: SAC = {delta: 0}, OAC = no line search, TROAC = line search.
# SAC has no delta to adapt.
DEFINING = {"sac": {"delta": 0.0, "line_search": False, "adaptive_delta": False}, "oac": {"line_search": False},
            "troac": {"line_search": True}}
