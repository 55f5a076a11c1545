"""Checkpoints: exact resume after SIGKILL, config mismatch, policy-only checkpoints, NaN stop."""

import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from jtroac import checkpoint
from jtroac.rundir import checkpoint_dir
from jtroac.sweep import Agent
from jtroac.config import Config
from jtroac.hparams import HParams
from jtroac.envs import Pendulum
from jtroac.evaluate import evaluate_run as evaluate
from jtroac.loop import Diverged, what_is_kept
from jtroac.loop import train_agents as train
from jtroac.rundir import learning_metrics
from jtroac.train import main

RUN = [
    "--algo", "sac", "troac", "--env", "pendulum", "--steps", "6000", "--epoch-steps", "2000", "--warmup", "500",
    "--hidden", "16", "16", "--batch-size", "16", "--episode-length", "50", "--eval-episodes", "2",
    "--checkpoint-every", "1",
]


def cli(*args, **kwargs):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "jtroac.train", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kwargs)


@pytest.mark.slow
def test_a_run_killed_mid_epoch_resumes_to_the_same_metrics(tmp_path):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    # The reference first, so that the victim loads its programs from the test run's compilation
    # cache instead of compiling them beside it (about 7 % of the test's CPU time here).
    reference = cli(*RUN, "--out", str(whole))
    output = reference.communicate(timeout=300)[0]
    assert reference.returncode == 0, output
    victim = cli(*RUN, "--out", str(killed))
    first = killed / "checkpoints" / "1"
    deadline = time.time() + 300
    while not first.exists() and victim.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert first.exists(), victim.communicate()[0]
    time.sleep(0.5)  # into epoch 2 of 3 (an epoch and its checkpoint take about 0.9 s alone here)
    assert victim.poll() is None, "the run ended before it could be killed"
    victim.send_signal(signal.SIGKILL)
    victim.wait()

    resumed = cli("--resume", str(killed))
    output = resumed.communicate(timeout=300)[0]
    assert resumed.returncode == 0, output
    assert "resumed from the checkpoint after epoch" in output
    expected, got = learning_metrics(whole), learning_metrics(killed)
    assert len(got) == 3 * 2
    pd.testing.assert_frame_equal(expected, got)
    a, b = np.load(whole / "histograms.npz"), np.load(killed / "histograms.npz")
    np.testing.assert_array_equal(a["action_histogram"], b["action_histogram"])
    np.testing.assert_array_equal(a["j_histogram"], b["j_histogram"])


def wait_for(path, process, seconds=300):
    deadline = time.time() + seconds
    while not path.exists() and process.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert path.exists(), process.communicate()[0]


@pytest.mark.slow
def test_ctrl_c_and_sigterm_stop_a_run_in_one_line_that_says_how_to_continue(tmp_path):
    run = tmp_path / "run"
    long_run = [("60000" if arg == "6000" else arg) for arg in RUN]  # 30 epochs: it runs until stopped
    victim = cli(*long_run, "--out", str(run))
    wait_for(run / "checkpoints" / "1", victim)
    victim.send_signal(signal.SIGINT)
    output = victim.communicate(timeout=120)[0]
    assert victim.returncode == 130, output
    last = output.strip().splitlines()[-1]
    assert re.fullmatch(rf"error: interrupted \(Ctrl-C\) after epoch (\d+); the last good checkpoint \(after epoch "
                        rf"\1\) is kept: continue with python -m jtroac.train --resume {re.escape(str(run))}", last), output
    assert "Traceback" not in output
    epoch = int(re.search(r"after epoch (\d+)", last).group(1))

    resumed = cli("--resume", str(run))
    wait_for(run / "checkpoints" / str(epoch + 1), resumed)
    resumed.send_signal(signal.SIGTERM)
    output = resumed.communicate(timeout=120)[0]
    assert resumed.returncode == 143, output
    assert output.strip().splitlines()[-1].startswith("error: stopped by SIGTERM after epoch ")
    assert "Traceback" not in output


SMALL = ["--env", "pendulum", "--steps", "400", "--epoch-steps", "200", "--warmup", "100", "--hidden", "8", "8",
         "--batch-size", "8", "--episode-length", "20", "--eval-episodes", "2", "--checkpoint-every", "1"]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("small") / "run"
    assert main(["--algo", "sac", "troac", *SMALL, "--out", str(out)]) == 0
    return out


def test_resume_with_a_different_config_names_the_fields_and_stops(small_run, capsys):
    assert main(["--resume", str(small_run), "--batch-size", "4", "--alpha", "0.3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "the config differs" in err and "--batch-size 8 -> 4" in err and "troac-seed0 --alpha 0.5 -> 0.3" in err
    assert "sac-seed0" not in err  # SAC ignores alpha: not a difference for it


def test_the_python_api_checks_its_run_directory_as_the_command_line_does(small_run, tmp_path):
    """train_agents neither overwrites a run nor resumes one under another config."""
    from jtroac.config import ConfigError
    from jtroac.rundir import config_of, read_config

    run = shutil.copytree(small_run, tmp_path / "run")
    config, agents = config_of(read_config(str(run)))
    before = {name: (run / name).read_bytes() for name in ("config.json", "metrics.csv")}
    with pytest.raises(ConfigError, match="^--out .* already holds a run with checkpoints: continue it with --resume"):
        train(config, agents, run_dir=str(run), log=lambda line: None)
    changed = [dataclasses.replace(a, hparams=dataclasses.replace(a.hparams, lr_critic=1e-2)) for a in agents]
    with pytest.raises(ConfigError, match=r"^--resume .*: the config differs from the run.s: sac-seed0 --lr 0.0003 -> 0.01"):
        train(config, changed, run_dir=str(run), resume=True, log=lambda line: None)
    with pytest.raises(ConfigError, match=r"^--resume .*: the config differs from the run's: --batch-size 8 -> 4"):
        train(dataclasses.replace(config, batch_size=4), agents, run_dir=str(run), resume=True, log=lambda line: None)
    assert {name: (run / name).read_bytes() for name in before} == before
    with pytest.raises(ConfigError, match="not a run directory"):
        train(config, agents, run_dir=str(tmp_path / "none"), resume=True, log=lambda line: None)


def test_resume_writes_into_its_own_directory_and_refuses_another_out(small_run, tmp_path, capsys):
    assert main(["--resume", str(small_run), "--out", str(tmp_path / "elsewhere")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: --out {tmp_path / 'elsewhere'} with --resume {small_run}: a resumed run continues in its own "
        "directory; drop --out")
    assert not (tmp_path / "elsewhere").exists()


def test_resume_frees_the_initial_state_before_it_reads_the_checkpoint(small_run, tmp_path, monkeypatch):
    import jax

    run = shutil.copytree(small_run, tmp_path / "run")
    buffer_shape = (2, 400, 3)  # the replay buffer's observations: 2 agents, min(1e6, 400 steps), pendulum's 3
    restore, seen = checkpoint.restore_state, {}

    def watched(mngr, step, like):  # two full states, the initial one and the restored, may not fit
        seen["before"] = {a.shape for a in jax.live_arrays() if not a.is_deleted()}
        seen["like"] = [leaf for leaf in jax.tree_util.tree_leaves(like) if leaf.size > 0]
        states = restore(mngr, step, like)
        seen["after"] = {a.shape for a in jax.live_arrays() if not a.is_deleted()}
        return states

    monkeypatch.setattr(checkpoint, "restore_state", watched)
    assert main(["--resume", str(run), "--steps", "600"]) == 0
    assert all(isinstance(leaf, jax.ShapeDtypeStruct) for leaf in seen["like"])
    assert buffer_shape not in seen["before"] and buffer_shape in seen["after"]


def test_resume_of_a_checkpoint_with_another_state_layout_is_refused_in_one_line(small_run, tmp_path, capsys):
    run = shutil.copytree(small_run, tmp_path / "run")
    metadata = run / "checkpoints" / "2" / "meta" / "metadata"
    meta = json.loads(metadata.read_text())
    first = meta["layout"][0]
    meta["layout"][0] = first.replace(first.split(" ")[0], ".learner.a_field_of_another_version")
    metadata.write_text(json.dumps(meta))
    assert main(["--resume", str(run), "--steps", "600"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"error: --resume {run}: the checkpoint after epoch 2 holds another state than this version of "
                   f"jtroac trains (array 0 is {meta['layout'][0]} there, {first} here); continue it with the version "
                   "that wrote it")


def test_resume_names_a_changed_lr_once(small_run, capsys):
    assert main(["--resume", str(small_run), "--lr", "0.001"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("troac-seed0 --lr 0.0003 -> 0.001") == 1 and err.count("sac-seed0 --lr") == 1


def test_resume_names_changed_choices_by_their_words_and_ignores_a_fixed_deltas_rule_options(small_run, capsys):
    assert main(["--resume", str(small_run), "--targets", "independent", "--delta-min", "0.5", "--critics", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--critics 2 -> 3" in err
    assert "troac-seed0 --targets shared -> independent" in err and "sac-seed0 --targets shared -> independent" in err
    assert "--delta-min" not in err  # the run's delta is fixed: the adaptive rule's floor changes nothing


def test_resume_may_not_cut_the_step_budget(small_run, capsys):
    assert main(["--resume", str(small_run), "--steps", "200"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "the config differs" in err
    assert "-> 200 (a resumed run may be lengthened, not cut)" in err


def test_a_damaged_latest_checkpoint_is_named_in_one_line(small_run, tmp_path, capsys):
    from jtroac import checkpoint

    run = shutil.copytree(small_run, tmp_path / "run")
    latest = checkpoint.latest(checkpoint.manager(checkpoint_dir(run), read_only=True))
    damaged = run / "checkpoints" / str(latest)
    meta = damaged / "meta" / "metadata"
    kept = meta.read_bytes()
    meta.unlink()  # as a copy cut short would leave it
    assert main(["--resume", str(run), "--steps", "1000"]) == 2
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(rf"error: --resume {re.escape(str(run))}: the checkpoint {re.escape(str(damaged))} cannot "
                        rf"be read \(FileNotFoundError: .*metadata.*\); if it is damaged, delete it to resume from the "
                        rf"one before it", err), err
    meta.write_bytes(kept)
    cut_short(damaged / "state")  # the metadata whole, the state's arrays cut short
    assert main(["--resume", str(run), "--steps", "1000"]) == 2
    err = capsys.readouterr().err.strip()  # one line: not the other reads' tracebacks either
    assert re.fullmatch(rf"error: --resume {re.escape(str(run))}: the checkpoint {re.escape(str(damaged))} cannot "
                        rf"be read \((ValueError|Exception)(: .*)?\); if it is damaged, delete it to resume from the one before "
                        rf"it", err), err
    shutil.rmtree(damaged)
    assert checkpoint.latest(checkpoint.manager(checkpoint_dir(run), read_only=True)) == latest - 1  # the one kept before it


def test_resume_may_extend_the_step_budget(small_run, capsys):
    assert main(["--resume", str(small_run), "--out", str(small_run), "--steps", "600"]) == 0  # its own --out: fine
    metrics = pd.read_csv(small_run / "metrics.csv")
    assert sorted(set(metrics["epoch"])) == [0, 1, 2]
    assert checkpoint.latest(checkpoint.manager(checkpoint_dir(small_run))) == 3
    assert json.loads((small_run / "config.json").read_text())["args"]["out"] == str(small_run)


def test_a_saved_policy_evaluates_on_its_own(small_run, capsys):
    from jtroac.evaluate import main as evaluate_main

    assert evaluate_main([str(small_run), "--episodes", "3"]) == 0
    out = capsys.readouterr().out
    assert "sac-seed0: return" in out and "troac-seed0: return" in out and "over 3 episodes" in out


def cut_short(directory):
    """Every array data file below `directory` cut to 20 bytes, as an interrupted copy leaves them."""
    data = [path for path in directory.rglob("*") if path.is_file() and path.parent.name == "d"]
    assert data  # orbax's OCDBT layout: the arrays' bytes live in .../ocdbt.process_0/d/
    for path in data:
        path.write_bytes(path.read_bytes()[:20])


@pytest.mark.parametrize("damage, error", [
    (lambda policy: (policy / "_METADATA").unlink(), "ValueError"),  # the tree structure: lost
    # the arrays' bytes cut short: whichever read fails first names the error, tensorstore's
    # ValueError or orbax's bare Exception around it
    (cut_short, "(ValueError|Exception)"),
])
def test_evaluate_names_a_damaged_latest_checkpoint_in_one_line(small_run, tmp_path, capsys, damage, error):
    from jtroac import checkpoint
    from jtroac.evaluate import main as evaluate_main

    run = shutil.copytree(small_run, tmp_path / "run")
    damaged = run / "checkpoints" / str(checkpoint.latest(checkpoint.manager(checkpoint_dir(run), read_only=True)))
    damage(damaged / "policy")
    assert evaluate_main([str(run), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(rf"error: RUN_DIR {re.escape(str(run))}: the checkpoint {re.escape(str(damaged))} cannot "
                        rf"be read \({error}(: .*)?\); if it is damaged, delete it to evaluate the one before it", err), err
    shutil.rmtree(damaged)
    assert evaluate_main([str(run), "--episodes", "1"]) == 0


def test_evaluate_run_names_values_of_the_wrong_type_in_one_line(small_run):
    from jtroac.config import ConfigError

    for kwargs, message in (({"episodes": 2.5}, "--episodes must be an integer >= 1 and below 2**31"),
                            ({"seed": 1.5}, "--seed must be an integer in [0, 2**32)"),
                            ({"seed": None}, "--seed must be an integer in [0, 2**32)")):
        with pytest.raises(ConfigError) as error:
            evaluate(str(small_run), **kwargs)
        assert message in str(error.value)
    with pytest.raises(ConfigError, match="^RUN_DIR must name a run directory, got None"):
        evaluate(None)


def test_a_saved_policy_evaluates_under_other_physics_and_bad_options_are_named(small_run, capsys, monkeypatch):
    import jtroac.envs
    import jtroac.train
    from jtroac.evaluate import main as evaluate_main

    for options, message in [
        (["--physics", "slow"], "--physics must be one of brax, fast, got 'slow'"),
        (["--physics", "fast"], "--physics fast sets MJX's solver, and pendulum has none: only --physics brax "
                                "applies to it"),
        (["--episodes", "0"], "--episodes must be an integer >= 1 and below 2**31 (counted in int32), got 0"),
        (["--episodes", str(2**31)], f"--episodes must be an integer >= 1 and below 2**31 (counted in int32), got {2**31}"),
        (["--seed", str(2**64)], f"--seed must be an integer in [0, 2**32) (a 32-bit PRNG key), got {2**64}"),
    ]:
        assert evaluate_main([str(small_run), *options]) == 2
        assert capsys.readouterr().err.strip() == f"error: {message}"
    # As if pendulum had a solver: the rollout asks for the physics given, not the run's own.
    asked = []
    make_env = jtroac.program.make_env
    monkeypatch.setattr(jtroac.config, "MJX_ENVS", jtroac.config.MJX_ENVS + ("pendulum",))
    monkeypatch.setattr(jtroac.program, "make_env",
                        lambda name, physics, impl, worlds: asked.append(physics) or make_env(name))
    assert evaluate_main([str(small_run), "--episodes", "2", "--physics", "fast"]) == 0
    assert asked and set(asked) == {"fast"}  # the run trained with brax
    assert "under --physics fast" in capsys.readouterr().out


@pytest.mark.parametrize("content, reason", [(None, "not a run directory (no config.json)"),
                                             ("{bad", "config.json cannot be read"),
                                             ("[1]", "config.json was not written by python -m jtroac.train"),
                                             ('{"args": {}, "config": {}, "agents": []}', "config.json lists no agents")])
def test_evaluate_refuses_a_missing_or_unreadable_config_json_in_one_line(tmp_path, capsys, content, reason):
    from jtroac.evaluate import main as evaluate_main

    if content is not None:
        (tmp_path / "config.json").write_text(content)
    assert evaluate_main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"error: RUN_DIR {tmp_path}: {reason}")
    assert evaluate_main([str(tmp_path / "nowhere")]) == 2
    assert capsys.readouterr().err.strip() == f"error: RUN_DIR {tmp_path / 'nowhere'}: not a run directory (no config.json)"


def test_policy_only_checkpoints_are_smaller_evaluate_and_refuse_to_resume(tmp_path, capsys):
    out, full = tmp_path / "light", tmp_path / "full"
    # a full buffer of 2 agents x 2000 rows x 9 floats: 144 kB raw; what tensorstore's compression
    # leaves of it varies with the jax version's random streams (90 to over 100 kB seen)
    filled = ["--steps", "2000", "--epoch-steps", "2000", "--buffer-size", "2000"]
    assert main(["--algo", "sac", "troac", *SMALL, *filled, "--no-checkpoint-buffer", "--out", str(out)]) == 0
    assert main(["--algo", "sac", "troac", *SMALL, *filled, "--out", str(full)]) == 0
    size = lambda d: sum(f.stat().st_size for f in (d / "checkpoints").rglob("*") if f.is_file())
    assert size(full) - size(out) > 50_000
    returns, _, _ = evaluate(str(out))
    assert set(returns) == {"sac-seed0", "troac-seed0"} and all(np.isfinite(r).all() for r in returns.values())
    capsys.readouterr()
    assert main(["--resume", str(out)]) == 2
    assert "--no-checkpoint-buffer" in capsys.readouterr().err


class NanPendulum(Pendulum):
    def step(self, state, action):
        state = super().step(state, action)
        return state.replace(reward=state.reward * np.nan)


def test_a_run_that_goes_nan_stops_naming_agent_and_epoch_and_keeps_the_last_good_checkpoint(tmp_path):
    config = Config(env="pendulum", total_steps=200, hidden=(8, 8), batch_size=8, buffer_size=400, warmup=50,
                    episode_length=20, epoch_steps=100, eval_episodes=2)
    agents = [Agent("sac-seed0", "sac", 0, HParams.create("sac")), Agent("troac-seed0", "troac", 0, HParams.create("troac"))]
    run_dir = str(tmp_path / "nan")
    train(config, agents, run_dir=run_dir, checkpoint_every=1, log=lambda line: None)
    saved = checkpoint.manager(checkpoint_dir(run_dir))
    assert checkpoint.latest(saved) == 2
    longer = dataclasses.replace(config, total_steps=400)
    message = r"agent sac-seed0 produced a non-finite .* in epoch 3 \(metrics.csv epoch 2\).*after epoch 2\) is kept"
    with pytest.raises(Diverged, match=message):
        train(longer, agents, run_dir=run_dir, checkpoint_every=1, resume=True, env=NanPendulum(),
              log=lambda line: None)
    assert checkpoint.latest(checkpoint.manager(checkpoint_dir(run_dir))) == 2


def test_the_divergence_message_says_a_checkpoint_without_buffers_cannot_be_resumed(tmp_path):
    config = Config(env="pendulum", total_steps=100, hidden=(8, 8), batch_size=8, buffer_size=200, warmup=50,
                    episode_length=20, epoch_steps=100, eval_episodes=2)
    run_dir = str(tmp_path / "small")
    train(config, [Agent("sac-seed0", "sac", 0, HParams.create("sac"))], run_dir=run_dir, checkpoint_every=1,
          checkpoint_buffer=False, log=lambda line: None)
    assert what_is_kept(run_dir) == (
        "the last good checkpoint (after epoch 1) is kept (without replay buffers: evaluate it with python -m "
        "jtroac.evaluate; it cannot be resumed)")
    assert what_is_kept(None) == "no checkpoint was saved"
    # The checkpoint says what it holds, not the options of the run that stops: one saved with
    # buffers can be resumed, also when the run that stopped was told to save without them.
    full = str(tmp_path / "full")
    train(config, [Agent("sac-seed0", "sac", 0, HParams.create("sac"))], run_dir=full, checkpoint_every=1,
          checkpoint_buffer=True, log=lambda line: None)
    assert what_is_kept(full, resumable_hint=False) == "the last good checkpoint (after epoch 1) is kept"
    assert what_is_kept(full) == ("the last good checkpoint (after epoch 1) is kept: continue with python -m "
                                  f"jtroac.train --resume {full}")


class NanObservationPendulum(Pendulum):
    """NaN observations after every step, while rewards, returns and (with the action's NaN
    taken as no torque) the evaluation stay finite: only the stored transitions show it."""

    def step(self, state, action):
        state = super().step(state, jnp.nan_to_num(action))
        return state.replace(obs=state.obs * np.nan)


def test_a_non_finite_state_behind_finite_figures_stops_the_run_before_its_checkpoint(tmp_path):
    # The first epoch is all warm-up: no loss is computed, so only the replay buffer holds the NaNs.
    config = Config(env="pendulum", total_steps=200, hidden=(8, 8), batch_size=8, buffer_size=400, warmup=150,
                    episode_length=20, epoch_steps=100, eval_episodes=2)
    run_dir = str(tmp_path / "nan-state")
    message = (r"agent sac-seed0's state \(network weights, replay buffer or environments\) holds a non-finite "
               r"value in epoch 1 \(metrics.csv epoch 0\); stopping: no checkpoint was saved")
    with pytest.raises(Diverged, match=message):
        train(config, [Agent("sac-seed0", "sac", 0, HParams.create("sac"))], run_dir=run_dir, checkpoint_every=1,
              env=NanObservationPendulum(), log=lambda line: None)
    assert checkpoint.latest(checkpoint.manager(checkpoint_dir(run_dir))) is None
    metrics = pd.read_csv(os.path.join(run_dir, "metrics.csv"))  # the epoch's figures, all finite, are kept
    assert len(metrics) == 1 and np.isfinite(metrics[["eval_return", "train_return"]]).all(axis=None)


def test_an_interrupt_during_a_save_waits_for_the_save_to_complete(tmp_path, monkeypatch):
    """Ctrl-C in the middle of a save leaves a whole checkpoint, then stops the run."""
    from jtroac.loop import Interrupted

    config = Config(env="pendulum", total_steps=200, hidden=(8, 8), batch_size=8, buffer_size=200, warmup=50,
                    episode_length=20, epoch_steps=100, eval_episodes=2)
    save = checkpoint.ocp.CheckpointManager.save

    def save_interrupted(self, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # delivered while the save is under way
        return save(self, *args, **kwargs)

    monkeypatch.setattr(checkpoint.ocp.CheckpointManager, "save", save_interrupted)
    run_dir = str(tmp_path / "r")
    with pytest.raises(Interrupted) as stopped:
        train(config, [Agent("sac-seed0", "sac", 0, HParams.create("sac"))], run_dir=run_dir, checkpoint_every=1,
              log=lambda line: None)
    assert (stopped.value.signum, stopped.value.after_epoch) == (signal.SIGINT, 1)  # not the second epoch
    assert checkpoint.latest(checkpoint.manager(checkpoint_dir(run_dir))) == 1
    assert sorted(os.listdir(checkpoint_dir(run_dir))) == ["1"]  # no temporary directory left


def test_a_read_error_is_named_by_its_cause_without_internal_fragments():
    error = Exception("Encountered error while reading array index: (slice(0, 1, 1),). See full TensorStore "
                      "details: <bound method pybind11_detail_function_record_v1_system_libstdcpp_gxx_abi")
    assert checkpoint.what_failed(error) == ("Exception: Encountered error while reading array index: "
                                             "(slice(0, 1, 1),).")
    assert checkpoint.what_failed(FileNotFoundError("no such file: meta/metadata\nmore")) == \
        "FileNotFoundError: no such file: meta/metadata"
