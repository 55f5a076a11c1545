"""The defaults are the paper's Appendix B, and the algorithms are presets of one HParams."""

import pytest

from jtroac import cli
from jtroac.config import Config, HParams, preset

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
    assert (preset(algo).delta, bool(preset(algo).line_search)) == (delta, line_search)
    # A sweep-wide option cannot turn SAC optimistic, nor OAC into a line search, nor TROAC off it.
    swept = preset(algo, delta=5.0, line_search=not line_search)
    assert bool(swept.line_search) == line_search
    assert swept.delta == (0.0 if algo == "sac" else 5.0)


def test_an_unknown_algorithm_is_named():
    with pytest.raises(ValueError, match="--algo must be one of sac, oac, troac, got 'ppo'"):
        preset("ppo")
