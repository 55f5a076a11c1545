"""Config and HParams: the paper's Appendix B by default, validated where they are built; the
algorithms are presets of one HParams, and published settings are presets of options."""

import pytest

from jtroac import cli
from jtroac.config import Config, ConfigError, preset_config
from jtroac.hparams import HParams

# Appendix B: Table 1 (SAC's), Table 2 (OAC's exploration), Table 3 (TROAC's line search).
APPENDIX_B = {"delta": 23.5298, "beta_ub": 4.66, "beta_lb": -1.0, "alpha": 0.5, "max_backtracks": 10, "gamma": 0.99,
              "tau": 0.005, "lr_actor": 3e-4, "lr_critic": 3e-4}


def test_the_defaults_are_appendix_b():
    hparams = HParams()
    for name, value in APPENDIX_B.items():
        assert getattr(hparams, name) == value, name
    config = Config()
    assert (config.batch_size, config.buffer_size, config.warmup, config.hidden) == (256, 1_000_000, 10_000, (256, 256))
    assert (config.total_steps, config.eval_episodes) == (1_500_000, 10)


def test_the_command_line_defaults_are_the_same():
    args = cli.parse(["--algo", "troac"])
    config = cli.config(args)
    assert (config.batch_size, config.buffer_size, config.warmup, config.hidden) == (256, 1_000_000, 10_000, (256, 256))
    (agent,) = cli.agents(args)
    for name, value in APPENDIX_B.items():
        assert getattr(agent.hparams, name) == value, name


@pytest.mark.parametrize("algo, delta, line_search", [("sac", 0.0, False), ("oac", 23.5298, False),
                                                      ("troac", 23.5298, True)])
def test_each_algorithm_is_a_preset_whose_defining_fields_win(algo, delta, line_search):
    assert (HParams.create(algo).delta, bool(HParams.create(algo).line_search)) == (delta, line_search)
    # A sweep-wide option cannot turn SAC optimistic, nor OAC into a line search, nor TROAC off it.
    swept = HParams.create(algo, delta=5.0, line_search=not line_search)
    assert bool(swept.line_search) == line_search
    assert swept.delta == (0.0 if algo == "sac" else 5.0)


def test_an_unknown_algorithm_is_named():
    with pytest.raises(ValueError, match="--algo must be one of sac, oac, troac, got 'ppo'"):
        HParams.create("ppo")


# ---- Config and HParams are validated where they are built, in one line ----------------------

@pytest.mark.parametrize("fields, message", [
    ({"num_envs": 3, "utd": 0.5}, "--num-envs * --utd must be a whole number >= 1 (gradient steps per vector step), "
                                  "got 3 * 0.5 = 1.5"),
    ({"env": "cartpole"}, "--env must be one of hopper, halfcheetah, ant, walker2d, humanoid, Hopper-v5, "
                          "HalfCheetah-v5, Ant-v5, Walker2d-v5, pendulum, or dmc:TASK for a DeepMind Control Suite "
                          "task (e.g. dmc:CheetahRun), got 'cartpole'"),
    ({"env": "pendulum", "physics": "fast"}, "--physics fast sets MJX's solver, and pendulum has none"),
    ({"total_steps": 1000, "epoch_steps": 300, "warmup": 0}, "--steps must be a multiple of --epoch-steps (300), got 1000"),
    ({"num_envs": 7, "epoch_steps": 30_000}, "--epoch-steps must be a multiple of --num-envs (7), got 30000"),
    ({"hidden": (64, 0)}, "--hidden must be positive widths, got (64, 0)"),
    ({"total_steps": 500}, "--steps must be at least --warmup (10000), got 500"),
    ({"batch_size": 2**31}, "--batch-size must be below 2**31 (the trainer counts in int32)"),
    ({"matmul_precision": "tf32"}, "--matmul-precision must be one of default, high, highest, got 'tf32'"),
    ({"physics_impl": "cuda"}, "--physics-impl must be one of jax, warp, got 'cuda'"),
    ({"env": "pendulum", "physics_impl": "warp"}, "--physics-impl warp runs the tasks hopper, halfcheetah, ant, "
                                                  "walker2d, humanoid, Hopper-v5, HalfCheetah-v5, Walker2d-v5; "
                                                  "pendulum has only --physics-impl jax"),
    ({"env": "Ant-v5", "physics_impl": "warp"}, "--physics-impl warp cannot run Ant-v5: Ant-v5's reward and "
                                                "observation take the contact forces"),
])
def test_a_config_that_cannot_run_is_refused_where_it_is_built(fields, message):
    with pytest.raises(ConfigError) as error:
        Config(**fields)
    assert message in str(error.value) and "\n" not in str(error.value)


@pytest.mark.parametrize("fields, message", [
    ({"num_envs": 4.0}, "--num-envs must be an integer, got 4.0"),
    ({"num_envs": "abc"}, "--num-envs must be an integer, got 'abc'"),
    ({"total_steps": None}, "--steps must be an integer, got None"),
    ({"batch_size": True}, "--batch-size must be an integer, got True"),
    ({"utd": "1"}, "--utd must be a number, got '1'"),
    ({"hidden": 64}, "--hidden must be a sequence of integers, got 64"),
    ({"hidden": (8.5,)}, "--hidden must be a sequence of integers, got (8.5,)"),
    ({"env": None}, "--env must be a string, got None"),
    ({"normalize_observations": "no"}, "--normalize-observations must be True or False, got 'no'"),
    ({"k_max": 5.5}, "--K (its largest for TROAC) must be an integer, got 5.5"),
    ({"k_max": -1}, "--K must be in [0, 1000]"),
])
def test_a_field_of_the_wrong_type_is_named_in_one_line(fields, message):
    """What the Python API is handed, unparsed: a float shape would fail inside JAX, a string be True."""
    with pytest.raises(ConfigError) as error:
        Config(**fields)
    assert str(error.value) == message or (message in str(error.value) and "\n" not in str(error.value))


def test_fields_of_the_declared_types_pass_numpy_scalars_and_lists_included():
    import numpy as np

    config = Config(num_envs=np.int64(2), utd=np.float32(1.0), hidden=[8, 8], buffer_size=None)
    assert config.hidden == (8, 8) and config.buffer_size == 1_000_000


def test_a_preset_with_an_unknown_field_is_named_with_the_fields():
    with pytest.raises(ConfigError, match="^no such Config field: foo; the fields: env, total_steps, "):
        preset_config("brax-hopper", foo=1)


def test_defaults_that_follow_other_fields_are_derived_once_built():
    config = Config(env="pendulum", total_steps=4000, warmup=100)
    assert config.buffer_size == 4000  # min(1e6, steps)
    assert config.episode_length == 200  # Pendulum-v1's time limit
    assert config.epoch_steps == 4000  # an epoch longer than the run is the run
    assert Config(env="hopper").episode_length == 1000
    assert Config(buffer_size=5000).buffer_size == 5000


@pytest.mark.parametrize("fields, message", [
    ({"alpha": 1.0}, "--alpha must be in (0, 1) (the backtracking coefficient), got 1"),
    ({"alpha": 0.99999999}, "which float32 (the device's precision) holds as 1"),
    ({"lr": 1e-46}, "--lr must be a finite number > 0, got 1e-46, which float32"),
    ({"delta": float("nan")}, "--delta must be a finite number >= 0"),
    ({"delta": 1e39}, "which float32 (the device's precision) holds as inf"),
    ({"max_backtracks": -1}, "--K must be an integer >= 0"),
    ({"max_backtracks": 1001}, "--K must be at most 1000"),
    ({"gamma": 1.5}, "--gamma must be in [0, 1], got 1.5"),
    ({"temperature": 0.1}, "unknown hyperparameter temperature"),
])
def test_hyperparameters_are_validated_where_they_are_built(fields, message):
    with pytest.raises(ConfigError) as error:
        HParams.create("troac", **fields)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_lr_sets_all_three_learning_rates():
    hp = HParams.create("oac", lr=1e-3)
    assert (hp.lr_actor, hp.lr_critic, hp.lr_temperature) == (1e-3, 1e-3, 1e-3)


# ---- presets are data, and explicit options override them -----------------------------------

def test_the_paper_preset_is_the_defaults():
    assert cli.parse(["--preset", "paper"]) == cli.parse([])
    assert preset_config("paper") == Config()


def test_the_brax_hopper_preset_sets_braxs_published_settings():
    args = cli.parse(["--preset", "brax-hopper"])
    config = cli.config(args)
    assert (config.num_envs, config.utd, config.batch_size, config.warmup, config.normalize_observations) == \
        (128, 0.5, 512, 8192, True)
    assert config.updates_per_step == 64  # Brax's grad_updates_per_step
    (agent,) = cli.agents(args)
    assert (agent.hparams.gamma, agent.hparams.lr_actor, agent.hparams.reward_scale) == (0.997, 6e-4, 30.0)
    assert preset_config("brax-hopper") == config


def test_explicit_options_override_the_preset():
    args = cli.parse(["--preset", "brax-hopper", "--num-envs", "64", "--gamma", "0.99"])
    config = cli.config(args)
    assert (config.num_envs, config.batch_size) == (64, 512)
    assert cli.agents(args)[0].hparams.gamma == 0.99


def test_an_unknown_preset_is_named_with_the_choices():
    with pytest.raises(ConfigError, match="--preset must be one of paper, brax-hopper, got 'cleanrl'"):
        cli.parse(["--preset", "cleanrl"])
