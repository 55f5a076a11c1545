"""Roll out a saved policy on its own: python -m jtroac.evaluate RUN_DIR.

Loads only the actors' parameters from the run's latest checkpoint (policy-only checkpoints,
--no-checkpoint-buffer, are enough) and prints each agent's deterministic returns. With
--physics, under other solver settings than the run trained with: a policy trained with
--physics fast, rolled out in the env as Brax defines it, says what the cheaper physics cost.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Optional

import jax
import numpy as np
import tyro


@dataclasses.dataclass
class Args:
    """Evaluate every agent of a run directory with the deterministic policy tanh(mu)."""

    run_dir: tyro.conf.Positional[str]
    """A run directory written by python -m jtroac.train."""
    episodes: Optional[int] = None
    """Episodes per agent, run as one batch (default: the run's --eval-episodes)."""
    seed: int = 12345
    """Seed of the evaluation episodes' start states."""
    physics: Optional[str] = None
    """Solver settings to roll out under, brax or fast (default: the run's own)."""


def evaluate(run_dir: str, episodes: int | None = None, seed: int = 12345, physics: str | None = None):
    """({agent name: returns [episodes]}, epochs done) of the latest checkpoint's policies; a
    cli.UsageError for an option that does not fit the run."""
    from jtroac import checkpoint, cli
    from jtroac.rundir import checkpoint_dir, config_of
    from jtroac.train import make_train, stack_agents, unreadable_checkpoint_refused

    saved = cli.saved_run(run_dir, option="RUN_DIR")  # read once: readable, and written by the trainer
    if not 0 <= seed < 2**32:
        raise cli.UsageError(f"--seed must be in [0, 2**32) (a 32-bit PRNG key), got {seed}")
    config, agents = config_of(saved)
    if episodes is not None:
        if not 1 <= episodes < 2**31:
            raise cli.UsageError(f"--episodes must be >= 1 and below 2**31 (counted in int32), got {episodes}")
        config = dataclasses.replace(config, eval_episodes=episodes)
    if physics is not None:
        cli.check_physics(physics, config.env)
        config = dataclasses.replace(config, physics=physics)
    mngr = checkpoint.manager(run_dir, read_only=True)
    step = checkpoint.latest(mngr)
    if step is None:
        raise FileNotFoundError(f"RUN_DIR {run_dir}: no checkpoint in {checkpoint_dir(run_dir)} (the run saved none: "
                                "it was trained with --checkpoint-every 0, or stopped before its first)")
    trainer = make_train(config)
    _, hparams = stack_agents(agents)
    states = jax.eval_shape(jax.vmap(trainer.init), jax.random.split(jax.random.PRNGKey(0), len(agents)), hparams)
    with unreadable_checkpoint_refused(run_dir, step, option="RUN_DIR", then="evaluate"):
        policy = checkpoint.restore_policy(mngr, step, checkpoint.policy_of(states))
    keys = jax.random.split(jax.random.PRNGKey(seed), len(agents))
    returns = np.asarray(jax.jit(jax.vmap(trainer.evaluate))(policy["actor"], policy["obs_stats"], keys))
    return {a.name: returns[i] for i, a in enumerate(agents)}, step


def main(argv=None) -> int:
    args = tyro.cli(Args, args=argv, prog="python -m jtroac.evaluate")
    from jtroac.cli import UsageError
    from jtroac.train import ResumeError

    try:
        returns, step = evaluate(args.run_dir, args.episodes, args.seed, args.physics)
    except (UsageError, FileNotFoundError, ResumeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    physics = f" under --physics {args.physics}" if args.physics else ""
    print(f"policies after epoch {step} of {args.run_dir}{physics}")
    for name, values in returns.items():
        print(f"{name}: return {values.mean():.1f} +- {values.std():.1f} over {len(values)} episodes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
