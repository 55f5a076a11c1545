"""Roll out a saved policy on its own: python -m jtroac.evaluate RUN_DIR.

Loads only the actors' parameters from the run's latest checkpoint (policy-only checkpoints,
--no-checkpoint-buffer, are enough) and prints each agent's deterministic returns. With
--physics, under other solver settings than the run trained with: a policy trained with
--physics fast, rolled out in the env as Brax defines it, says what the cheaper physics cost.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import sys
from typing import NamedTuple, Optional

import tyro

from jtroac.cli import parse_options
from jtroac.config import GYMNASIUM_ENVS, INT32_LIMIT, ConfigError, check, is_integer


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
    physics_impl: Optional[str] = None
    """MJX's implementation to roll out under, jax or warp (default: the run's own)."""
    gymnasium: bool = False
    """Also roll the policies out in Gymnasium's own environment (C MuJoCo, on the CPU), for runs on
    Hopper-v5, HalfCheetah-v5, Ant-v5 or Walker2d-v5: where others measure theirs."""


class Evaluation(NamedTuple):
    returns: dict  # {agent name: returns [episodes]} in the MJX environment
    epochs: int  # of the checkpoint evaluated
    gymnasium: dict | None  # the same in Gymnasium's own environment, where asked for


class Policies(NamedTuple):
    """A run's saved actors, ready to roll out: what evaluation, rendering and export share."""

    config: object  # the run's Config, with the caller's changes
    agents: list  # its Agents, in the checkpoint's order
    program: object  # jtroac.program.make_train(config): its nets, env and evaluate
    policy: dict  # {"actor": actor params, "obs_stats": observation statistics}, stacked over agents
    epochs: int  # of the checkpoint read


def load_policies(run_dir: str, saved: dict | None = None, **changes) -> Policies:
    """The actors of a run's latest checkpoint (policy-only checkpoints are enough); `saved`: its
    config.json as the caller read it (rundir.read_config), else read here; `changes` replace
    fields of the run's Config (eval_episodes, physics, physics_impl). A ConfigError (one line) for a run that
    cannot be read."""
    import jax

    from jtroac import checkpoint
    from jtroac.program import make_train
    from jtroac.rundir import RunDirError, checkpoint_dir, config_of, read_config
    from jtroac.sweep import stack

    config, agents = config_of(read_config(run_dir, option="RUN_DIR") if saved is None else saved)
    config = dataclasses.replace(config, **changes)
    program = make_train(config, agents=len(agents))
    _, hparams = stack(agents)
    states = jax.eval_shape(jax.vmap(program.init), jax.random.split(jax.random.PRNGKey(0), len(agents)), hparams)
    for attempt in range(2):
        mngr = checkpoint.manager(checkpoint_dir(run_dir), read_only=True)
        step = checkpoint.latest(mngr)
        if step is None:
            raise RunDirError(f"RUN_DIR {run_dir}: no checkpoint in {checkpoint_dir(run_dir)} (the run saved none: "
                              "it was trained with --checkpoint-every 0, or stopped before its first)")
        try:
            policy = checkpoint.restore_policy(mngr, step, checkpoint.policy_of(states))
            return Policies(config, agents, program, policy, step)
        except checkpoint.Unreadable as error:
            # A run still training keeps its latest two checkpoints: one read while the run
            # saved two more is gone, and the newest is read instead, once.
            if attempt == 0 and not os.path.isdir(error.path):
                continue
            raise RunDirError(f"RUN_DIR {run_dir}: {error}; if it is damaged, delete it to evaluate the one before "
                              "it") from None


def evaluate_run(run_dir: str, episodes: int | None = None, seed: int = 12345, physics: str | None = None,
                 gymnasium: bool = False, physics_impl: str | None = None) -> Evaluation:
    """The deterministic returns of the latest checkpoint's policies; a ConfigError (one line)
    for an option that does not fit the run or a run that cannot be read. With `gymnasium`, also
    in Gymnasium's own environment (runs on Hopper-v5, HalfCheetah-v5, Ant-v5 or Walker2d-v5)."""
    import jax
    import numpy as np

    from jtroac.rundir import read_config

    saved = read_config(run_dir, option="RUN_DIR")  # read once: readable, and written by the trainer
    env = saved["config"]["env"]
    check(not gymnasium or env in GYMNASIUM_ENVS, f"--gymnasium rolls out in Gymnasium's own environment, which "
          f"jtroac offers for {', '.join(GYMNASIUM_ENVS)}; {run_dir} trained on {env}")
    check(is_integer(seed) and 0 <= seed < 2**32, f"--seed must be an integer in [0, 2**32) (a 32-bit PRNG key), "
          f"got {seed!r}")
    changes = {}
    if episodes is not None:
        check(is_integer(episodes) and 1 <= episodes < INT32_LIMIT,
              f"--episodes must be an integer >= 1 and below 2**31 (counted in int32), got {episodes!r}")
        changes["eval_episodes"] = episodes
    if physics is not None:
        changes["physics"] = physics
    if physics_impl is not None:
        changes["physics_impl"] = physics_impl
    config, agents, program, policy, step = load_policies(run_dir, saved, **changes)
    keys = jax.random.split(jax.random.PRNGKey(seed), len(agents))
    returns = np.asarray(jax.jit(program.evaluate)(policy["actor"], policy["obs_stats"], keys))
    theirs = in_gymnasium(program, policy, config, [a.name for a in agents], seed) if gymnasium else None
    return Evaluation({a.name: returns[i] for i, a in enumerate(agents)}, step, theirs)


def deterministic_actor(program, config):
    """act(actor_params, obs_stats, obs) -> tanh(mu): one agent's deterministic policy, the
    observation normalisation of the run folded in, at its matmul precision."""
    import jax.numpy as jnp

    from jtroac import normalizer
    from jtroac.program import at_matmul_precision

    @functools.partial(at_matmul_precision, config.matmul_precision)
    def act(actor_params, obs_stats, obs):
        if config.normalize_observations:
            obs = normalizer.normalize(obs_stats, obs)
        return jnp.tanh(program.nets.actor.apply(actor_params, obs)[0])

    return act


def in_gymnasium(program, policy, config, names: list[str], seed: int = 12345) -> dict:
    """{agent name: returns [eval_episodes]} of the deterministic policies in Gymnasium's own
    environment (C MuJoCo, float64, its TimeLimit at the run's episode length), one episode after
    another, episode i from Gymnasium's reset(seed=seed + i)."""
    import gymnasium
    import jax
    import jax.numpy as jnp
    import numpy as np

    env = gymnasium.make(config.env, max_episode_steps=config.episode_length)
    act = jax.jit(deterministic_actor(program, config))
    returns = {}
    for i, name in enumerate(names):
        params, stats = jax.tree_util.tree_map(lambda x: x[i], (policy["actor"], policy["obs_stats"]))
        totals = []
        for episode in range(config.eval_episodes):
            obs, _ = env.reset(seed=seed + episode)
            total, done = 0.0, False
            while not done:
                action = np.asarray(act(params, stats, jnp.asarray(obs, jnp.float32)), np.float64)
                obs, reward, terminated, truncated, _ = env.step(action)
                total, done = total + reward, terminated or truncated
            totals.append(total)
        returns[name] = np.array(totals)
    env.close()
    return returns


def main(argv=None) -> int:
    try:
        args = parse_options(Args, argv, "python -m jtroac.evaluate")
        returns, step, theirs = evaluate_run(args.run_dir, args.episodes, args.seed, args.physics, args.gymnasium,
                                             args.physics_impl)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    theirs = theirs or {}
    physics = f" under --physics {args.physics}" if args.physics else ""
    physics += f" with --physics-impl {args.physics_impl}" if args.physics_impl else ""
    print(f"policies after epoch {step} of {args.run_dir}{physics}")
    for name, values in returns.items():
        line = f"{name}: return {values.mean():.1f} +- {values.std():.1f} over {len(values)} episodes (MJX)"
        if name in theirs:
            line += f"; in Gymnasium {theirs[name].mean():.1f} +- {theirs[name].std():.1f}"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
