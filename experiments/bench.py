"""Side-by-side throughput on one GPU: raw MJX, Brax's SAC trainer, and jtroac at the same settings.

    python experiments/bench.py --parts paper,sweep,brax,fast,xla,learner,search,ceiling,twins,profile --out DIR

Writes DIR/bench.json and DIR/bench.md. Every figure is steady state (after compilation and,
for Brax, after prefill); compile times are reported apart. Brax's SAC trainer calls
jax.device_put_replicated / device_put_sharded, which jax 0.10 and 0.11 no longer have: the
shim below (stack along a new leading axis, one entry per device) stays in this script.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import time

import jax
import jax.numpy as jnp
import numpy as np

import jtroac
import jtroac.warp_physics

# Brax's hopper settings (brax/training/agents/sac README and its published config), as Brax's
# SAC trainer takes them. jtroac's side of the same run is its preset "brax-hopper"
# (jtroac.PRESETS), which hopper_settings checks against these.
BRAX_HOPPER = dict(num_envs=128, batch_size=512, grad_updates_per_step=64, discounting=0.997,
                   learning_rate=6e-4, reward_scaling=30.0, min_replay_size=8192, normalize_observations=True)


def jtroac_settings(brax: dict) -> dict:
    """jtroac's options (jtroac_args' settings) for the same run as Brax's settings `brax`."""
    return dict(num_envs=brax["num_envs"], utd=brax["grad_updates_per_step"] / brax["num_envs"],
                batch=brax["batch_size"], warmup=brax["min_replay_size"], gamma=brax["discounting"],
                lr=brax["learning_rate"], reward_scale=brax["reward_scaling"],
                normalize_observations=brax.get("normalize_observations", False))


def preset_settings(name: str) -> dict:
    """jtroac_args' settings of one of jtroac's presets (jtroac.PRESETS): its Config fields and
    hyperparameters, less the run's length, which the benchmark sets (--epoch-steps)."""
    preset = jtroac.PRESETS[name]
    renamed = {"batch_size": "batch"}  # jtroac_args' name
    config = {renamed.get(k, k): v for k, v in preset.config.items() if k not in ("total_steps", "epoch_steps")}
    return {**config, **preset.hparams}


def same_setting(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    return isinstance(a, (int, float)) and isinstance(b, (int, float)) and math.isclose(a, b, rel_tol=1e-9)


def hopper_settings() -> dict:
    """jtroac's side of the runs at Brax's hopper settings: the preset brax-hopper, checked to be
    the run that BRAX_HOPPER gives Brax's trainer, so that the two cannot drift apart."""
    ours, brax = preset_settings("brax-hopper"), jtroac_settings(BRAX_HOPPER)
    differ = [k for k in dict.fromkeys([*brax, *ours]) if not same_setting(ours.get(k), brax.get(k))]
    if differ:
        raise ValueError("jtroac's preset brax-hopper is not the run of Brax's BRAX_HOPPER: "
                         + "; ".join(f"{k}: {ours.get(k)!r} against {brax.get(k)!r}" for k in differ))
    return ours


def time_steady(step, carry, *, repeats: int = 1):
    """step(carry, key) -> carry, jitted. Returns (seconds of the first call: compilation and one
    run; seconds of one steady call). A second call comes first, untimed: the first call's outputs
    may differ in weak types from its inputs, and then the second compiles again."""
    start = time.perf_counter()
    carry = jax.block_until_ready(step(carry, jax.random.PRNGKey(1)))
    first_call_s = time.perf_counter() - start
    carry = jax.block_until_ready(step(carry, jax.random.PRNGKey(2)))
    start = time.perf_counter()
    for i in range(repeats):
        carry = jax.block_until_ready(step(carry, jax.random.PRNGKey(3 + i)))
    return first_call_s, (time.perf_counter() - start) / repeats


def install_brax_shim():
    if not hasattr(jax, "device_put_replicated"):
        jax.device_put_replicated = lambda x, devices: jax.tree_util.tree_map(
            lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices))), x)
    if not hasattr(jax, "device_put_sharded"):
        jax.device_put_sharded = lambda xs, devices: jax.tree_util.tree_map(
            lambda *a: jax.device_put(jnp.stack(a)), *xs)


# How the env is stepped in the ceiling: "none" is the raw env under jtroac's two vmaps (agents,
# envs); "every step" and "on demand" add jtroac's resets (before and after 2026-12-14); "one
# vmap" is the raw env under a single vmap; "brax wrappers" is what Brax's SAC trainer steps
# (brax.envs.training.wrap: one vmap, its episode counter and its cached-state auto-reset). At
# batch 1 the last two say whether jtroac's gap to Brax lies in how the same env is stepped.
VARIANTS = ("none", "every step", "on demand", "one vmap", "brax wrappers")


def ceiling(env_name: str, batch: int, physics: str, steps: int = 200, variant: str = "none") -> dict:
    """Env steps/s with random actions in a jitted lax.scan (no learner), the env stepped as
    `variant` (VARIANTS) says. "on demand" is the trainer's path now (jtroac.program.reset_finished:
    a cond, skipped on steps where no episode ended)."""
    rollout, start, keys, row = ceiling_rollout(env_name, batch, physics, steps, variant)
    return time_ceiling(rollout, start(keys), row)


def ceiling_rollout(env_name: str, batch: int, physics: str, steps: int = 200, variant: str = "none"):
    """(rollout, start, keys, row): what `ceiling` times, jitted but not yet compiled; start(keys)
    is the rollout's first state."""
    step_keeping_types, reset_finished = jtroac.envs.step_keeping_types, jtroac.program.reset_finished

    raw = jtroac.envs.make_env(env_name, physics)
    env = jtroac.envs.AutoReset(raw, 1000)
    keys = jax.random.split(jax.random.PRNGKey(0), batch)[None]  # [1 agent, batch]
    if variant == "none":
        start = jax.jit(lambda k: jax.vmap(jax.vmap(env.reset))(k).inner)
        one_step = jax.vmap(jax.vmap(lambda s, a: step_keeping_types(raw, s, a)))
    elif variant == "every step":
        start = jax.jit(jax.vmap(jax.vmap(env.reset)))
        one_step = jax.vmap(jax.vmap(lambda s, a: env.step(s, a)[0]))
    elif variant == "on demand":
        start = jax.jit(jax.vmap(jax.vmap(env.reset)))

        def one_step(s, a):
            s, transition = jax.vmap(jax.vmap(env.step_without_reset))(s, a)
            return reset_finished(env, s, transition.done)
    elif variant == "one vmap":
        start = jax.jit(lambda k: jax.vmap(env.reset)(k[0]).inner)

        def one_step(s, a):
            return jax.vmap(lambda s, a: step_keeping_types(raw, s, a))(s, a[0])
    elif variant == "brax wrappers":
        from brax.envs.wrappers.training import wrap

        wrapped = wrap(raw, episode_length=1000)
        # AutoReset.reset's keys: the same first states
        start = jax.jit(lambda k: wrapped.reset(jax.vmap(lambda k: jax.random.split(k)[1])(k[0])))

        def one_step(s, a):
            return step_keeping_types(wrapped, s, a[0])
    else:
        raise ValueError(f"ceiling variant must be one of {', '.join(VARIANTS)}, got {variant!r}")

    @jax.jit
    def rollout(state, key):
        def one(state, k):
            return one_step(state, jax.random.uniform(k, (1, batch, env.action_size), minval=-1, maxval=1)), None
        return jax.lax.scan(one, state, jax.random.split(key, steps))[0]

    label = f"ceiling b{batch} {physics}" + ("" if variant == "none" else f", {variant}")
    return rollout, start, keys, {"part": label, "batch": batch, "steps": steps}


def time_ceiling(rollout, state, row: dict) -> dict:
    first_call_s, seconds = time_steady(rollout, state)
    final = rollout(state, jax.random.PRNGKey(0))
    # The variants step the same env with the same actions: equal sums where no episode ended.
    obs_sum = float(jnp.sum((final.inner if hasattr(final, "inner") else final).obs))
    return {"part": row["part"], "env_steps_per_s": row["batch"] * row["steps"] / seconds,
            "first_call_s": first_call_s, "final_obs_sum": obs_sum}


# Each Gymnasium task and the Brax task of the same robot.
TWINS = {"Hopper-v5": "hopper", "HalfCheetah-v5": "halfcheetah", "Ant-v5": "ant", "Walker2d-v5": "walker2d"}


def twins(task: str, batches, physics=("brax", "fast"), steps: int = 50, big_batch_steps: int = 10) -> list[dict]:
    """Raw env steps/s of the Gymnasium task `task` under each of `physics` (fast only at batches
    above 1, where training runs it), against its Brax twin (under brax), at each batch. Compiling
    the rollouts takes longer than timing them, so they compile side by side in threads (XLA's
    compiler releases the GIL), and then run one at a time. They are traced one at a time: a
    Gymnasium task's tracing swaps MJX's plane-capsule collider (jtroac.contact_frames), which a
    Brax task traced beside it would see."""
    import concurrent.futures

    lowered, rows = [], []
    for batch in batches:
        n = steps if batch <= 128 else big_batch_steps
        runs = [(TWINS[task], "brax")] + [(task, p) for p in physics if p == "brax" or batch > 1]
        for env_name, env_physics in runs:
            rollout, start, keys, row = ceiling_rollout(env_name, batch, env_physics, n)
            first = jax.eval_shape(start, keys)
            lowered.append((start.lower(keys), rollout.lower(first, jax.random.PRNGKey(1)), keys))
            rows.append(dict(row, env=env_name, twin=TWINS[task], part=f"{env_name} {row['part']}"))
    began = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(max(1, (os.cpu_count() or 2) - 1)) as pool:
        compiled = list(pool.map(lambda lowerings: (lowerings[0].compile(), lowerings[1].compile()), lowered))
    compile_all_s = time.perf_counter() - began
    results = []
    for (start, rollout), (_, _, keys), row in zip(compiled, lowered, rows):
        result = time_ceiling(rollout, start(keys), row)
        results.append(dict(result, env=row["env"], twin=row["twin"], batch=row["batch"], compile_all_s=compile_all_s))
    return results


# MJX's two implementations of the same physics: its own JAX code, and MuJoCo Warp (warp-lang).
IMPLS = ("jax", "warp")
IMPL_ENVS = ("hopper", "halfcheetah", "ant")
def env_model(env_name: str, physics: str = "brax"):
    """(MuJoCo model, frame skip) of a task under `physics`: a copy of its MjModel carrying the
    solver options of its MJX model, so that either implementation, built from it, runs the
    physics the task trains on."""
    raw = jtroac.envs.make_env(env_name, physics)
    return jtroac.warp_physics.solver_model(raw.sys.mj_model, raw.sys.opt), int(raw._n_frames)


def impl_model(model, impl: str):
    """The MJX model of `model` under `impl`, as training builds it: on warp with the iteration-limit
    warnings off. They are printed from the device for every world whose solve stops at its limit,
    which for ant (1 iteration) is every world at every step, and that printing slows the physics."""
    from mujoco import mjx

    return jtroac.warp_physics.warp_model(model) if impl == "warp" else mjx.put_model(model, impl=impl)


def impl_data(model, impl: str, batch: int):
    """One world's MJX data for `batch` vmapped worlds (MuJoCo Warp's contact buffer sized for them)."""
    from mujoco import mjx

    return jtroac.warp_physics.data_template(model, batch) if impl == "warp" else mjx.make_data(model, impl=impl)


def impl_env_step(mx, n_frames: int):
    """One env step of MJX model `mx`: the action as controls, n_frames physics steps."""
    from mujoco import mjx

    def env_step(data, action):
        data = data.replace(ctrl=action)
        return jax.lax.fori_loop(0, n_frames, lambda _, d: mjx.step(mx, d), data)

    return env_step


def impl_rollout(model, impl: str, n_frames: int, batch: int, steps: int):
    """(rollout, start, keys): `steps` env steps (n_frames physics steps each) of `batch` envs
    under one vmap, random actions as controls, from the model's initial state jittered."""
    mx = impl_model(model, impl)
    first = impl_data(model, impl, batch)
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    start = jax.jit(jax.vmap(lambda k: first.replace(qpos=first.qpos + 0.01 * jax.random.normal(k, first.qpos.shape))))
    env_step = impl_env_step(mx, n_frames)

    @jax.jit
    def rollout(data, key):
        def one(data, k):
            return jax.vmap(env_step)(data, jax.random.uniform(k, (batch, model.nu), minval=-1, maxval=1)), None
        return jax.lax.scan(one, data, jax.random.split(key, steps))[0]

    return rollout, start, keys


def batch_deviation(model, impl: str, n_frames: int, batch: int, steps: int = 100) -> float:
    """The largest |qpos| difference between any of `batch` vmapped worlds and a lone world after
    `steps` env steps, every world from the model's initial state under the same actions. Only
    float rounding separates them, unless the batch shares something it outgrows (a contact buffer)."""
    mx = impl_model(model, impl)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (steps, model.nu), minval=-1, maxval=1)

    env_step = impl_env_step(mx, n_frames)

    def final_qpos(worlds: int):
        first = impl_data(model, impl, worlds)

        @jax.jit
        def rollout(actions):
            data = jax.vmap(lambda _: first)(jnp.arange(worlds))
            step = lambda d, a: (jax.vmap(env_step, in_axes=(0, None))(d, a), None)  # noqa: E731
            return jax.lax.scan(step, data, actions)[0].qpos

        return np.asarray(rollout(actions))

    return float(np.abs(final_qpos(batch) - final_qpos(1)).max())


def impl_agreement(model, impl: str, n_frames: int, steps: int = 300, seed: int = 0) -> dict:
    """How far one env step of `impl` lands from C MuJoCo's, re-synced to C's state before every
    step, over `steps` steps of random actions: the worst |x - x_C| / (1 + |x_C|) of qpos and qvel."""
    import mujoco
    from mujoco import mjx

    env_step = jax.jit(impl_env_step(impl_model(model, impl), n_frames))
    rng = np.random.default_rng(seed)
    c = mujoco.MjData(model)
    c.qpos[:] = model.qpos0 + 0.01 * rng.standard_normal(model.nq)
    mujoco.mj_forward(model, c)
    worst = {"qpos": 0.0, "qvel": 0.0}
    for _ in range(steps):
        action = rng.uniform(-1, 1, model.nu)
        ours = env_step(mjx.put_data(model, c, impl=impl), jnp.asarray(action, jnp.float32))
        c.ctrl[:] = action
        for _ in range(n_frames):
            mujoco.mj_step(model, c)
        for name in worst:
            theirs = getattr(c, name)
            error = np.abs(np.asarray(getattr(ours, name), np.float64) - theirs) / (1 + np.abs(theirs))
            worst[name] = max(worst[name], float(error.max()))
    return {f"worst_{name}_error": value for name, value in worst.items()}


def impls(env_name: str, batches, steps: int = 50, big_batch_steps: int = 10, agreement_steps: int = 300):
    """Raw env steps/s of the task's physics under each of IMPLS at each batch, each one's
    agreement with C MuJoCo, and at each batch how far its worlds part from a lone world's
    (batch_deviation); the jax implementation's figure first (the baseline). Yields each row as
    it is measured, so that a run stopped at a time limit keeps the rows before (MuJoCo Warp
    compiles its kernels on a model's first step: a minute or more per task)."""
    model, n_frames = env_model(env_name)
    for impl in IMPLS:
        agreement = impl_agreement(model, impl, n_frames, agreement_steps)
        for batch in batches:
            rollout, start, keys = impl_rollout(model, impl, n_frames, batch, steps if batch <= 128 else big_batch_steps)
            state = start(keys)
            first_call_s, seconds = time_steady(rollout, state)
            n = steps if batch <= 128 else big_batch_steps
            yield {"part": f"{env_name} physics b{batch} impl {impl}", "env": env_name, "impl": impl,
                   "batch": batch, "env_steps_per_s": batch * n / seconds, "first_call_s": first_call_s,
                   "batch_deviation": batch_deviation(model, impl, n_frames, batch), **agreement}


def brax_sac(env_name: str, epoch_env_steps: int, settings: dict, label: str) -> dict:
    """Brax's own SAC trainer for 2 * epoch_env_steps env steps (3 evals: 2 epochs); steady env
    steps/s of its last epoch. Brax takes its prefill (min_replay_size) out of num_timesteps, so
    each of its epochs is (2 * epoch_env_steps - min_replay_size) / 2 env steps."""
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


def jtroac_args(env_name: str, algos: str, seeds: int, num_envs: int, utd: float, batch: int, epoch_steps: int,
                warmup: int, physics: str = "brax", epochs: int = 3, **hp):
    """jtroac's parsed options for these settings: (config, agents). `algos`: comma-separated,
    as the parts' labels name them; the trainer takes them space-separated."""
    argv = ["--algo", *algos.split(","), "--seeds", str(seeds), "--env", env_name, "--num-envs", str(num_envs),
            "--utd", str(utd), "--batch-size", str(batch), "--epoch-steps", str(epoch_steps), "--steps", str(epochs * epoch_steps),
            "--warmup", str(warmup), "--physics", physics, "--checkpoint-every", "0"]
    for name, value in hp.items():
        flag = "--" + name.replace("_", "-")
        if value is not False:  # a False switch is the default: no flag
            argv += [flag] if value is True else [flag, str(value)]
    args = jtroac.cli.parse(argv)
    agents = jtroac.cli.agents(args)
    return jtroac.cli.config(args, agents), agents


def jtroac_run(env_name: str, algos: str, seeds: int, label: str, compiler_options: dict | None = None,
               **settings) -> dict:
    """jtroac's trainer; env steps/s (all agents) over the epochs after the first, training only
    (evaluation is timed apart, as Brax's training/sps leaves it out). compiler_options: XLA's,
    for jtroac's programs only (jtroac.compile_epoch)."""
    config, agents = jtroac_args(env_name, algos, seeds, **settings)
    rows = jtroac.train_agents(config, agents, log=lambda line: print("  ", line, flush=True),
                               compiler_options=compiler_options)
    steady = [r for r in rows if r["epoch"] > 0 and r["agent"] == rows[0]["agent"]]
    seconds = np.mean([r["train_seconds"] for r in steady])
    updates = np.mean([r["gradient_steps"] for r in steady])
    if config.physics_impl != "jax":
        label += f", {config.physics_impl} physics"
    return {"part": f"jtroac {algos} x{seeds} {label}", "env_steps_per_s": len(agents) * config.epoch_steps / seconds,
            "gradient_steps_per_s": len(agents) * updates / seconds, "compile_s": rows[0]["compile_seconds"],
            "eval_s": float(np.mean([r["eval_seconds"] for r in steady])),
            "eval_return": float(np.mean([r["eval_return"] for r in rows if r["epoch"] == rows[-1]["epoch"]]))}


# XLA's command buffers (CUDA graphs): the list recent XLA enables by default (its
# debug_options_flags.cc), and the same with while loops and conditionals inside the graphs too.
# Both arms name their list, so the comparison holds whatever a given XLA's default is. On the GPU
# a while loop outside a graph copies its predicate to the host and waits for it on every trip
# (XLA's WhileThunk; MJX's solver loops make hundreds of trips per env step); inside one it need
# not. jax's compile(compiler_options=...) takes the list spelled out, not XLA_FLAGS' "+WHILE" form.
# The third arm is the price of bit-exact GPU runs: two runs of one config agreed bit for bit
# under deterministic ops and not without (an H200, 2026-12-19: docs/benchmarks.md).
COMMAND_BUFFERS = "FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,DYNAMIC_SLICE_FUSION"
XLA_VARIANTS = {
    "graphs of kernels and library calls": {"xla_gpu_enable_command_buffer": COMMAND_BUFFERS},
    "the same and loops": {"xla_gpu_enable_command_buffer": COMMAND_BUFFERS + ",WHILE,CONDITIONAL"},
    "the first and deterministic ops": {"xla_gpu_enable_command_buffer": COMMAND_BUFFERS,
                                        "xla_gpu_deterministic_ops": True},
}


def profile_run(env_name: str, algos: str, seeds: int, label: str, trace_dir: str, top: int = 12, **settings) -> dict:
    """One steady training epoch (the second: the first holds the warm-up) under jax.profiler,
    summarised from the trace: GPU kernels per vector step, the time the device is busy, and the
    kernels that take the most time. Without device events in the trace (no CUPTI, or a CPU),
    only the epoch's wall time is reported."""
    from jax.profiler import ProfileData

    config, agents = jtroac_args(env_name, algos, seeds, **{**settings, "epochs": 2})
    if config.warmup > config.epoch_steps:
        raise ValueError(f"profile: warm-up ({config.warmup}) must end within the first epoch ({config.epoch_steps})")
    # Each phase says when it starts, so that a profile that hangs (one did, with no output and
    # the GPU idle) shows where.
    say = lambda *what: print(f"  profile {label}:", *what, flush=True)
    say("compiling, then the warm-up epoch")
    start = time.perf_counter()
    # no evaluation: a compile less of the MJX rollout
    prepared = jtroac.compile_epoch(config, agents, evaluation=False)
    states = jax.block_until_ready(prepared.train_steps(prepared.states, prepared.hparams, jnp.int32(0)))
    say(f"warm-up done after {time.perf_counter() - start:.1f} s; starting the trace")
    # Device events are all the summary reads: no Python tracing and critical host events only
    # (defaults 1 and 2: less to record and write), and a tracer that cannot start is an error
    # rather than an empty trace.
    options = jax.profiler.ProfileOptions()
    options.python_tracer_level, options.host_tracer_level, options.raise_error_on_start_failure = 0, 1, True
    with jax.profiler.trace(trace_dir, profiler_options=options):  # timed inside: starting and writing take seconds
        say("tracing one epoch")
        start = time.perf_counter()
        states = jax.block_until_ready(prepared.train_steps(states, prepared.hparams, jnp.int32(config.steps_per_epoch)))
        wall_s = time.perf_counter() - start
        say(f"epoch done in {wall_s:.2f} s; writing the trace")
    say("trace written")
    # a vector step: num_envs env steps of every agent and their gradient steps, one scan iteration
    vector_steps = config.steps_per_epoch
    result = {"part": f"profile jtroac {algos} x{seeds} {label}", "wall_s": wall_s, "vector_steps": vector_steps,
              "env_steps_per_agent": config.epoch_steps, "xla_flags": os.environ.get("XLA_FLAGS", "")}
    paths = [os.path.join(d, f) for d, _, files in os.walk(trace_dir) for f in files if f.endswith(".xplane.pb")]
    if paths:
        phases = op_phases(prepared.train_steps.as_text())
        result.update(kernel_summary(ProfileData.from_file(sorted(paths)[-1]), wall_s, vector_steps, top, phases))
    return result


def op_phases(hlo_text: str) -> dict[str, str]:
    """The phase of a vector step (jtroac.program.PHASES, its named scopes) each instruction of a
    compiled program comes from, read from its metadata's op_name (for example
    `jit(train_steps)/while/body/closed_call/vmap(physics)/vmap()/add`: the outermost phase named;
    "other" for the scan's own bookkeeping and random keys). An instruction without metadata (XLA
    leaves some out) takes the phase most of its fused computation's instructions have, if it is
    a fusion, else its operands' (instructions inside fused computations launch nothing)."""
    phase = re.compile(r"(?:^|[/(])(" + "|".join(jtroac.program.PHASES) + r")(?=[/)]|$)")
    instruction = re.compile(r"^\s*(?:ROOT )?%?([\w.-]+) = ")
    phases, computations, calls, operands, computation = {}, {}, {}, {}, None
    for line in hlo_text.splitlines():
        header = re.match(r"^(?:ENTRY )?%?([\w.-]+) .*\{$", line)
        if header:
            computation = computations.setdefault(header.group(1), [])
            continue
        found = instruction.match(line)
        if not found:
            continue
        name = found.group(1)
        op_name = re.search(r'op_name="([^"]*)"', line)
        if op_name:
            scope = phase.search(op_name.group(1))
            phases[name] = scope.group(1) if scope else "other"
            if computation is not None:
                computation.append(phases[name])
            continue
        if " fusion(" in line and (called := re.search(r"calls=%?([\w.-]+)", line)):
            calls[name] = called.group(1)
        operands[name] = re.findall(r"%([\w.-]+)", line[found.end():].split("), ")[0])
    for name, called in calls.items():
        inside = computations.get(called, [])
        if inside:
            phases[name] = majority(inside)
    # the rest (a matmul fusion of XLA's CPU backend, say): the phase of most of its operands
    # that have a named one (else "other"); an instruction's operands come before it in the text
    for name, names in operands.items():
        known = [phases[o] for o in names if o in phases]
        if name not in phases and known:
            phases[name] = majority([p for p in known if p != "other"] or known)
    return phases


def majority(values: list[str]) -> str:
    return max(sorted(set(values)), key=values.count)  # sorted: a tie goes the same way every time


def kernel_summary(profile, wall_s: float, vector_steps: int, top: int = 12, phases: dict | None = None) -> dict:
    """From a jax.profiler trace (ProfileData): GPU kernels (with copies: the streams' events) per
    vector step, their mean length, the fraction of the wall time the device was busy (kernels on
    several streams may overlap, so this is an upper bound) and the `top` kernels by time. With
    `phases` (op_phases of the traced program), the kernel time of each phase per vector step,
    through each kernel's hlo_op (the HLO instruction that launched it), else its name;
    "unattributed" where neither names an instruction of the program. Empty without GPU kernel
    events."""
    # (name, phase): launches, ns. One library kernel (a cuBLAS gemm) serves several phases.
    kernels = {}
    # a kernel event without an hlo_op stat: XLA names a fusion's kernel after its instruction
    by_kernel_name = {re.sub(r"\W", "_", name): phase for name, phase in (phases or {}).items()}
    for plane in profile.planes:
        if not plane.name.startswith("/device:GPU"):
            continue
        for line in plane.lines:
            if not line.name.startswith("Stream"):  # the streams hold the kernels; other lines summarise them
                continue
            for event in line.events:
                phase = None
                if phases is not None:
                    hlo_op = dict(event.stats).get("hlo_op")
                    phase = phases[hlo_op] if hlo_op in phases else by_kernel_name.get(event.name, "unattributed")
                count, ns = kernels.get((event.name, phase), (0, 0.0))
                kernels[event.name, phase] = (count + 1, ns + event.duration_ns)
    if not kernels:
        return {}
    launches = sum(c for c, _ in kernels.values())
    busy_s = sum(ns for _, ns in kernels.values()) / 1e9
    summary = {"kernels_per_vector_step": launches / vector_steps, "device_busy_fraction": busy_s / wall_s,
               "mean_kernel_us": busy_s / launches * 1e6,
               "top_kernels": [{"name": name[:80], "count": c, "share": ns / 1e9 / busy_s, "phase": phase}
                               for (name, phase), (c, ns) in sorted(kernels.items(), key=lambda kv: -kv[1][1])[:top]]}
    if phases is not None:
        per_phase = {}
        for (_, phase), (count, ns) in kernels.items():
            launched, total = per_phase.get(phase, (0, 0.0))
            per_phase[phase] = (launched + count, total + ns)
        summary["phases"] = [{"phase": phase, "ms_per_vector_step": ns / 1e6 / vector_steps,
                              "kernels_per_vector_step": c / vector_steps, "share": ns / 1e9 / busy_s}
                             for phase, (c, ns) in sorted(per_phase.items(), key=lambda kv: -kv[1][1])]
    return summary


def explore_all_candidates(q_ub, mu, std, *, delta, alpha, max_backtracks, line_search, k_max: int):
    """The same (mean, j) as jtroac.exploration.explore, from all k_max + 1 candidates in one
    batched critic call instead of a while_loop: the alternative that part search measures.
    k_max (static) must be at least max_backtracks (traced), as Config.k_max is."""
    q_mu, grad = jax.value_and_grad(q_ub)(mu)
    shift = jtroac.exploration.optimistic_shift(grad, std, delta)
    j = jnp.arange(k_max + 1)
    candidates = mu + (alpha ** j.astype(mu.dtype))[:, None] * shift
    moved = jnp.any(candidates != mu, axis=-1)  # as explore: a candidate equal to mu is refused
    accepted = (jax.vmap(q_ub)(candidates) > q_mu) & moved & (j <= max_backtracks)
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
    explore, confidence_bound = jtroac.exploration.explore, jtroac.networks.confidence_bound

    env = jtroac.envs.make_env(env_name)
    nets = jtroac.learner.make_networks((256, 256), env.action_size)
    hp = jtroac.HParams.create("troac", max_backtracks=k).as_arrays()
    learner = jtroac.learner.init(jax.random.PRNGKey(0), nets, hp, env.observation_size, env.action_size)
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

        def ms_per_call(use_loop: bool) -> float:
            @jax.jit
            def many(total, key):
                def body(total, k):
                    mean, j = search(use_loop, jax.random.normal(k, (states, env.observation_size)))
                    return total + mean.sum() + j.mean(), None
                return jax.lax.scan(body, total, jax.random.split(key, calls))[0]
            return time_steady(many, jnp.float32(0))[1] / calls * 1e3

        obs = jax.random.normal(jax.random.PRNGKey(3), (states, env.observation_size))
        (loop_mean, loop_j), (all_mean, all_j) = (jax.jit(search, static_argnums=0)(u, obs) for u in (True, False))
        results.append({"part": f"troac search, {states} states, K={k}, {case}", "while_loop_ms": ms_per_call(True),
                        "all_candidates_ms": ms_per_call(False), "mean_j": float(loop_j.mean()),
                        "same_j_fraction": float((loop_j == all_j).mean()),
                        "max_mean_difference": float(jnp.abs(loop_mean - all_mean).max())})
    return results


# The learner's two gradient steps, the same maths: its losses in separate passes, and fused
# into one actor forward, one batched critic forward and one backward pass.
UPDATES = {"separate": "update", "fused": "update_fused"}


def learner_cost(env_name: str, agents: int, batch: int = 256, updates: int = 1000, step: str = "separate") -> dict:
    """jtroac's gradient step alone (sample from a full 1M buffer, update, Polyak), `agents`
    vmapped, in a jitted lax.scan: what the gradient steps cost without any acting. `step`: a
    name of UPDATES."""
    replay, learner_lib = jtroac.buffer, jtroac.learner
    update = getattr(learner_lib, UPDATES[step])

    env = jtroac.envs.AutoReset(jtroac.envs.make_env(env_name), 1000)
    obs_size, act_size = env.observation_size, env.action_size
    nets = learner_lib.make_networks((256, 256), act_size)
    troac = jtroac.HParams.create("troac").as_arrays()
    hp = jax.tree_util.tree_map(lambda x: jnp.stack([x] * agents), troac)

    def init(key):
        k_learner, k_data = jax.random.split(key)
        o, a = jax.random.normal(k_data, (2, 1_000_000, obs_size)), jnp.tanh(jax.random.normal(k_data, (1_000_000, act_size)))
        data = learner_lib.Batch(o[0], a, o[0, :, 0], o[1], o[1, :, 0] > 2.0)
        buffer = replay.add(replay.init(jax.tree_util.tree_map(lambda x: x[0], data), 1_000_000), data)
        return learner_lib.init(k_learner, nets, troac, obs_size, act_size), buffer

    learners, buffers = jax.jit(jax.vmap(init))(jax.random.split(jax.random.PRNGKey(0), agents))

    # The buffers travel as arguments: closed over, they would be compiled into the program as
    # constants (3 GB at 30 agents), and the first call would time that too.
    @jax.jit
    def many(carry, key):
        learners, buffers = carry

        def one_agent(learner, buffer, hp, key):
            def step(learner, k):
                k_sample, k_update = jax.random.split(k)
                return update(nets, learner, replay.sample(buffer, k_sample, batch), k_update, hp)[0], None
            return jax.lax.scan(step, learner, jax.random.split(key, updates))[0]
        return jax.vmap(one_agent)(learners, buffers, hp, jax.random.split(key, agents)), buffers

    first_call_s, seconds = time_steady(many, (learners, buffers))
    ms = seconds / updates * 1e3
    return {"part": f"learner alone, {step} step, {agents} agent(s), batch {batch}", "ms_per_update": ms,
            "gradient_steps_per_s": agents * 1e3 / ms, "first_call_s": first_call_s}


def markdown(results: list[dict]) -> str:
    rows = [r for r in results if "env_steps_per_s" in r]
    lines = [] if not rows else ["| part | env steps/s | grad steps/s | ratio | compile (s) | first call or Brax's first epoch (s) "
             "| eval per epoch (s) | eval return |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        first = r.get("first_call_s", r.get("first_epoch_with_compile_and_prefill_s"))
        cells = [r["part"], f"{r['env_steps_per_s']:.0f}", fmt(r.get("gradient_steps_per_s"), ".0f"),
                 "; ".join(f"{x:.2f}x {name}" for name, x in r.get("ratios", {}).items()), fmt(r.get("compile_s"), ".1f"),
                 fmt(first, ".1f"), fmt(r.get("eval_s"), ".1f"), fmt(r.get("eval_return"), ".1f")]
        lines.append("| " + " | ".join(cells) + " |")
    learners = [r for r in results if "ms_per_update" in r]
    if learners:
        lines += ["", "| learner | ms per (vmapped) update | grad steps/s | ratio | first call (s) |", "|---|---|---|---|---|"]
        for r in learners:
            ratios = "; ".join(f"{x:.2f}x {name}" for name, x in r.get("ratios", {}).items())
            lines.append(f"| {r['part']} | {r['ms_per_update']:.3f} | {r['gradient_steps_per_s']:.0f} | {ratios} | "
                         f"{r['first_call_s']:.1f} |")
    searches = [r for r in results if "while_loop_ms" in r]
    if searches:
        lines += ["", "| search | while_loop (ms) | all candidates (ms) | mean j | same j | max mean difference |",
                  "|---|---|---|---|---|---|"]
        for r in searches:
            lines.append(f"| {r['part']} | {r['while_loop_ms']:.3f} | {r['all_candidates_ms']:.3f} | "
                         f"{r['mean_j']:.2f} | {r['same_j_fraction']:.3f} | {r['max_mean_difference']:.1e} |")
    for r in (r for r in results if "wall_s" in r):
        flags = f" (XLA_FLAGS={r['xla_flags']})" if r.get("xla_flags") else ""
        lines += ["", f"{r['part']}: one epoch of {r['vector_steps']} vector steps ({r['env_steps_per_agent']} env "
                  f"steps per agent) in {r['wall_s']:.2f} s{flags}"]
        if "top_kernels" in r:
            lines[-1] += (f"; {r['kernels_per_vector_step']:.0f} GPU kernels per vector step, {r['mean_kernel_us']:.1f} us "
                          f"each on average, device busy {100 * r['device_busy_fraction']:.0f} % of the wall time")
            phased = "phases" in r
            if phased:
                lines += ["", "| phase of a vector step | kernel ms per vector step | kernels per vector step "
                          "| share of kernel time |", "|---|---|---|---|"]
                lines += [f"| {p['phase']} | {p['ms_per_vector_step']:.3f} | {p['kernels_per_vector_step']:.0f} | "
                          f"{100 * p['share']:.1f} % |" for p in r["phases"]]
            lines += ["", "| kernel |" + (" phase |" if phased else "") + " launches | share of kernel time |",
                      "|---|---|---|" + ("---|" if phased else "")]
            lines += [f"| `{k['name']}` |" + (f" {k['phase']} |" if phased else "") + f" {k['count']} | "
                      f"{100 * k['share']:.1f} % |" for k in r["top_kernels"]]
        else:
            lines[-1] += " (the trace holds no GPU kernel events)"
    return "\n".join(lines).lstrip("\n")


def fmt(value, spec: str) -> str:
    return "" if value is None else format(value, spec)


PARTS = ("paper", "sweep", "brax", "fast", "xla", "learner", "search", "ceiling", "twins", "impls", "profile")
PROFILE_REGIMES = ("paper", "brax")
XLA_REGIMES = ("paper", "sweep", "brax")  # part xla: 1 agent at 1 env, 15 agents at 1 env, Brax's settings
MJX_PARTS = ("paper", "brax", "fast")  # Brax's SAC trainer, or physics fast: no pendulum


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default=",".join(p for p in PARTS if p != "impls"),  # impls needs warp-lang
                        help=f"comma-separated, of {', '.join(PARTS)} (default: all but impls)")
    parser.add_argument("--env", default="hopper", choices=jtroac.ENVS)
    parser.add_argument("--epoch-steps", type=int, default=12800,
                        help="env steps per agent per timed epoch at Brax's settings (128 envs)")
    parser.add_argument("--paper-epoch-steps", type=int, default=1000,
                        help="env steps per agent per timed epoch in the paper's regime (1 env)")
    parser.add_argument("--algos", default="sac,oac,troac",
                        help="jtroac algorithms to time one by one (the sweep is always sac,oac,troac x 5)")
    parser.add_argument("--sweep-envs", type=int, default=128, help="envs per agent of the reproduction's sweep")
    parser.add_argument("--profile-regimes", default=",".join(PROFILE_REGIMES),
                        help=f"comma-separated, of {', '.join(PROFILE_REGIMES)}: the runs part profile traces, "
                             "in order (one per process keeps one hang from taking the other)")
    parser.add_argument("--xla-regimes", default=",".join(XLA_REGIMES),
                        help=f"comma-separated, of {', '.join(XLA_REGIMES)}: the runs part xla times under each "
                             "XLA setting (fewer for a shorter benchmark)")
    parser.add_argument("--twin-batches", default="1,128,3840",
                        help="batches of part twins (each Gymnasium task, or --env's alone, against its Brax twin)")
    parser.add_argument("--learner-agents", default="1,15,30",
                        help="part learner: vmapped agents (one, the 3 x 5 sweep, the reproduction's 3 x 10)")
    parser.add_argument("--learner-batches", default="256,512", help="part learner: batch sizes (the paper's, Brax's)")
    parser.add_argument("--impl-envs", default=",".join(IMPL_ENVS),
                        help="part impls: comma-separated tasks whose physics MJX's jax and warp implementations step")
    parser.add_argument("--physics-impl", default="jax", choices=jtroac.config.PHYSICS_IMPLS,
                        help="MJX's implementation of jtroac's runs (parts paper, sweep, brax, fast, xla, profile); "
                             "Brax's trainer runs on MJX's jax implementation")
    parser.add_argument("--out", default="bench-out")
    parser.add_argument("--check", action="store_true", help="only validate the options (0 when valid), run nothing")
    args = parser.parse_args(argv)

    def choices_of(option, value, choices):
        """A comma-separated option's entries, each one of `choices`, each once."""
        chosen = value.split(",")
        unknown = [repr(c) if not c else c for c in dict.fromkeys(chosen) if c not in choices]
        if unknown:
            parser.error(f"{option}: unknown {', '.join(unknown)}; choose from {', '.join(choices)}")
        twice = [c for i, c in enumerate(chosen) if c in chosen[:i]]
        if twice:
            parser.error(f"{option} lists {twice[0]} twice: give each once")
        return chosen

    parts = choices_of("--parts", args.parts, PARTS)
    needs_mjx = [p for p in parts if p in MJX_PARTS]
    if needs_mjx and args.env not in jtroac.config.MJX_ENVS:
        parser.error(f"--env {args.env}: parts {', '.join(needs_mjx)} run Brax's trainer or MJX's solver settings; "
                     f"choose --env from {', '.join(jtroac.config.MJX_ENVS)}")

    profile_regimes = choices_of("--profile-regimes", args.profile_regimes, PROFILE_REGIMES)
    xla_regimes = choices_of("--xla-regimes", args.xla_regimes, XLA_REGIMES)
    algos = choices_of("--algos", args.algos, jtroac.ALGOS)  # before the Brax run that comes first, not after it
    impl_envs = choices_of("--impl-envs", args.impl_envs, jtroac.config.BRAX_ENVS)
    for option, value in (("--learner-agents", args.learner_agents), ("--learner-batches", args.learner_batches),
                          ("--twin-batches", args.twin_batches)):
        if not re.fullmatch(r"[1-9]\d*(,[1-9]\d*)*", value):
            parser.error(f"{option}: comma-separated whole numbers >= 1, got {value!r}")
    if "impls" in parts:
        from mujoco.mjx import warp as mjx_warp

        if not mjx_warp.WARP_INSTALLED:
            parser.error(f"--parts impls: MJX's warp implementation needs warp-lang: {jtroac.warp_physics.INSTALL}")
    if args.physics_impl == "warp" and (error := jtroac.warp_physics.unavailable()):
        parser.error(error)
    if args.sweep_envs < 1:
        parser.error(f"--sweep-envs must be >= 1, got {args.sweep_envs}")
    try:
        jtroac.rundir.check_not_a_file(args.out)
    except jtroac.ConfigError as error:
        parser.error(str(error))
    brax_like = hopper_settings()  # jtroac's side of Brax's hopper settings, checked before anything runs
    brax_paper = dict(num_envs=1, batch_size=256, grad_updates_per_step=1, discounting=0.99, learning_rate=3e-4,
                      reward_scaling=1.0, min_replay_size=args.paper_epoch_steps // 2)
    paper = dict(jtroac_settings(brax_paper), epochs=2)
    if args.physics_impl != "jax":  # jtroac's runs on the implementation named; Brax's stay on MJX's jax code
        brax_like, paper = dict(brax_like, physics_impl=args.physics_impl), dict(paper, physics_impl=args.physics_impl)
    # the trainer's own checks of the runs the parts time, before any part runs
    runs = [("--paper-epoch-steps", args.paper_epoch_steps, paper, {"paper", "sweep", "xla", "profile"}),
            ("--epoch-steps", args.epoch_steps, brax_like, {"brax", "fast", "xla", "profile"})]
    for option, epoch_steps, settings, used_by in runs:
        if used_by & set(parts):
            try:
                jtroac_args(args.env, "sac", 1, **dict(settings, epoch_steps=epoch_steps))
            except jtroac.ConfigError as error:
                parser.error(f"{option} {epoch_steps}: {error}")
    if args.check:
        return 0
    os.makedirs(args.out, exist_ok=True)
    results, baselines = [], {}
    device = str(jax.devices()[0].device_kind)
    algos = sorted(algos, key=lambda a: a != "sac")  # SAC first: the others' baseline

    def rate(result):  # what a ratio compares: env steps/s, or for the learner alone gradient steps/s
        return result.get("env_steps_per_s", result.get("gradient_steps_per_s"))

    def record(result, *vs):
        """vs: names of baselines of this run; the result gets its ratio to each."""
        result["device"] = device
        result["ratios"] = {name: rate(result) / baselines[name] for name in vs if name in baselines}
        results.append(result)
        print(json.dumps(result), flush=True)
        # renamed into place: a benchmark killed mid-write (at a time limit, say) keeps the records before
        write = jtroac.rundir.write_atomically
        write(os.path.join(args.out, "bench.json"), lambda f: json.dump(results, f, indent=2))
        write(os.path.join(args.out, "bench.md"), lambda f: f.write(markdown(results) + "\n"))
        return result

    def baseline(name, result, *vs):
        baselines[name] = rate(record(result, *vs))

    def jtroac_algos(label, settings, own, *vs, **extra):
        """Each of --algos alone; SAC's figure (named `own`) is the others' baseline too."""
        for algo in algos:
            result = jtroac_run(args.env, algo, 1, label=label, **settings, **extra)
            if algo == "sac":
                baseline(own, result, *vs)
            else:
                record(result, *vs, own)

    if "paper" in parts:  # 1 env per agent, 1 gradient step per env step, batch 256
        baseline("brax-1", brax_sac(args.env, args.paper_epoch_steps, brax_paper, "paper regime (1 env, 1 update/step)"))
        jtroac_algos("paper regime", paper, "sac-1", "brax-1", epoch_steps=args.paper_epoch_steps)
    if "sweep" in parts:
        # 15 Brax runs one after another run at one run's env steps/s: the ratio is to that.
        record(jtroac_run(args.env, "sac,oac,troac", 5, epoch_steps=args.paper_epoch_steps,
                          label="sweep, paper regime", **paper), "brax-1", "sac-1")
    if "brax" in parts:
        baseline("brax-128", brax_sac(args.env, args.epoch_steps, BRAX_HOPPER,
                                      "hopper settings (128 envs, batch 512, 64 updates)"))
        jtroac_algos("brax hopper settings", brax_like, "sac-128", "brax-128", epoch_steps=args.epoch_steps)
    if "fast" in parts:
        baseline("ceiling-128", ceiling(args.env, 128, "brax"))
        record(ceiling(args.env, 128, "fast"), "ceiling-128")
        jtroac_algos("brax settings, physics fast", brax_like, "sac-128-fast", "sac-128", "brax-128",
                     epoch_steps=args.epoch_steps, physics="fast")
    if "xla" in parts:  # jtroac alone under each of XLA_VARIANTS, the first the others' baseline
        # Brax's run of the same regime, where parts paper or brax measured it in this process
        # (record skips it otherwise): a variant's figure against Brax, in one process.
        paper_epochs = dict(paper, epoch_steps=args.paper_epoch_steps)
        xla_runs = {"paper": ("sac", 1, "paper regime", paper_epochs, "brax-1"),
                    "sweep": ("sac,oac,troac", 5, "sweep, paper regime", paper_epochs, "brax-1"),
                    "brax": ("sac", 1, "brax hopper settings", dict(brax_like, epoch_steps=args.epoch_steps),
                             "brax-128")}
        for run_algos, seeds, label, settings, brax_run in (xla_runs[r] for r in xla_regimes):
            for i, (name, options) in enumerate(XLA_VARIANTS.items()):
                result = jtroac_run(args.env, run_algos, seeds, f"{label}, {name}", compiler_options=options, **settings)
                result["compiler_options"] = options
                if i == 0:
                    baseline(f"xla {label}", result, brax_run)
                else:
                    record(result, f"xla {label}", brax_run)
    if "learner" in parts:
        for agents in [int(a) for a in args.learner_agents.split(",")]:
            for batch in [int(b) for b in args.learner_batches.split(",")]:
                baseline(f"learner {agents} {batch}", learner_cost(args.env, agents, batch))
                record(learner_cost(args.env, agents, batch, step="fused"), f"learner {agents} {batch}")
    if "search" in parts:
        for states in (128, 15 * args.sweep_envs):
            for result in search_cost(args.env, states):
                record(result)
    if "twins" in parts:  # each Gymnasium task against its Brax twin; the twin's figure is the baseline
        for task in [args.env] if args.env in TWINS else list(TWINS):  # one task at a time: its records kept
            for result in twins(task, [int(b) for b in args.twin_batches.split(",")]):
                if result["env"] == result["twin"]:
                    baseline(result["part"], result)
                else:
                    record(result, f"{result['twin']} ceiling b{result['batch']} brax")
    if "impls" in parts:  # MJX's jax implementation is each batch's baseline, warp its rival
        for env_name in impl_envs:
            for result in impls(env_name, [int(b) for b in args.twin_batches.split(",")]):
                if result["impl"] == "jax":
                    baseline(result["part"], result)
                else:
                    record(result, result["part"].replace(" impl warp", " impl jax"))
    if "ceiling" in parts:
        for batch in (1, 15, 128, 15 * args.sweep_envs):  # batch 1 first: where jtroac trails Brax
            baseline(f"ceiling-{batch}", ceiling(args.env, batch, "brax"))
            for variant in VARIANTS[1:] if batch in (1, 15) else ():
                record(ceiling(args.env, batch, "brax", variant=variant), f"ceiling-{batch}")
    # where the time of a step goes: the paper's regime and Brax's settings. 300 steps of batch 1
    # make a trace of some 10^5 kernels: enough, and small. A full-size replay buffer, so that
    # sampling costs what it costs in a real run.
    for regime in profile_regimes if "profile" in parts else ():
        if regime == "paper":
            record(profile_run(args.env, "troac", 1, "paper regime", os.path.join(args.out, "trace-paper"),
                               epoch_steps=300, buffer_size=1_000_000, **dict(paper, warmup=256)))
        else:
            record(profile_run(args.env, "troac", 1, "brax hopper settings", os.path.join(args.out, "trace-brax"),
                               epoch_steps=args.epoch_steps, buffer_size=1_000_000, **brax_like))
    print(markdown(results))


if __name__ == "__main__":
    main()
