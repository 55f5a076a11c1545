"""--physics-impl warp: MuJoCo Warp's physics through training, evaluation and checkpoints.

Warp runs on the CPU too (warp-lang's CPU backend), slowly, so these tests step it here; where
warp-lang is missing or several devices would share its calls, a run is refused in one line."""

import dataclasses

import jax
import numpy as np
import pytest

from jtroac import warp_physics
from jtroac.config import Config, ConfigError
from jtroac.envs import AutoReset, make_env
from jtroac.sweep import make_agents

# Episodes of 4 steps over 12: every env is reset twice, in the trainer's vector steps and alone.
TINY = Config(env="hopper", total_steps=24, num_envs=3, warmup=6, epoch_steps=12, batch_size=8, buffer_size=64,
              hidden=(8,), eval_episodes=2, episode_length=4, physics_impl="warp")


@pytest.fixture
def without_warp_lang(monkeypatch):
    from mujoco.mjx import warp as mjx_warp

    monkeypatch.setattr(mjx_warp, "WARP_INSTALLED", False)


def test_a_warp_run_is_refused_in_one_line_where_warp_lang_is_missing(without_warp_lang, tmp_path, capsys):
    from jtroac.loop import train_agents
    from jtroac.train import main

    out = tmp_path / "run"
    assert main(["--algo", "troac", "--env", "hopper", "--physics-impl", "warp", "--out", str(out)]) == 2
    assert capsys.readouterr().err == ("error: --physics-impl warp needs warp-lang (MuJoCo Warp's kernels), which is "
                                       'not installed: pip install "jtroac[warp]"\n')
    with pytest.raises(ConfigError, match="needs warp-lang") as error:  # the Python API alike
        train_agents(TINY, make_agents("troac"), run_dir=str(out))
    assert "\n" not in str(error.value) and not out.exists()


def test_a_warp_run_over_several_devices_is_refused_in_one_line(monkeypatch):
    monkeypatch.setattr(warp_physics.jax, "device_count", lambda: 4)
    with pytest.raises(ConfigError) as error:
        make_env("hopper", impl="warp")
    assert str(error.value).startswith("--physics-impl warp runs on one device and jax sees 4")


def test_the_shared_contact_buffer_is_told_apart_by_its_path():
    from mujoco import mjx

    env = make_env("hopper")
    model = warp_physics.solver_model(env.sys.mj_model, env.sys.opt)
    data = warp_physics.data_template(model, worlds=5)
    shared = {jax.tree_util.keystr(path) for path, _ in jax.tree_util.tree_flatten_with_path(data)[0]
              if warp_physics.is_shared(path)}
    assert "._impl.contact__dist" in shared and "._impl.nacon" in shared and ".qpos" not in shared
    assert data._impl.contact__dist.shape[0] == 5 * int(mjx.make_data(model, impl="warp")._impl.naconmax)


def rollout(env_name: str, impl: str, agents: int = 2, envs: int = 3, steps: int = 10):
    """Observations [steps, agents, envs, obs] of random actions, episodes of 4 steps, reset inside
    the loop as the trainer resets: vmapped over agents and envs."""
    env = AutoReset(make_env(env_name, impl=impl, worlds=agents * envs), episode_length=4)
    keys = jax.random.split(jax.random.PRNGKey(0), agents * envs).reshape(agents, envs, -1)

    @jax.jit
    def run(keys):
        def one(state, key):
            actions = jax.random.uniform(key, (agents, envs, env.action_size), minval=-1, maxval=1)
            state, step = jax.vmap(jax.vmap(env.step))(state, actions)
            return state, (step.next_obs, step.done)

        return jax.lax.scan(one, jax.vmap(jax.vmap(env.reset))(keys), jax.random.split(jax.random.PRNGKey(1), steps))[1]

    return run(keys)


@pytest.mark.slow
@pytest.mark.parametrize("env_name", ["hopper", "Hopper-v5"])
def test_warp_steps_and_resets_a_task_as_mjxs_jax_implementation_does(env_name):
    (warp_obs, warp_done), (jax_obs, jax_done) = rollout(env_name, "warp"), rollout(env_name, "jax")
    assert np.asarray(warp_done).sum() == 2 * 2 * 3  # every env ended two episodes, at the time limit
    np.testing.assert_array_equal(warp_done, jax_done)
    np.testing.assert_allclose(warp_obs, jax_obs, rtol=1e-3, atol=1e-4)  # float32, two implementations


@pytest.mark.slow
def test_a_warp_run_trains_evaluates_and_resumes_to_the_run_never_stopped(tmp_path):
    from jtroac.evaluate import evaluate_run
    from jtroac.loop import train_agents

    agents = make_agents(("sac", "troac"))
    whole = train_agents(TINY, agents, run_dir=str(tmp_path / "whole"), log=lambda line: None)
    half = dataclasses.replace(TINY, total_steps=12)
    train_agents(half, agents, run_dir=str(tmp_path / "resumed"), checkpoint_every=1, log=lambda line: None)
    resumed = train_agents(TINY, agents, run_dir=str(tmp_path / "resumed"), resume=True, log=lambda line: None)
    for before, after in zip(whole[-2:], resumed):  # the checkpoint held the envs' warp data whole
        for key in ("eval_return", "critic_loss", "train_return", "boundary_fraction"):
            assert before[key] == after[key] or (np.isnan(before[key]) and np.isnan(after[key])), key
    assert all(np.isfinite(row["eval_return"]) for row in whole)
    returns = evaluate_run(str(tmp_path / "resumed")).returns  # the checkpoint's policies, on warp again
    for row in resumed:
        assert np.mean(returns[row["agent"]]) == pytest.approx(row["eval_return"], rel=0.05), row["agent"]


def test_warp_keeps_quiet_about_the_iteration_limits_a_task_sets_but_not_about_lost_contacts():
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    warned = make_env("hopper", impl="warp").sys.opt._impl.warn_overflow
    assert not warned & (OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)  # Brax's hopper: 4 on purpose
    assert warned & OverflowType.NARROWPHASE and warned & OverflowType.NEFC
