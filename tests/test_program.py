"""The training program: vmap over agents, one compilation, learning on pendulum."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env, State

from jtroac.sweep import Agent
from jtroac.config import Config
from jtroac.hparams import HParams
from jtroac.exploration import exploration_mean
from jtroac.networks import confidence_bound
from jtroac.loop import train_agents as train
from jtroac.program import make_train
from jtroac.sweep import stack as stack_agents

TINY = Config(
    env="pendulum",
    total_steps=400,
    hidden=(32, 32),
    batch_size=32,
    buffer_size=1000,
    warmup=100,
    episode_length=50,
    epoch_steps=200,
    eval_episodes=2,
    k_max=10,
)


def agents_of(*algo_seed):
    return [Agent(f"{a}-seed{s}", a, s, HParams.create(a)) for a, s in algo_seed]


def run_epochs(trainer, agents, epochs):
    keys, hparams = stack_agents(agents)
    states = jax.jit(jax.vmap(trainer.init))(keys, hparams)
    epoch = jax.jit(trainer.run_epoch)
    summaries = []
    for e in range(epochs):
        states, summary = epoch(states, hparams, jnp.int32(e * trainer.config.steps_per_epoch))
        summaries.append(summary)
    return states, summaries


@pytest.fixture(scope="module")
def trainer():
    return make_train(TINY)


def test_vmapped_seeds_give_the_same_agent_as_each_seed_alone(trainer):
    together, _ = run_epochs(trainer, agents_of(("troac", 0), ("troac", 1), ("troac", 2)), epochs=2)
    alone, _ = run_epochs(trainer, agents_of(("troac", 1)), epochs=2)
    pick = lambda tree, i: jax.tree_util.tree_map(lambda x: x[i], tree)
    chex.assert_trees_all_close(pick(together.learner, 1), pick(alone.learner, 0), rtol=1e-4, atol=1e-5)
    assert int(alone.acc.exploration_steps[0]) == 0  # reset after the epoch


def test_sac_oac_troac_are_three_agents_of_one_compiled_program(trainer):
    agents = agents_of(("sac", 0), ("oac", 0), ("troac", 0))
    keys, hparams = stack_agents(agents)
    states = jax.jit(jax.vmap(trainer.init))(keys, hparams)
    epoch = jax.jit(chex.assert_max_traces(trainer.run_epoch, n=1))
    for e in range(2):  # the second call must reuse the first compilation (no weak-type drift)
        states, summary = epoch(states, hparams, jnp.int32(e * TINY.steps_per_epoch))
    j_hist = np.asarray(summary["j_histogram"])
    assert j_hist.shape == (3, TINY.k_max + 2)
    # SAC and OAC never backtrack; every exploration step is counted once in the histogram
    assert j_hist[0, 0] == j_hist[1, 0] == TINY.epoch_steps
    np.testing.assert_array_equal(j_hist.sum(-1), np.asarray(summary["exploration_steps"]))
    np.testing.assert_array_equal(np.asarray(summary["not_improving"]), 0)
    # the three differ only by exploration, so their boundary fractions differ
    boundary = np.asarray(summary["boundary_fraction"])
    assert boundary[1] > boundary[0]


def test_warmup_takes_no_gradient_steps_and_counts_no_exploration(trainer):
    _, summaries = run_epochs(trainer, agents_of(("troac", 0)), epochs=1)
    summary = summaries[0]
    # vector steps t = 0..199 with warmup 100: learning from t = 99, exploring from t = 100
    assert int(summary["gradient_steps"][0]) == TINY.epoch_steps - TINY.warmup + 1
    assert int(summary["exploration_steps"][0]) == TINY.epoch_steps - TINY.warmup
    assert int(np.asarray(summary["action_histogram"])[0].sum()) == (TINY.epoch_steps - TINY.warmup)


def test_the_discontinuity_cost_counts_consecutive_exploration_steps_within_an_episode():
    # Warm-up ends mid-episode, so that a pair across its end (a warm-up action, then an
    # exploration action) would be counted if the rule let it.
    trainer = make_train(dataclasses.replace(TINY, warmup=110))
    keys, hparams = stack_agents(agents_of(("troac", 0)))
    states = jax.jit(jax.vmap(trainer.init))(keys, hparams)
    states = jax.jit(trainer.train_steps)(states, hparams, jnp.int32(0))
    # Vector steps t = 0..199, exploring from t = 110, episodes of 50 steps ending at t = 49, 99,
    # 149 and 199 (pendulum never terminates). Eq. 5 pairs a step with the one before it when
    # both explore within one episode: t = 111..199 but t = 150, the first of an episode.
    assert int(states.acc.exploration_steps[0]) == 90
    assert int(states.acc.discontinuity_count[0]) == 88


class Still(Env):
    """Three actions, so that a wrong search moves in another direction, not only by another j
    (one action leaves only the gradient's sign). The observation stays where reset drew it."""

    def reset(self, rng):
        obs = jax.random.normal(rng, (4,))
        return State(pipeline_state=obs, obs=obs, reward=jnp.float32(0.0), done=jnp.float32(0.0))

    def step(self, state, action):
        return state.replace(reward=-jnp.sum(action**2))

    observation_size, action_size, backend = 4, 3, "jax"


def test_exploration_samples_around_the_ucb_step_of_the_current_critics():
    """The trainer's search is Eq. 1 of the current critics (not the targets) at beta_UB (not
    beta_LB), through the tanh (its gradient in pre-tanh space), and the action is drawn around
    mu_E with pi_T's std. exploration.py is checked against hand-computed values elsewhere; this
    checks what train.py hands it."""
    trainer = make_train(Config(**{**TINY.__dict__, "num_envs": 8}), env=Still())
    hp = HParams.create("troac").as_arrays()
    state = trainer.init(jax.random.PRNGKey(3), hp)
    learner = state.learner.replace(  # targets unlike the critics, so reading them would show
        target_critic_params=jax.tree_util.tree_map(lambda p: -3.0 * p, state.learner.critic_params)
    )
    state = state.replace(learner=learner)
    stepped, _ = jax.jit(trainer.agent_step)(state, hp, jnp.int32(TINY.warmup))  # an exploring step

    nets = trainer.nets
    obs = state.env.inner.obs  # TINY does not normalise observations
    mu, std = nets.actor.apply(learner.actor_params, obs)
    _, k_noise, _ = jax.random.split(state.key, 3)  # agent_step's split

    def means(critic_params, beta, squash):
        def one(o, m, s):
            q_ub = lambda a: confidence_bound(nets.critic.apply(critic_params, o, squash(a)), beta)
            return exploration_mean(
                q_ub, m, s, delta=hp.delta, alpha=hp.alpha, max_backtracks=hp.max_backtracks, line_search=True
            )[0]

        return jax.vmap(one)(obs, mu, std)

    expected = means(learner.critic_params, hp.beta_ub, jnp.tanh)
    noise = std * jax.random.normal(k_noise, mu.shape)
    np.testing.assert_allclose(stepped.previous_action, jnp.tanh(expected + noise), rtol=1e-5, atol=1e-6)
    # each wrong wiring would have acted elsewhere, so the check above tells them apart
    for wrong in (
        mu,
        means(learner.target_critic_params, hp.beta_ub, jnp.tanh),
        means(learner.critic_params, hp.beta_lb, jnp.tanh),
        means(learner.critic_params, hp.beta_ub, lambda a: a),
    ):
        assert np.abs(np.asarray(wrong - expected)).max() > 1e-2
    # A warm-up step (t = 0) acts with pi_T itself, TROAC's too: no shift, the same noise.
    warm, _ = jax.jit(trainer.agent_step)(state, hp, jnp.int32(0))
    np.testing.assert_allclose(warm.previous_action, jnp.tanh(mu + noise), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    "warmup, learning_steps, exploring_steps",
    [
        # 50 vector steps of 4 envs; learning from t = 24 ((t + 1) * 4 >= 100), exploring from t = 25
        (100, 26, 25),
        # a warm-up that is not a multiple of 4 ends on a whole vector step: 102 becomes 104
        (102, 25, 24),
    ],
)
def test_updates_per_vector_step_follow_num_envs_times_utd(warmup, learning_steps, exploring_steps):
    config = Config(**{**TINY.__dict__, "num_envs": 4, "utd": 0.5, "epoch_steps": 200, "warmup": warmup})
    trainer = make_train(config)
    _, summaries = run_epochs(trainer, agents_of(("sac", 0)), epochs=1)
    assert int(summaries[0]["gradient_steps"][0]) == learning_steps * 2  # utd 0.5 x 4 envs
    assert int(summaries[0]["exploration_steps"][0]) == exploring_steps * 4


# Measured on the 2-core CPU (2026-12-14): after 14 000 steps the three agents' mean
# evaluation returns were about -150 to -190 (random actions score about -1200).
LEARNING_THRESHOLD = -400.0


@pytest.mark.slow
def test_sac_oac_and_troac_learn_pendulum():
    config = Config(
        env="pendulum",
        total_steps=14_000,
        hidden=(64, 64),
        batch_size=128,
        buffer_size=20_000,
        warmup=1_000,
        episode_length=200,
        epoch_steps=2_000,
        eval_episodes=10,
    )
    agents = agents_of(("sac", 0), ("oac", 0), ("troac", 0))
    # 14k steps of three agents: run time, not compile time, dominates here, so this program
    # gets XLA's CPU optimisations back, at their highest level (conftest.py lowers them for the
    # rest of the suite).
    optimised = {"xla_backend_optimization_level": 3, "xla_llvm_disable_expensive_passes": False}
    rows = train(config, agents, log=lambda line: None, compiler_options=optimised)
    final = {r["algo"]: r["eval_return"] for r in rows if r["epoch"] == config.total_steps // config.epoch_steps - 1}
    print("final evaluation returns:", final)
    for algo, value in final.items():
        assert value > LEARNING_THRESHOLD, f"{algo} reached only {value:.1f} on pendulum"


class Clock(Env):
    """Counts its steps (obs = [t]) and terminates at the third: a step count, not a policy's
    doing, says which transitions end an episode and why."""

    def reset(self, rng):
        obs = jnp.zeros((1,))
        return State(pipeline_state=obs, obs=obs, reward=jnp.float32(0.0), done=jnp.float32(0.0))

    def step(self, state, action):
        obs = state.obs + 1.0
        return state.replace(pipeline_state=obs, obs=obs, done=jnp.where(obs[0] >= 3.0, 1.0, 0.0))

    observation_size, action_size, backend = 1, 1, "jax"


@pytest.mark.parametrize("episode_length, terminal_steps", [(50, {3.0}), (2, set())])
def test_the_replay_buffer_marks_termination_as_terminal_and_a_time_limit_not(episode_length, terminal_steps):
    # Episodes end at the third step (termination) or, with a time limit of 2, at the second
    # (truncation, which the critic target bootstraps through).
    config = dataclasses.replace(TINY, episode_length=episode_length)
    trainer = make_train(config, env=Clock())
    keys, hparams = stack_agents(agents_of(("sac", 0)))
    states = jax.jit(jax.vmap(trainer.init))(keys, hparams)
    states = jax.jit(trainer.train_steps)(states, hparams, jnp.int32(0))
    filled = int(states.buffer.size[0])
    assert filled == config.epoch_steps
    stored = jax.tree_util.tree_map(lambda x: np.asarray(x[0, :filled]), states.buffer.data)
    steps = stored.next_obs[:, 0]  # the step count after each stored transition
    assert set(steps) == ({1.0, 2.0, 3.0} if terminal_steps else {1.0, 2.0})
    assert set(steps[stored.terminated.astype(bool)]) == terminal_steps
    assert stored.terminated[steps == 2.0].sum() == 0


class Beacon(Env):
    """The same observation at every step, a reward of -||a||^2, termination at the fourth step."""

    def reset(self, rng):
        return State(pipeline_state=jnp.float32(0.0), obs=jnp.ones((2,)), reward=jnp.float32(0.0),
                     done=jnp.float32(0.0))

    def step(self, state, action):
        t = state.pipeline_state + 1.0
        return state.replace(pipeline_state=t, reward=-jnp.sum(action**2), done=jnp.where(t >= 4.0, 1.0, 0.0))

    observation_size, action_size, backend = 2, 2, "jax"


def test_evaluation_acts_with_tanh_mu_and_counts_rewards_until_termination():
    config = dataclasses.replace(TINY, episode_length=10, eval_episodes=3)
    trainer = make_train(config, env=Beacon())
    state = trainer.init(jax.random.PRNGKey(0), HParams.create("troac").as_arrays())
    one = jax.tree_util.tree_map(lambda x: x[None], (state.learner.actor_params, state.obs_stats))
    returns = jax.jit(trainer.evaluate)(*one, jax.random.PRNGKey(1)[None])[0]
    mu, _ = trainer.nets.actor.apply(state.learner.actor_params, jnp.ones((2,)))
    # four steps of the deterministic action (no noise, no shift), none after the termination
    np.testing.assert_allclose(returns, [-4.0 * float(jnp.sum(jnp.tanh(mu) ** 2))] * 3, rtol=1e-5)


def test_observation_statistics_count_every_collected_observation_when_on():
    config = Config(**{**TINY.__dict__, "normalize_observations": True, "num_envs": 2})
    states, summaries = run_epochs(make_train(config), agents_of(("troac", 0)), epochs=1)
    assert float(states.obs_stats.count[0]) == config.epoch_steps
    assert np.isfinite(np.asarray(summaries[0]["eval_return"])).all()
    off, _ = run_epochs(make_train(TINY), agents_of(("troac", 0)), epochs=1)
    assert float(off.obs_stats.count[0]) == 0.0  # off: raw observations, nothing collected


def test_finished_episodes_are_reset_only_on_steps_where_one_ended():
    # The reset runs in a cond outside the vmaps: skipped when no episode ended, and where some
    # did it replaces exactly those envs. The callback counts how often the reset really runs.
    from jtroac.envs import AutoReset, Pendulum
    from jtroac.program import reset_finished

    calls = []

    class CountingPendulum(Pendulum):
        def reset(self, rng):
            jax.debug.callback(lambda: calls.append(1))
            return super().reset(rng)

    env = AutoReset(CountingPendulum(), 5)
    keys = jax.random.split(jax.random.PRNGKey(0), 6).reshape(2, 3, 2)
    states = jax.jit(jax.vmap(jax.vmap(env.reset)))(keys)
    stepped = jax.jit(jax.vmap(jax.vmap(lambda s: env.step_without_reset(s, jnp.ones(1))[0])))(states)
    reset = jax.jit(lambda s, d: reset_finished(env, s, d))
    calls.clear()

    none = jnp.zeros((2, 3), bool)
    jax.tree_util.tree_map(np.testing.assert_array_equal, jax.block_until_ready(reset(stepped, none)), stepped)
    assert not calls

    done = none.at[1, 2].set(True)
    after = jax.block_until_ready(reset(stepped, done))
    assert calls
    expected = jax.vmap(jax.vmap(env.reset_where))(stepped, done)
    jax.tree_util.tree_map(np.testing.assert_array_equal, after, expected)
    np.testing.assert_array_equal(after.steps, np.where(done, 0, 1))
    assert not np.array_equal(after.key[1, 2], stepped.key[1, 2]) and np.array_equal(after.key[0], stepped.key[0])


@pytest.mark.parametrize("precision", ["default", "highest"])
def test_the_matmul_precision_reaches_every_program_built_from_the_run(precision):
    program = make_train(dataclasses.replace(TINY, matmul_precision=precision))
    keys, hparams = stack_agents(agents_of(("troac", 0)))
    states = jax.eval_shape(jax.vmap(program.init), keys, hparams)
    steps = jax.jit(program.train_steps).lower(states, hparams, jnp.int32(0)).as_text()
    evaluation = jax.jit(program.evaluate).lower(states.learner.actor_params, states.obs_stats,
                                                 states.key).as_text()
    for text in (steps, evaluation):
        assert "dot_general" in text
        assert ("HIGHEST" in text) == (precision == "highest")  # the default leaves matmuls to the device


def test_ensembles_and_adaptive_deltas_are_agents_of_the_same_compiled_program():
    from jtroac.sweep import make_agents

    config = dataclasses.replace(TINY, critics=3)
    trainer = make_train(config)
    agents = make_agents(("sac", "oac", "troac"), targets=("shared", "independent"), delta_rule=("fixed", "adaptive"))
    assert [a.name for a in agents] == [
        "sac-shared-seed0", "sac-independent-seed0",
        "oac-shared-fixed-seed0", "oac-shared-adaptive-seed0", "oac-independent-fixed-seed0",
        "oac-independent-adaptive-seed0", "troac-shared-fixed-seed0", "troac-shared-adaptive-seed0",
        "troac-independent-fixed-seed0", "troac-independent-adaptive-seed0"]
    keys, hparams = stack_agents(agents)
    states = jax.jit(jax.vmap(trainer.init))(keys, hparams)
    assert states.learner.critic_params["params"]["VmapMLP_0"]["Dense_0"]["kernel"].shape[:2] == (10, 3)
    epoch = jax.jit(chex.assert_max_traces(trainer.run_epoch, n=1))
    for e in range(2):
        states, summary = epoch(states, hparams, jnp.int32(e * config.steps_per_epoch))
    delta = np.asarray(summary["delta"])
    adaptive = np.array(["adaptive" in a.name for a in agents])
    np.testing.assert_allclose(delta[~adaptive], [0.0, 0.0] + [23.5298] * 4, rtol=1e-6)  # fixed: as given
    assert np.all(delta[adaptive] != np.float32(23.5298)) and np.all((delta >= 0) & (delta <= 100))
    assert np.all(np.asarray(summary["rho_histogram"])[2:].sum(-1) > 0)  # OAC's and TROAC's ratios counted
    for name in ("exploration_spread", "critic_spread", "td_calibration"):
        assert np.all(np.isfinite(np.asarray(summary[name]))), name
    # shared and independent targets train differently from the same start
    critic = np.asarray(summary["critic_loss"])
    assert critic[0] != critic[1] and critic[2] != critic[4]
