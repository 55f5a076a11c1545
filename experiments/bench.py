"""Side-by-side throughput on one GPU: raw MJX, Brax's SAC trainer, and jtroac at the same settings.

    python experiments/bench.py --parts ceiling,brax,jtroac --out DIR

Writes DIR/bench.json and DIR/bench.md. Every figure is steady state (after compilation and,
for Brax, after prefill); compile times are reported apart. Brax's SAC trainer calls
jax.device_put_replicated / device_put_sharded, which jax 0.10 and 0.11 no longer have: the
shim below (stack along a new leading axis, one entry per device) stays in this script.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

# Brax's hopper settings (brax/training/agents/sac README and its published config).
BRAX_HOPPER = dict(num_envs=128, batch_size=512, grad_updates_per_step=64, discounting=0.997,
                   learning_rate=6e-4, reward_scaling=30.0, min_replay_size=8192)


def install_brax_shim():
    if not hasattr(jax, "device_put_replicated"):
        jax.device_put_replicated = lambda x, devices: jax.tree_util.tree_map(
            lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices))), x)
    if not hasattr(jax, "device_put_sharded"):
        jax.device_put_sharded = lambda xs, devices: jax.tree_util.tree_map(
            lambda *a: jax.device_put(jnp.stack(a)), *xs)


def ceiling(env_name: str, batch: int, physics: str, steps: int = 200) -> dict:
    """Raw env steps/s with random actions in a jitted lax.scan (no reset, no learner)."""
    from jtroac.envs import make_env, step_keeping_types, strip_weak_types

    env = make_env(env_name, physics)
    state = strip_weak_types(jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch)))

    @jax.jit
    def rollout(state, key):
        def one(state, k):
            action = jax.random.uniform(k, (batch, env.action_size), minval=-1, maxval=1)
            return jax.vmap(lambda s, a: step_keeping_types(env, s, a))(state, action), None
        return jax.lax.scan(one, state, jax.random.split(key, steps))[0]

    start = time.perf_counter()
    state = jax.block_until_ready(rollout(state, jax.random.PRNGKey(1)))
    compile_s = time.perf_counter() - start
    state = jax.block_until_ready(rollout(state, jax.random.PRNGKey(2)))  # second call: see DESIGN.md
    start = time.perf_counter()
    jax.block_until_ready(rollout(state, jax.random.PRNGKey(3)))
    seconds = time.perf_counter() - start
    return {"part": f"ceiling b{batch} {physics}", "env_steps_per_s": batch * steps / seconds, "compile_s": compile_s}


def brax_sac(env_name: str, epoch_env_steps: int, settings: dict, label: str) -> dict:
    """Brax's own SAC trainer; steady env steps/s of its last training epoch (3 evals: 2 epochs)."""
    install_brax_shim()
    from brax import envs as brax_envs
    from brax.training.agents.sac import train as sac

    env = brax_envs.get_environment(env_name, backend="mjx")
    times, records = [time.perf_counter()], []

    def progress(step, metrics):
        times.append(time.perf_counter())
        records.append({k: float(v) for k, v in metrics.items() if np.ndim(v) == 0})

    sac.train(environment=env, num_timesteps=2 * epoch_env_steps, episode_length=1000, num_evals=3,
              num_eval_envs=10, max_replay_size=1_000_000, progress_fn=progress, seed=0, **settings)
    last = records[-1]
    # times: start, initial eval, after epoch 1 (+ its eval), after epoch 2 (+ its eval)
    return {"part": f"brax sac {label}", "env_steps_per_s": last["training/sps"],
            "first_epoch_with_compile_and_prefill_s": times[2] - times[1],
            "eval_return": last.get("eval/episode_reward")}


def jtroac_run(env_name: str, algos: str, seeds: int, num_envs: int, utd: float, batch: int, epoch_steps: int,
               warmup: int, label: str, physics: str = "brax", **hp) -> dict:
    """jtroac's trainer; env steps/s (all agents) over the epochs after the first."""
    from jtroac import cli
    from jtroac.train import train

    argv = ["--algo", algos, "--seeds", str(seeds), "--env", env_name, "--num-envs", str(num_envs), "--utd", str(utd),
            "--batch-size", str(batch), "--epoch-steps", str(epoch_steps), "--steps", str(3 * epoch_steps),
            "--warmup", str(warmup), "--physics", physics, "--checkpoint-every", "0"]
    for name, value in hp.items():
        flag = "--" + name.replace("_", "-")
        argv += [flag] if value is True else [flag, str(value)]
    args = cli.parse(argv)
    config, agents = cli.config(args), cli.agents(args)
    rows = train(config, agents, log=lambda line: print("  ", line, flush=True))
    steady = [r for r in rows if r["epoch"] > 0]
    seconds = np.mean([r["epoch_seconds"] for r in steady])
    updates = np.mean([r["gradient_steps"] for r in steady])
    return {"part": f"jtroac {algos} x{seeds} {label}", "env_steps_per_s": len(agents) * epoch_steps / seconds,
            "gradient_steps_per_s": len(agents) * updates / seconds, "compile_s": rows[0]["compile_seconds"],
            "eval_return": float(np.mean([r["eval_return"] for r in rows if r["epoch"] == rows[-1]["epoch"]]))}


def markdown(results: list[dict]) -> str:
    lines = ["| part | env steps/s | grad steps/s | compile (s; Brax: first epoch with compile and prefill) "
             "| eval return |", "|---|---|---|---|---|"]
    for r in results:
        compile_s = r.get("compile_s", r.get("first_epoch_with_compile_and_prefill_s"))
        grad = r.get("gradient_steps_per_s")
        lines.append(f"| {r['part']} | {r['env_steps_per_s']:.0f} | {'' if grad is None else f'{grad:.0f}'} | "
                     f"{'' if compile_s is None else f'{compile_s:.1f}'} | {r.get('eval_return') or ''} |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default="ceiling,brax,jtroac")
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--epoch-steps", type=int, default=12800, help="env steps per agent per timed epoch")
    parser.add_argument("--algos", default="sac,troac", help="jtroac algorithms to time, one run each")
    parser.add_argument("--out", default="bench-out")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    parts, results = args.parts.split(","), []
    device = str(jax.devices()[0].device_kind)
    brax_like = dict(num_envs=128, utd=0.5, batch=512, warmup=8192, gamma=0.997, lr=6e-4, reward_scale=30.0,
                     normalize_observations=True)

    def record(result):
        result["device"] = device
        results.append(result)
        print(json.dumps(result), flush=True)
        with open(os.path.join(args.out, "bench.json"), "w") as f:
            json.dump(results, f, indent=2)
        with open(os.path.join(args.out, "bench.md"), "w") as f:
            f.write(markdown(results) + "\n")

    if "ceiling" in parts:
        record(ceiling(args.env, 128, "brax"))
    if "brax" in parts:
        record(brax_sac(args.env, args.epoch_steps, BRAX_HOPPER, "hopper settings (128 envs, batch 512, 64 updates)"))
    if "jtroac" in parts:
        for algo in args.algos.split(","):
            record(jtroac_run(args.env, algo, 1, epoch_steps=args.epoch_steps, label="brax hopper settings", **brax_like))
    if "fast" in parts:
        record(ceiling(args.env, 128, "fast"))
        for algo in args.algos.split(","):
            record(jtroac_run(args.env, algo, 1, epoch_steps=args.epoch_steps, label="brax settings, physics fast",
                              physics="fast", **brax_like))
    print(markdown(results))


if __name__ == "__main__":
    main()
