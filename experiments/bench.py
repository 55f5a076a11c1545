"""Side-by-side throughput on one GPU: raw MJX, Brax's SAC trainer, and jtroac at the same settings.

    python experiments/bench.py --parts paper,sweep,brax,fast,learner,search,ceiling --out DIR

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


def ceiling(env_name: str, batch: int, physics: str, steps: int = 200, auto_reset: bool = False) -> dict:
    """Raw env steps/s with random actions in a jitted lax.scan (no learner). auto_reset: through
    jtroac's AutoReset, whose reset runs every step under vmap (DESIGN.md asks what that costs)."""
    from jtroac.envs import AutoReset, make_env, step_keeping_types, strip_weak_types

    raw = make_env(env_name, physics)
    env = AutoReset(raw, 1000) if auto_reset else raw
    step = (lambda s, a: env.step(s, a)[0]) if auto_reset else (lambda s, a: step_keeping_types(raw, s, a))
    state = strip_weak_types(jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch)))

    @jax.jit
    def rollout(state, key):
        def one(state, k):
            action = jax.random.uniform(k, (batch, env.action_size), minval=-1, maxval=1)
            return jax.vmap(step)(state, action), None
        return jax.lax.scan(one, state, jax.random.split(key, steps))[0]

    start = time.perf_counter()
    state = jax.block_until_ready(rollout(state, jax.random.PRNGKey(1)))
    compile_s = time.perf_counter() - start
    state = jax.block_until_ready(rollout(state, jax.random.PRNGKey(2)))  # second call: see DESIGN.md
    start = time.perf_counter()
    jax.block_until_ready(rollout(state, jax.random.PRNGKey(3)))
    seconds = time.perf_counter() - start
    label = f"ceiling b{batch} {physics}" + (" with AutoReset" if auto_reset else "")
    return {"part": label, "env_steps_per_s": batch * steps / seconds, "compile_s": compile_s}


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
               warmup: int, label: str, physics: str = "brax", epochs: int = 3, **hp) -> dict:
    """jtroac's trainer; env steps/s (all agents) over the epochs after the first, training only
    (evaluation is timed apart, as Brax's training/sps leaves it out)."""
    from jtroac import cli
    from jtroac.train import train

    argv = ["--algo", algos, "--seeds", str(seeds), "--env", env_name, "--num-envs", str(num_envs), "--utd", str(utd),
            "--batch-size", str(batch), "--epoch-steps", str(epoch_steps), "--steps", str(epochs * epoch_steps),
            "--warmup", str(warmup), "--physics", physics, "--checkpoint-every", "0"]
    for name, value in hp.items():
        flag = "--" + name.replace("_", "-")
        argv += [flag] if value is True else [flag, str(value)]
    args = cli.parse(argv)
    config, agents = cli.config(args), cli.agents(args)
    rows = train(config, agents, log=lambda line: print("  ", line, flush=True))
    steady = [r for r in rows if r["epoch"] > 0 and r["agent"] == rows[0]["agent"]]
    seconds = np.mean([r["train_seconds"] for r in steady])
    updates = np.mean([r["gradient_steps"] for r in steady])
    return {"part": f"jtroac {algos} x{seeds} {label}", "env_steps_per_s": len(agents) * epoch_steps / seconds,
            "gradient_steps_per_s": len(agents) * updates / seconds, "compile_s": rows[0]["compile_seconds"],
            "eval_s": float(np.mean([r["eval_seconds"] for r in steady])),
            "eval_return": float(np.mean([r["eval_return"] for r in rows if r["epoch"] == rows[-1]["epoch"]]))}


def explore_all_candidates(q_ub, mu, std, *, delta, alpha, max_backtracks, line_search, k_max: int):
    """The same (mean, j) as jtroac.exploration.explore, from all k_max + 1 candidates in one
    batched critic call instead of a while_loop (the alternative issue 4 asks to measure)."""
    from jtroac.exploration import optimistic_shift

    q_mu, grad = jax.value_and_grad(q_ub)(mu)
    shift = optimistic_shift(grad, std, delta)
    j = jnp.arange(k_max + 1)
    candidates = mu + (alpha ** j.astype(mu.dtype))[:, None] * shift
    accepted = (jax.vmap(q_ub)(candidates) > q_mu) & (j <= max_backtracks)
    first = jnp.where(accepted.any(), jnp.argmax(accepted), max_backtracks + 1)
    optimistic = delta > 0
    j_final = jnp.where(line_search, first, 0)
    fell_back = line_search & (j_final > max_backtracks)
    mean = jnp.where(optimistic & ~fell_back, mu + alpha ** jnp.minimum(j_final, max_backtracks) * shift, mu)
    return mean, jnp.where(optimistic, j_final, 0).astype(jnp.int32)


def search_cost(env_name: str, states: int, k: int = 10, calls: int = 100) -> list[dict]:
    """TROAC's search alone for `states` states of one agent: the while_loop against all
    candidates at once, with an untrained critic (most states accept early) and with a UCB
    that rejects every candidate (K + 1 critic calls for every state: the worst case)."""
    from jtroac.config import preset
    from jtroac.envs import make_env
    from jtroac.exploration import explore
    from jtroac.learner import init as learner_init, make_networks
    from jtroac.networks import confidence_bound

    env = make_env(env_name)
    nets = make_networks((256, 256), env.action_size)
    hp = preset("troac", max_backtracks=k).as_arrays()
    learner = learner_init(jax.random.PRNGKey(0), nets, hp, env.observation_size, env.action_size)
    results = []
    for case in ("untrained critic", "every candidate rejected"):
        penalty = 0.0 if case == "untrained critic" else 1e6

        def search(use_loop: bool, obs):
            mu, std = nets.actor.apply(learner.actor_params, obs)

            def one(o, m, s):
                def q_ub(a):
                    q = confidence_bound(nets.critic.apply(learner.critic_params, o, jnp.tanh(a)), hp.beta_ub)
                    return q - penalty * jnp.sum((a - jax.lax.stop_gradient(m)) ** 2)

                kw = dict(delta=hp.delta, alpha=hp.alpha, max_backtracks=hp.max_backtracks, line_search=hp.line_search)
                if use_loop:
                    r = explore(q_ub, m, s, **kw)
                    return r.mean, r.j
                return explore_all_candidates(q_ub, m, s, k_max=k, **kw)

            return jax.vmap(one)(obs, mu, std)

        def timed(use_loop: bool) -> tuple[float, float]:
            @jax.jit
            def many(key):
                def body(total, k):
                    obs = jax.random.normal(k, (states, env.observation_size))
                    mean, j = search(use_loop, obs)
                    return total + mean.sum() + j.mean(), None
                return jax.lax.scan(body, 0.0, jax.random.split(key, calls))[0]
            jax.block_until_ready(many(jax.random.PRNGKey(1)))
            start = time.perf_counter()
            jax.block_until_ready(many(jax.random.PRNGKey(2)))
            ms = (time.perf_counter() - start) / calls * 1e3
            obs = jax.random.normal(jax.random.PRNGKey(3), (states, env.observation_size))
            _, j = jax.jit(search, static_argnums=0)(use_loop, obs)
            return ms, float(j.mean())

        loop_ms, loop_j = timed(True)
        batched_ms, batched_j = timed(False)
        results.append({"part": f"troac search, {states} states, K={k}, {case}", "while_loop_ms": loop_ms,
                        "all_candidates_ms": batched_ms, "mean_j": loop_j, "same_mean_j": loop_j == batched_j})
    return results


def learner_cost(env_name: str, agents: int, batch: int = 256, updates: int = 1000) -> dict:
    """jtroac's gradient step alone (sample from a full 1M buffer, update, Polyak), `agents`
    vmapped, in a jitted lax.scan: DESIGN.md's floor is 0.108 ms (1 agent), 0.281 ms (15)."""
    from jtroac import buffer as replay
    from jtroac import learner as learner_lib
    from jtroac.config import preset
    from jtroac.envs import AutoReset, make_env

    env = AutoReset(make_env(env_name), 1000)
    obs_size, act_size = env.observation_size, env.action_size
    nets = learner_lib.make_networks((256, 256), act_size)
    hp = jax.tree_util.tree_map(lambda x: jnp.stack([x] * agents), preset("troac").as_arrays())

    def init(key):
        k_learner, k_data = jax.random.split(key)
        o, a = jax.random.normal(k_data, (2, 1_000_000, obs_size)), jnp.tanh(jax.random.normal(k_data, (1_000_000, act_size)))
        data = learner_lib.Batch(o[0], a, o[0, :, 0], o[1], o[1, :, 0] > 2.0)
        buffer = replay.add(replay.init(jax.tree_util.tree_map(lambda x: x[0], data), 1_000_000), data)
        return learner_lib.init(k_learner, nets, preset("troac").as_arrays(), obs_size, act_size), buffer

    learners, buffers = jax.jit(jax.vmap(init))(jax.random.split(jax.random.PRNGKey(0), agents))

    @jax.jit
    def many(learners, key):
        def one_agent(learner, buffer, hp, key):
            def step(learner, k):
                k_sample, k_update = jax.random.split(k)
                return learner_lib.update(nets, learner, replay.sample(buffer, k_sample, batch), k_update, hp)[0], None
            return jax.lax.scan(step, learner, jax.random.split(key, updates))[0]
        return jax.vmap(one_agent)(learners, buffers, hp, jax.random.split(key, agents))

    start = time.perf_counter()
    learners = jax.block_until_ready(many(learners, jax.random.PRNGKey(1)))
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    jax.block_until_ready(many(learners, jax.random.PRNGKey(2)))
    ms = (time.perf_counter() - start) / updates * 1e3
    return {"part": f"learner alone, {agents} agent(s), batch {batch}", "ms_per_update": ms,
            "gradient_steps_per_s": agents * 1e3 / ms, "compile_s": compile_s}


def markdown(results: list[dict]) -> str:
    rows = [r for r in results if "env_steps_per_s" in r]
    lines = ["| part | env steps/s | grad steps/s | ratio | compile (s) | eval per epoch (s) | eval return |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        compile_s = r.get("compile_s", r.get("first_epoch_with_compile_and_prefill_s"))
        cells = [r["part"], f"{r['env_steps_per_s']:.0f}", fmt(r.get("gradient_steps_per_s"), ".0f"),
                 f"{r['ratio']:.2f}x {r['vs']}" if "ratio" in r else "", fmt(compile_s, ".1f"), fmt(r.get("eval_s"), ".1f"),
                 fmt(r.get("eval_return"), ".1f")]
        lines.append("| " + " | ".join(cells) + " |")
    learners = [r for r in results if "ms_per_update" in r]
    if learners:
        lines += ["", "| learner | ms per (vmapped) update | grad steps/s | compile (s) |", "|---|---|---|---|"]
        for r in learners:
            lines.append(f"| {r['part']} | {r['ms_per_update']:.3f} | {r['gradient_steps_per_s']:.0f} | {r['compile_s']:.1f} |")
    searches = [r for r in results if "while_loop_ms" in r]
    if searches:
        lines += ["", "| search | while_loop (ms) | all candidates (ms) | mean j | same j |", "|---|---|---|---|---|"]
        for r in searches:
            lines.append(f"| {r['part']} | {r['while_loop_ms']:.3f} | {r['all_candidates_ms']:.3f} | "
                         f"{r['mean_j']:.2f} | {r['same_mean_j']} |")
    return "\n".join(lines)


def fmt(value, spec: str) -> str:
    return "" if value is None else format(value, spec)


PARTS = ("paper", "sweep", "brax", "fast", "learner", "search", "ceiling")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated, of {', '.join(PARTS)}")
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--epoch-steps", type=int, default=12800,
                        help="env steps per agent per timed epoch at Brax's settings (128 envs)")
    parser.add_argument("--paper-epoch-steps", type=int, default=1000,
                        help="env steps per agent per timed epoch in the paper's regime (1 env)")
    parser.add_argument("--algos", default="sac,oac,troac",
                        help="jtroac algorithms to time one by one (the sweep is always sac,oac,troac x 5)")
    parser.add_argument("--sweep-envs", type=int, default=128, help="envs per agent of the reproduction's sweep")
    parser.add_argument("--out", default="bench-out")
    args = parser.parse_args(argv)
    parts = [p for p in args.parts.split(",") if p]
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        parser.error(f"--parts: unknown {', '.join(unknown)}; choose from {', '.join(PARTS)}")
    os.makedirs(args.out, exist_ok=True)
    results, baselines = [], {}
    device = str(jax.devices()[0].device_kind)
    algos = args.algos.split(",")
    brax_like = dict(num_envs=128, utd=0.5, batch=512, warmup=8192, gamma=0.997, lr=6e-4, reward_scale=30.0,
                     normalize_observations=True)
    paper = dict(num_envs=1, utd=1.0, batch=256, warmup=args.paper_epoch_steps // 2, epochs=2)

    def record(result, vs=None, scale=1.0):
        """vs: the baseline's name (its figure times `scale`, e.g. 1 for 15 runs in sequence)."""
        result["device"] = device
        if vs in baselines:
            result["vs"], result["ratio"] = vs, result["env_steps_per_s"] / (scale * baselines[vs])
        results.append(result)
        print(json.dumps(result), flush=True)
        with open(os.path.join(args.out, "bench.json"), "w") as f:
            json.dump(results, f, indent=2)
        with open(os.path.join(args.out, "bench.md"), "w") as f:
            f.write(markdown(results) + "\n")
        return result

    def baseline(name, result):
        baselines[name] = record(result)["env_steps_per_s"]

    if "paper" in parts:  # 1 env per agent, 1 gradient step per env step, batch 256
        settings = dict(num_envs=1, batch_size=256, grad_updates_per_step=1, discounting=0.99, learning_rate=3e-4,
                        reward_scaling=1.0, min_replay_size=args.paper_epoch_steps // 2)
        baseline("brax-1", brax_sac(args.env, args.paper_epoch_steps, settings, "paper regime (1 env, 1 update/step)"))
        for algo in algos:
            record(jtroac_run(args.env, algo, 1, epoch_steps=args.paper_epoch_steps, label="paper regime", **paper),
                   vs="brax-1")
    if "sweep" in parts:
        # 15 Brax runs one after another run at one run's env steps/s: the ratio is to that.
        record(jtroac_run(args.env, "sac,oac,troac", 5, epoch_steps=args.paper_epoch_steps,
                          label="sweep, paper regime", **paper), vs="brax-1")
    if "brax" in parts:
        baseline("brax-128", brax_sac(args.env, args.epoch_steps, BRAX_HOPPER,
                                      "hopper settings (128 envs, batch 512, 64 updates)"))
        for algo in algos:
            result = record(jtroac_run(args.env, algo, 1, epoch_steps=args.epoch_steps, label="brax hopper settings",
                                       **brax_like), vs="brax-128")
            if algo == "sac":
                baselines["sac-128"] = result["env_steps_per_s"]
    if "fast" in parts:
        baseline("ceiling-128-fast", ceiling(args.env, 128, "fast"))
        for algo in algos:
            result = record(jtroac_run(args.env, algo, 1, epoch_steps=args.epoch_steps,
                                       label="brax settings, physics fast", physics="fast", **brax_like),
                            vs="sac-128-fast")
            if algo == "sac":
                baselines["sac-128-fast"] = result["env_steps_per_s"]
    if "learner" in parts:
        for agents in (1, 15):
            record(learner_cost(args.env, agents))
    if "search" in parts:
        for states in (128, 15 * args.sweep_envs):
            for result in search_cost(args.env, states):
                record(result)
    if "ceiling" in parts:
        for batch in (1, 15, 128, 15 * args.sweep_envs):
            baseline(f"ceiling-{batch}", ceiling(args.env, batch, "brax"))
        record(ceiling(args.env, 128, "brax", auto_reset=True), vs="ceiling-128")
    print(markdown(results))


if __name__ == "__main__":
    main()
