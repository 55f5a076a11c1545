"""Configuration: static shapes and loop lengths (Config) apart from vmappable hyperparameters (HParams).

SAC, OAC and TROAC are presets of HParams, never Python branches: every field of HParams is
a traced leaf, so agents that differ only in algorithm or hyperparameters are vmapped in one
compiled program. Defaults are the paper's Appendix B (Tables 1-3).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import struct

ALGOS = ("sac", "oac", "troac")


@dataclasses.dataclass(frozen=True)
class Config:
    """Everything that sets a shape or a loop length, hence is static under jit."""

    env: str = "hopper"
    total_steps: int = 1_500_000  # env steps per agent, warm-up included: a multiple of epoch_steps
    num_envs: int = 1  # environments per agent
    utd: float = 1.0  # gradient steps per environment step; num_envs * utd must be whole
    batch_size: int = 256  # Appendix B
    buffer_size: int = 1_000_000  # Appendix B: max replay size
    warmup: int = 10_000  # Appendix B: warm-up transitions, from the unshifted policy
    hidden: tuple[int, ...] = (256, 256)  # Appendix B: [256, 256] ReLU
    episode_length: int = 1000  # Gym's time limit (see DESIGN.md on Appendix B's "horizon")
    epoch_steps: int = 30_000  # env steps per agent per epoch: 50 epochs make 1.5M
    eval_episodes: int = 10  # Appendix B: episodes per evaluation, run as one batch
    k_max: int = 10  # largest K of the run: the line-search histogram has k_max + 2 bins
    physics: str = "brax"  # 'brax' as Brax defines the env; 'fast' Brax's MJX ant solver settings
    normalize_observations: bool = False  # running mean/std of observations (Brax's option; not the paper's)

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

    def as_arrays(self) -> "HParams":
        """Concrete dtypes, so that presets of different algorithms stack into one pytree."""
        return HParams(
            delta=jnp.asarray(self.delta, jnp.float32),
            beta_ub=jnp.asarray(self.beta_ub, jnp.float32),
            beta_lb=jnp.asarray(self.beta_lb, jnp.float32),
            alpha=jnp.asarray(self.alpha, jnp.float32),
            max_backtracks=jnp.asarray(self.max_backtracks, jnp.int32),
            line_search=jnp.asarray(self.line_search, jnp.bool_),
            gamma=jnp.asarray(self.gamma, jnp.float32),
            tau=jnp.asarray(self.tau, jnp.float32),
            lr_actor=jnp.asarray(self.lr_actor, jnp.float32),
            lr_critic=jnp.asarray(self.lr_critic, jnp.float32),
            lr_temperature=jnp.asarray(self.lr_temperature, jnp.float32),
            reward_scale=jnp.asarray(self.reward_scale, jnp.float32),
        )


def preset(algo: str, **overrides) -> HParams:
    """The algorithm as hyperparameters (DESIGN.md): sac = {delta: 0}, oac = no line search."""
    if algo not in ALGOS:
        raise ValueError(f"--algo must be one of {', '.join(ALGOS)}, got {algo!r}")
    hparams = HParams().replace(**overrides)
    # The algorithm's defining fields come last, so a sweep-wide --delta cannot turn SAC optimistic.
    if algo == "sac":
        hparams = hparams.replace(delta=0.0, line_search=False)
    elif algo == "oac":
        hparams = hparams.replace(line_search=False)
    else:
        hparams = hparams.replace(line_search=True)
    return hparams
