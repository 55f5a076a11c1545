"""The Gymnasium tasks on MJX are Gymnasium's: checked step for step against its own environments
(C MuJoCo, float64), with random actions.

Tolerances. MJX computes in float32 (about 6e-8 relative per operation) and MuJoCo in float64;
one environment step is 4 or 5 physics substeps, each with a Newton solve of the contacts and
joint limits, which amplifies rounding where a contact or a limit engages. Over 200 re-synced
steps the largest error measured was 4.5e-6 (Hopper), 1.1e-4 (HalfCheetah), 1.8e-4 (Ant, in its
contact forces) and 4.7e-5 (Walker2d) relative to 1 + |value|; the bound, 1e-3, leaves five
times that, and a real difference of the task (a reward term, a clipped velocity, a missed
termination, a contact framed otherwise) is far larger. Free-running, the float32 and float64
trajectories part at contacts: Hopper's, Ant's and Walker2d's stayed within 2e-4 for 30 steps,
HalfCheetah's reached 7e-3 by step 9 and 0.2 by step 12 (seeds 0-2), so they are compared for 8
steps within 2e-2.
"""

import re

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from jtroac.config import ConfigError, GYMNASIUM_ENVS  # noqa: E402
from jtroac.envs import State, make_env  # noqa: E402

STEPS = 200
TOLERANCE = 1e-3  # relative to 1 + |value|: see above
FREE_STEPS, FREE_TOLERANCE = 8, 2e-2  # HalfCheetah's feet part the two after about 10 steps


def close(ours, theirs, tolerance):
    ours, theirs = np.asarray(ours, np.float64), np.asarray(theirs, np.float64)
    return np.all(np.abs(ours - theirs) <= tolerance * (1.0 + np.abs(theirs)))


@pytest.mark.slow
@pytest.mark.parametrize("name", GYMNASIUM_ENVS)
def test_the_task_steps_as_gymnasiums_own(name):
    """Re-synced every step for 200 steps, then free-running from one start: one compilation."""
    from mujoco import mjx

    ours, theirs = make_env(name), gymnasium.make(name)
    step, base = jax.jit(ours.step), theirs.unwrapped
    assert (ours.observation_size,) == theirs.observation_space.shape  # Ant's: 13 + 14 + 78 contact forces
    obs, _ = theirs.reset(seed=0)
    rng = np.random.default_rng(0)
    terminations = 0
    for t in range(STEPS):
        data = mjx.put_data(base.model, base.data)  # the whole MuJoCo state, re-synced every step
        state = State(pipeline_state=data, obs=ours.observe(data), reward=jnp.float32(0), done=jnp.float32(0))
        assert close(state.obs, obs, TOLERANCE), (name, t)
        action = rng.uniform(-1.0, 1.0, base.model.nu)
        obs, reward, terminated, truncated, _ = theirs.step(action)
        new = step(state, jnp.asarray(action, jnp.float32))
        assert close(new.obs, obs, TOLERANCE), (name, t, np.asarray(new.obs) - obs)
        assert close(new.reward, reward, TOLERANCE), (name, t, float(new.reward), reward)
        assert bool(new.done) == terminated, (name, t)
        terminations += terminated
        if terminated or truncated:
            obs, _ = theirs.reset(seed=t)
    if name != "HalfCheetah-v5":  # it never terminates; the others fall under random actions
        assert terminations > 0, "the random actions never ended an episode: termination went untested"

    obs, _ = theirs.reset(seed=1)
    state = ours.state_from(base.data.qpos, base.data.qvel)  # the same start, then each on its own
    assert close(state.obs, obs, TOLERANCE)
    rng = np.random.default_rng(1)
    for t in range(FREE_STEPS):
        action = rng.uniform(-1.0, 1.0, base.model.nu)
        obs, reward, terminated, _, _ = theirs.step(action)
        state = step(state, jnp.asarray(action, jnp.float32))
        assert close(state.obs, obs, FREE_TOLERANCE), (name, t, np.abs(np.asarray(state.obs) - obs).max())
        if terminated:
            break
    theirs.close()


def test_reset_draws_gymnasiums_noise_around_the_models_initial_state():
    env = make_env("Hopper-v5")
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 64))
    qpos0 = env.mj_model.qpos0
    offsets = np.asarray(states.pipeline_state.qpos) - qpos0
    assert np.abs(offsets).max() <= 5e-3 and np.abs(np.asarray(states.pipeline_state.qvel)).max() <= 5e-3
    assert env.observation_size == 11 and env.action_size == 3 and states.obs.shape == (64, 11)


def test_a_gymnasium_task_mjx_cannot_run_as_defined_is_refused_with_the_reason():
    from jtroac.config import Config

    with pytest.raises(ConfigError) as error:
        Config(env="Humanoid-v5")
    assert "MJX" in str(error.value) and "PGS" in str(error.value) and "\n" not in str(error.value)


@pytest.mark.slow
def test_a_trained_policy_is_rolled_out_in_gymnasiums_own_environment_too(tmp_path, capsys):
    from jtroac.evaluate import main as evaluate_main
    from jtroac.train import main as train_main

    out = tmp_path / "run"
    # On MuJoCo Warp, whose trainer compiles here in a fraction of the time MJX's jax code takes.
    assert train_main(["--algo", "sac", "--env", "Hopper-v5", "--steps", "40", "--epoch-steps", "40", "--warmup", "20",
                       "--hidden", "8", "8", "--batch-size", "8", "--episode-length", "30", "--eval-episodes", "2",
                       "--physics-impl", "warp", "--out", str(out)]) == 0
    capsys.readouterr()
    assert evaluate_main([str(out), "--gymnasium"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    mjx_return, gym_return = (float(x) for x in re.findall(r"(-?[\d.]+) \+- [\d.]+", line))
    assert line.startswith("sac-seed0: return ") and "(MJX); in Gymnasium " in line
    assert abs(mjx_return - gym_return) < 0.2 * (1 + abs(gym_return))  # one task, two simulators


def test_gymnasium_rollouts_are_refused_for_the_brax_tasks(tmp_path, capsys):
    from jtroac.evaluate import main as evaluate_main

    (tmp_path / "config.json").write_text('{"config": {"env": "hopper"}, "agents": [{"name": "sac-seed0"}]}')
    assert evaluate_main([str(tmp_path), "--gymnasium"]) == 2
    assert capsys.readouterr().err.strip() == (
        "error: --gymnasium rolls out in Gymnasium's own environment, which jtroac offers for Hopper-v5, "
        f"HalfCheetah-v5, Ant-v5, Walker2d-v5; {tmp_path} trained on hopper")
