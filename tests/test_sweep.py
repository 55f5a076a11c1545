"""The agents of a sweep: every algorithm x grid point x seed, named by what varies among them."""

import numpy as np
import pytest

from jtroac.config import Config, ConfigError
from jtroac.sweep import check_fits, largest_k, make_agents, stack


def names(agents):
    return [a.name for a in agents]


def test_one_agent_per_algorithm_grid_point_and_seed():
    agents = make_agents(("oac", "troac"), seeds=2, delta=(5.0, 10.0))
    assert names(agents) == ["oac-delta5-seed0", "oac-delta5-seed1", "oac-delta10-seed0", "oac-delta10-seed1",
                             "troac-delta5-seed0", "troac-delta5-seed1", "troac-delta10-seed0", "troac-delta10-seed1"]
    assert [a.hparams.delta for a in agents[:3]] == [5.0, 5.0, 10.0]


def test_a_field_an_algorithm_ignores_neither_names_nor_multiplies_it():
    agents = make_agents(("sac", "oac"), delta=(5.0, 10.0), K=(3, 5))
    assert names(agents) == ["sac-seed0", "oac-delta5-seed0", "oac-delta10-seed0"]


def test_a_single_value_names_nothing_and_seeds_start_at_seed():
    (agent,) = make_agents("troac", seed=7, alpha=0.3)
    assert (agent.name, agent.seed, agent.group, agent.hparams.alpha) == ("troac-seed7", 7, "troac", 0.3)


def test_lr_grid_sets_all_three_rates_and_names_the_option():
    agents = make_agents("sac", lr=(1e-3, 3e-4))
    assert names(agents) == ["sac-lr0.001-seed0", "sac-lr0.0003-seed0"]
    assert agents[0].hparams.lr_temperature == 1e-3


@pytest.mark.parametrize("call, message", [
    (lambda: make_agents(()), "--algo needs at least one of sac, oac, troac"),
    (lambda: make_agents(("sac", "ppo")), "--algo must be one or more of sac, oac, troac, got 'ppo'"),
    (lambda: make_agents(("sac", "sac")), "--algo lists an algorithm twice: sac sac"),
    (lambda: make_agents("sac", seeds=0), "--seeds must be an integer >= 1, got 0"),
    (lambda: make_agents("sac", seeds=1.5), "--seeds must be an integer >= 1, got 1.5"),
    (lambda: make_agents("sac", seed="0"), "--seed must be an integer, got '0'"),
    (lambda: make_agents("sac", seeds=2**32 + 1), "got --seed 0 with --seeds 4294967297"),
    (lambda: make_agents(None), "--algo must be one or more of sac, oac, troac, got None"),
    (lambda: make_agents("oac", delta=None), "--delta must be a number or a tuple of numbers, got None"),
    (lambda: make_agents("troac", targets=("shared", "shared")), "--targets lists shared twice: give each choice once"),
    (lambda: make_agents("troac", delta_rule=[["adaptive"]]), "--delta-rule must be one or more of fixed, adaptive"),
    (lambda: make_agents("sac", seed=2**32), "--seed must be in [0, 2**32 - --seeds]"),
    (lambda: make_agents("oac", delta=()), "--delta needs at least one value"),
    (lambda: make_agents("oac", gamma=(0.9999999, 0.99999999)), "--gamma lists values that name one agent"),
    (lambda: make_agents("oac", beta=(1.0,)), "unknown grid option beta"),
])
def test_bad_sweeps_are_refused_in_one_line(call, message):
    with pytest.raises(ConfigError) as error:
        call()
    assert message in str(error.value) and "\n" not in str(error.value)


def test_agents_that_cannot_share_a_program_are_refused_in_one_line():
    agents = make_agents("sac")
    for bad, message in (([], "no agents to train"), (["sac"], "agents must be Agents (make_agents builds them), got 'sac'"),
                         (agents + agents, "these come twice: sac-seed0")):
        with pytest.raises(ConfigError) as error:
            check_fits(Config(), bad)
        assert message in str(error.value)


def test_the_j_histogram_follows_the_largest_k_of_the_agents_that_search():
    assert largest_k(make_agents(("sac", "oac"), K=(50,))) == Config.k_max  # they ignore K
    assert largest_k(make_agents(("sac", "troac"), K=(3, 50))) == 50
    with pytest.raises(ConfigError, match=r"an agent's K \(50\) exceeds config.k_max \(10\)"):
        check_fits(Config(), make_agents("troac", K=(50,)))


def test_stack_puts_every_agent_on_one_leading_axis():
    keys, hparams = stack(make_agents(("sac", "troac"), seeds=2))
    assert keys.shape[0] == 4
    np.testing.assert_array_equal(np.asarray(hparams.line_search), [False, False, True, True])
    np.testing.assert_array_equal(np.asarray(hparams.delta), np.float32([0.0, 0.0, 23.5298, 23.5298]))
