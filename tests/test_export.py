"""python -m jtroac.export: the ONNX model and the jax.export artefact compute the run's
deterministic policy, normalisation included, for the agent asked for; bad input is one line."""

import importlib.util
import os
import shutil
import subprocess
import sys

import jax
import numpy as np
import pytest

from jtroac.config import ConfigError
from jtroac.evaluate import deterministic_actor, load_policies
from jtroac.export import export_policy, main

TINY_RUN = ["--env", "pendulum", "--steps", "400", "--epoch-steps", "200", "--warmup", "100", "--hidden", "8", "8",
            "--batch-size", "8", "--episode-length", "20", "--eval-episodes", "2"]
OBS_SIZE, ACTION_SIZE = 3, 1  # pendulum's


def train(out, *options):
    from jtroac.train import main as train_main

    assert train_main(["--out", str(out), *TINY_RUN, *options]) == 0
    return str(out)


@pytest.fixture(scope="module")
def single_run(tmp_path_factory):
    return train(tmp_path_factory.mktemp("export") / "sac", "--algo", "sac")


@pytest.fixture(scope="module")
def normalized_pair(tmp_path_factory):
    """Two agents, observations normalised: selection and folding can both go wrong here."""
    return train(tmp_path_factory.mktemp("export") / "pair", "--algo", "sac", "troac", "--normalize-observations")


def observations(batch, seed=0):
    # Pendulum observes (cos, sin, angular velocity): spread wider than that, so that the
    # normalisation's shift and scale and the hidden units' kinks all matter.
    return (np.random.default_rng(seed).normal(size=(batch, OBS_SIZE)) * 3).astype(np.float32)


def agent_of(run_dir, name):
    """The saved actor of agent `name`, its statistics, and its names' order, from the checkpoint."""
    policies = load_policies(run_dir)
    index = [a.name for a in policies.agents].index(name)
    params, stats = jax.tree_util.tree_map(lambda x: np.asarray(x[index]),
                                           (policies.policy["actor"], policies.policy["obs_stats"]))
    return policies, params, stats


def jax_actor(run_dir, name, obs):
    """jtroac's own deterministic actor on the loaded parameters, at full float32 precision."""
    policies, params, stats = agent_of(run_dir, name)
    with jax.default_matmul_precision("highest"):
        return np.asarray(deterministic_actor(policies.program, policies.config)(params, stats, obs))


def numpy_actor(params, obs):
    """tanh(mu) by hand in float64: the actor's MLP (ReLU hidden layers), mu its output's first half."""
    layers = params["params"]["MLP_0"]
    x = obs.astype(np.float64)
    for i in range(len(layers)):
        dense = layers[f"Dense_{i}"]
        x = x @ dense["kernel"].astype(np.float64) + dense["bias"]
        if i < len(layers) - 1:
            x = np.maximum(x, 0.0)
    return np.tanh(x[:, : x.shape[1] // 2])


def run_onnx(path, obs):
    import onnxruntime

    session = onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
    return session.run(["action"], {"observation": obs})[0]


def run_jax(path, obs):
    with open(path, "rb") as f:
        return np.asarray(jax.export.deserialize(f.read()).call(obs))


def test_onnx_matches_the_actor_with_an_open_batch(single_run, tmp_path, capsys):
    out = str(tmp_path / "policy.onnx")
    assert main([single_run, "--format", "onnx", "--out", out]) == 0
    assert capsys.readouterr().out == (f"wrote {out}: onnx policy of agent sac-seed0 (epoch 2 of {single_run}), "
                                       "observation float32 [batch, 3] -> action float32 [batch, 1]\n")
    import onnx

    graph = onnx.load(out).graph
    assert [i.name for i in graph.input] == ["observation"] and [o.name for o in graph.output] == ["action"]
    batch, size = graph.input[0].type.tensor_type.shape.dim
    assert batch.dim_param and size.dim_value == OBS_SIZE  # a symbolic batch dimension
    _, params, _ = agent_of(single_run, "sac-seed0")
    for n in (1, 9):
        obs = observations(n)
        action = run_onnx(out, obs)
        assert action.shape == (n, ACTION_SIZE) and action.dtype == np.float32
        np.testing.assert_allclose(action, jax_actor(single_run, "sac-seed0", obs), atol=1e-5, rtol=0)
        np.testing.assert_allclose(action, numpy_actor(params, obs), atol=1e-5, rtol=0)


def test_jax_artefact_matches_the_actor_at_two_batch_sizes(single_run, tmp_path):
    out = export_policy(single_run, str(tmp_path / "nested" / "policy.jax"), format="jax")
    assert out == str(tmp_path / "nested" / "policy.jax")
    _, params, _ = agent_of(single_run, "sac-seed0")
    for n in (2, 13):
        obs = observations(n, seed=n)
        action = run_jax(out, obs)
        assert action.shape == (n, ACTION_SIZE) and action.dtype == np.float32
        np.testing.assert_allclose(action, jax_actor(single_run, "sac-seed0", obs), atol=1e-5, rtol=0)
        np.testing.assert_allclose(action, numpy_actor(params, obs), atol=1e-5, rtol=0)


@pytest.mark.parametrize("format, run", [("onnx", run_onnx), ("jax", run_jax)])
def test_normalisation_is_folded_in_for_the_agent_named(normalized_pair, tmp_path, format, run):
    obs = observations(11, seed=3)
    actions = {}
    for name in ("sac-seed0", "troac-seed0"):
        out = export_policy(normalized_pair, str(tmp_path / f"{name}.{format}"), format=format, agent=name)
        _, params, stats = agent_of(normalized_pair, name)
        std = np.maximum(np.sqrt(stats.sum_squares / max(float(stats.count), 1.0)), 1e-6)
        # The statistics move the inputs far from raw: a policy that skipped them would fail below.
        assert float(stats.count) > 0 and np.abs(stats.mean).max() > 0.05 and np.abs(np.log(std)).max() > 0.1
        actions[name] = run(out, obs)
        np.testing.assert_allclose(actions[name], numpy_actor(params, (obs - stats.mean) / std), atol=1e-5, rtol=0)
        np.testing.assert_allclose(actions[name], jax_actor(normalized_pair, name, obs), atol=1e-5, rtol=0)
        assert np.abs(actions[name] - numpy_actor(params, obs)).max() > 1e-3
    # The two agents' policies differ, so exporting the wrong one would not pass for the right one.
    assert np.abs(actions["sac-seed0"] - actions["troac-seed0"]).max() > 1e-3


def errors_of(argv, capsys):
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    return captured.err


def test_bad_input_is_one_line_and_exit_code_2(single_run, normalized_pair, tmp_path, capsys):
    out = str(tmp_path / "p.onnx")
    assert errors_of([normalized_pair, "--out", out], capsys) == (
        f"error: --agent is needed: RUN_DIR {normalized_pair} has 2 agents, sac-seed0, troac-seed0\n")
    assert errors_of([normalized_pair, "--agent", "oac-seed0", "--out", out], capsys) == (
        f"error: --agent oac-seed0: no such agent in RUN_DIR {normalized_pair}; its agents: sac-seed0, troac-seed0\n")
    assert errors_of([single_run, "--format", "tflite", "--out", out], capsys) == (
        "error: --format must be one of onnx, jax, got 'tflite'\n")
    assert errors_of([str(tmp_path), "--out", out], capsys) == (
        f"error: RUN_DIR {tmp_path}: not a run directory (no config.json)\n")
    no_checkpoint = tmp_path / "no-checkpoint"
    no_checkpoint.mkdir()
    shutil.copy(os.path.join(single_run, "config.json"), no_checkpoint)
    assert errors_of([str(no_checkpoint), "--out", out], capsys).startswith(
        f"error: RUN_DIR {no_checkpoint}: no checkpoint in {no_checkpoint.absolute() / 'checkpoints'} ")
    assert errors_of([single_run, "--out", str(tmp_path)], capsys) == (
        f"error: --out {tmp_path}: is a directory; name the file to write\n")
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    assert errors_of([single_run, "--out", str(blocker / "p.onnx")], capsys) == (
        f"error: --out {blocker / 'p.onnx'}: {blocker} is a file, not a directory\n")
    assert not os.path.exists(out)  # nothing written by any of them
    with pytest.raises(ConfigError, match="^--agent is needed"):
        export_policy(normalized_pair, out)


def test_onnx_without_its_extra_says_how_to_install_it(single_run, tmp_path, capsys, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "jax2onnx" else real(name, *a))
    out = str(tmp_path / "p.onnx")
    assert errors_of([single_run, "--out", out], capsys) == (
        'error: --format onnx needs jax2onnx: pip install "jtroac[export]"\n')
    assert not os.path.exists(out)


def test_the_command_line_reports_errors_without_a_traceback(tmp_path):
    done = subprocess.run([sys.executable, "-m", "jtroac.export", str(tmp_path), "--out", str(tmp_path / "p.onnx")],
                          capture_output=True, text=True)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == f"error: RUN_DIR {tmp_path}: not a run directory (no config.json)\n"


def test_the_python_api_names_an_out_that_is_no_path(tmp_path):
    from jtroac.config import ConfigError
    from jtroac.export import export_policy

    for out in (None, ""):
        with pytest.raises(ConfigError, match="^--out must name the file to write, got "):
            export_policy(str(tmp_path), out, format="jax")
