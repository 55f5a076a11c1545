"""The DeepMind Control Suite tasks of MuJoCo Playground behind --env dmc:NAME (jtroac.dmc_envs):
the names offered against Playground's registry, their episode lengths, the adapter step for step
against Playground's own env, a short training run, the one-line refusals, and everything else
working without Playground (and Warp) installed."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest

from jtroac.config import (DMC_ENVS, DMC_EPISODE_LENGTH, DMC_NOT_OFFERED, DMC_TASKS, Config, ConfigError,
                           default_episode_length)
from jtroac.train import main

TASK = "CartpoleBalance"  # among the cheapest to compile, and its reward is not 0 from the start


def needs_playground():
    return pytest.importorskip("mujoco_playground")


def run_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=300)


# ---- the names, episode lengths and refusals: no MJX compiles ----------------------------------

def test_the_offered_and_refused_tasks_are_playgrounds_dmc_tasks():
    suite = needs_playground().dm_control_suite
    assert set(DMC_TASKS).isdisjoint(DMC_NOT_OFFERED)
    assert sorted(DMC_TASKS + tuple(DMC_NOT_OFFERED)) == sorted(suite.ALL_ENVS)
    assert DMC_ENVS == tuple(f"dmc:{task}" for task in DMC_TASKS)


@pytest.mark.parametrize("task", sorted(DMC_NOT_OFFERED))
def test_the_refused_tasks_fail_to_load_as_their_reason_says(task):
    """A later Playground that loads them should move them into DMC_TASKS."""
    suite = needs_playground().dm_control_suite
    with pytest.raises(AttributeError, match="find_body"):
        suite.load(task, config_overrides={"impl": "jax"})


def test_the_default_episode_length_is_the_tasks_own_and_an_explicit_one_wins():
    suite = needs_playground().dm_control_suite
    for task in DMC_TASKS:
        config = suite.get_default_config(task)
        assert config.episode_length == DMC_EPISODE_LENGTH == default_episode_length(f"dmc:{task}"), task
        assert config.action_repeat == 1, task  # jtroac steps each action once
    assert Config(env="dmc:CheetahRun").episode_length == suite.get_default_config("CheetahRun").episode_length
    assert Config(env="dmc:CheetahRun", episode_length=250).episode_length == 250
    assert Config(env="pendulum").episode_length == 200  # the others keep theirs


def test_unknown_and_refused_dmc_tasks_are_one_line_config_errors():
    names = ", ".join(DMC_ENVS)
    with pytest.raises(ConfigError) as error:
        Config(env="dmc:CartpoleJuggle")
    assert str(error.value) == (f"--env must be one of {names} for a DeepMind Control Suite task, "
                                "got 'dmc:CartpoleJuggle'")
    with pytest.raises(ConfigError) as error:
        Config(env="dmc:ReacherEasy")
    assert str(error.value) == (f"--env must be one of {names} for a DeepMind Control Suite task, got "
                                f"'dmc:ReacherEasy': {DMC_NOT_OFFERED['ReacherEasy']}")
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("options, message", [
    (["--env", "dmc:WalkerWalk", "--physics", "fast"],
     "--physics fast rewrites the MJX solver options of Brax's and Gymnasium's tasks, and dmc:WalkerWalk keeps "
     "its DeepMind Control Suite model's own: only --physics brax applies to it"),
    (["--env", "dmc:Walker"],
     f"--env must be one of {', '.join(DMC_ENVS)} for a DeepMind Control Suite task, got 'dmc:Walker'"),
])
def test_the_command_line_refuses_in_one_line(tmp_path, capsys, options, message):
    needs_playground()
    assert main([*options, "--out", str(tmp_path / "r")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {message}"
    assert not (tmp_path / "r").exists()


def test_without_playground_a_dmc_task_asks_for_the_extra_in_one_line(tmp_path):
    hint = 'error: --env dmc:CheetahRun needs MuJoCo Playground, which is not installed: pip install "jtroac[dmc]"'
    result = run_python(f"""
        import sys
        sys.modules["mujoco_playground"] = None  # as if not installed: importing it raises ImportError
        from jtroac.config import ConfigError
        from jtroac.train import main
        code = main(["--env", "dmc:CheetahRun", "--out", {str(tmp_path / "r")!r}])
        try:  # the adapter's own import, for a Config built before Playground went missing
            from jtroac.dmc_envs import PlaygroundTask
            PlaygroundTask("CheetahRun")
        except ConfigError as error:
            print(f"error: {{error}}")
        sys.exit(code)
    """)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip() == hint
    assert result.stdout.strip() == hint


def test_pendulum_trains_and_envs_import_without_playground_or_warp(tmp_path):
    out = tmp_path / "r"
    result = run_python(f"""
        import sys
        sys.modules["warp"] = None
        sys.modules["mujoco_playground"] = None
        import jtroac.envs
        from jtroac.train import main
        code = main(["--env", "pendulum", "--algo", "sac", "--steps", "100", "--warmup", "50", "--hidden", "8", "8",
                     "--batch-size", "8", "--episode-length", "25", "--eval-episodes", "1", "--out", {str(out)!r}])
        assert "mujoco_playground" not in [m for m in sys.modules if sys.modules[m] is not None]
        sys.exit(code)
    """)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Failed to import" not in result.stdout + result.stderr
    metrics = pd.read_csv(out / "metrics.csv")
    assert np.isfinite(metrics["eval_return"]).all() and (metrics["train_episodes"] == 100 // 25).all()


def test_a_dict_observation_is_flattened_in_key_order():
    import jax.numpy as jnp

    from jtroac.dmc_envs import flat_observation

    flat = flat_observation({"velocity": jnp.array([3.0, 4.0]), "position": jnp.array([[1.0], [2.0]])})
    assert flat.dtype == jnp.float32
    np.testing.assert_array_equal(flat, [1.0, 2.0, 3.0, 4.0])


# ---- MJX: the adapter against Playground's own env, and a training run ------------------------

@pytest.mark.slow
def test_the_adapter_steps_as_playgrounds_env_with_no_termination():
    needs_playground()
    import jax
    import jax.numpy as jnp

    from jtroac.envs import make_env

    ours = make_env(f"dmc:{TASK}")
    theirs = ours.playground_env
    assert theirs.mjx_model.impl.value == "jax"  # not Playground's default, Warp
    assert ours.action_size == theirs.action_size == 1 and ours.episode_length == DMC_EPISODE_LENGTH
    our_step, their_step = jax.jit(ours.step), jax.jit(theirs.step)
    key = jax.random.PRNGKey(3)
    mine, reference = jax.jit(ours.reset)(key), jax.jit(theirs.reset)(key)
    np.testing.assert_array_equal(mine.obs, reference.obs)
    actions = jax.random.uniform(jax.random.PRNGKey(4), (5, ours.action_size), minval=-1.0, maxval=1.0)
    rewards = []
    for action in actions:
        mine, reference = our_step(mine, action), their_step(reference, action)
        np.testing.assert_allclose(mine.obs, reference.obs, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(mine.reward, reference.reward, rtol=1e-6, atol=1e-6)
        assert mine.obs.shape == (ours.observation_size,) and mine.done == 0.0 == reference.done
        rewards.append(float(mine.reward))
    assert min(rewards) > 0 and len(set(rewards)) > 1  # the comparison compared something that moves
    # Playground's done flags a NaN physics state; a DMC task never terminates, so ours stays 0 and
    # the NaN shows in the observation, for the trainer's finiteness check to report.
    nan_data = mine.pipeline_state.data.replace(qpos=jnp.full_like(mine.pipeline_state.data.qpos, jnp.nan))
    broken = mine.replace(pipeline_state=mine.pipeline_state.replace(data=nan_data))
    assert their_step(broken.pipeline_state, actions[0]).done == 1.0
    stepped = our_step(broken, actions[0])
    assert stepped.done == 0.0 and not np.isfinite(stepped.obs).all()


@pytest.mark.slow
def test_a_dmc_task_trains_resumes_evaluates_and_every_episode_lasts_the_episode_length(tmp_path, capsys):
    needs_playground()
    from jtroac.evaluate import main as evaluate_main

    out = tmp_path / "run"
    steps, episode_length = 60, 12
    assert main(["--env", f"dmc:{TASK}", "--algo", "sac", "troac", "--steps", str(steps), "--warmup", "20",
                 "--hidden", "8", "8", "--batch-size", "8", "--episode-length", str(episode_length),
                 "--eval-episodes", "1", "--out", str(out)]) == 0
    capsys.readouterr()
    metrics = pd.read_csv(out / "metrics.csv")
    assert list(metrics["algo"]) == ["sac", "troac"]
    for column in ("eval_return", "train_return", "critic_loss", "actor_loss", "temperature", "entropy"):
        assert np.isfinite(metrics[column]).all(), column
    # no termination: one episode ends every episode_length steps, and none other
    assert (metrics["train_episodes"] == steps // episode_length).all()
    assert (metrics["train_return"] > 0).all()  # the balancing pole earns reward from the start
    assert json.loads((out / "config.json").read_text())["config"]["env"] == f"dmc:{TASK}"
    # resumed from its checkpoint (Playground's state among the environments'), episodes keep their length
    assert main(["--resume", str(out), "--steps", str(2 * steps)]) == 0
    metrics = pd.read_csv(out / "metrics.csv")
    assert list(metrics["epoch"]) == [0, 0, 1, 1] and (metrics["train_episodes"] == steps // episode_length).all()
    # the saved policies evaluate in the same task; --physics fast is refused there too
    assert evaluate_main([str(out), "--episodes", "2"]) == 0
    printed = capsys.readouterr().out
    assert "sac-seed0: return" in printed and "over 2 episodes" in printed and "nan" not in printed
    assert evaluate_main([str(out), "--physics", "fast"]) == 2
    assert "only --physics brax applies to it" in capsys.readouterr().err
