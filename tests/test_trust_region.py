"""The adaptive KL bound (jtroac.trust_region), against sequences computed by hand."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jtroac.exploration import Exploration
from jtroac.hparams import HParams
from jtroac.trust_region import adapt, improvement_ratio

K = 10
ADAPTIVE = HParams.create("troac", adaptive_delta=True, delta_min=0.01, delta_max=100.0).as_arrays()


def search(j, q_gain, predicted):
    """Exploration fields of states [N] with q_ub(mu) = 1 and q_ub(mu_E) = 1 + q_gain."""
    j = jnp.asarray(j, jnp.int32)
    ones = jnp.ones(j.shape, jnp.float32)
    return Exploration(mean=jnp.zeros(j.shape + (2,)), j=j, q_mu=ones, q_mean=ones + jnp.asarray(q_gain, jnp.float32),
                       predicted=jnp.asarray(predicted, jnp.float32))


step = jax.jit(adapt)


def test_rho_is_the_actual_over_the_predicted_improvement():
    rho, informative = improvement_ratio(search([0, 0, 0], [3.0, -1.0, 2.0], [4.0, 2.0, 0.0]))
    np.testing.assert_allclose(np.asarray(rho), [0.75, -0.5, 0.0])
    np.testing.assert_array_equal(np.asarray(informative), [True, True, False])  # no prediction: no ratio


# One env, the textbook rule: (j, actual gain, predicted gain) -> delta after it, from delta 1.
SEQUENCE = [
    ((0, 0.9, 1.0), 2.0),     # rho 0.9 > 0.75, the first candidate: grows x2
    ((0, 0.5, 1.0), 2.0),     # rho 0.5 between the thresholds: stays
    ((1, 0.9, 1.0), 2.0),     # rho high but a backtracked candidate: the region was too large: stays
    ((0, 0.1, 1.0), 0.5),     # rho 0.1 < 0.25: shrinks x1/4
    ((K + 1, 0.0, 0.0), 0.125),  # the search fell back to mu: shrinks
    ((0, 0.2, 0.0), 0.125),   # no predicted improvement (a zero gradient): tells nothing
    ((0, 2.0, 1.0), 0.25),    # rho 2 (better than predicted): grows
]


def test_one_env_follows_the_textbook_rule_step_by_step():
    delta = jnp.float32(1.0)
    for (j, gain, predicted), expected in SEQUENCE:
        delta = step(delta, search([j], [gain], [predicted]), ADAPTIVE)
        assert float(delta) == pytest.approx(expected, rel=1e-6), (j, gain, predicted)


def test_delta_stops_at_its_cap_and_floor():
    grow, shrink = search([0], [1.0], [1.0]), search([K + 1], [0.0], [0.0])
    assert float(step(jnp.float32(80.0), grow, ADAPTIVE)) == pytest.approx(100.0)
    assert float(step(jnp.float32(100.0), grow, ADAPTIVE)) == pytest.approx(100.0)
    assert float(step(jnp.float32(0.02), shrink, ADAPTIVE)) == pytest.approx(0.01)


def test_several_envs_move_delta_by_the_geometric_mean_of_their_factors():
    # one grows (x2), one shrinks (x1/4), one stays: (2 * 1/4 * 1) ** (1/3)
    both = search([0, 0, 0], [0.9, 0.1, 0.5], [1.0, 1.0, 1.0])
    assert float(step(jnp.float32(4.0), both, ADAPTIVE)) == pytest.approx(4.0 * 0.5 ** (1 / 3), rel=1e-6)
    # a state with no prediction is left out, not counted as one that stays: (2 * 1/4) ** (1/2)
    unpredicted = search([0, 0, 0], [0.9, 0.1, 0.3], [1.0, 1.0, 0.0])
    assert float(step(jnp.float32(4.0), unpredicted, ADAPTIVE)) == pytest.approx(4.0 * 0.5 ** 0.5, rel=1e-6)
    nothing = search([0, 0], [0.3, 0.2], [0.0, 0.0])  # no state tells anything: delta stays
    assert float(step(jnp.float32(4.0), nothing, ADAPTIVE)) == pytest.approx(4.0)


def test_a_fixed_delta_and_other_thresholds_and_factors():
    fixed = HParams.create("troac").as_arrays()
    assert float(step(jnp.float32(23.5), search([K + 1], [0.0], [0.0]), fixed)) == pytest.approx(23.5)
    custom = HParams.create("oac", adaptive_delta=True, rho_low=0.5, rho_high=0.9, delta_grow=3.0,
                            delta_shrink=0.5).as_arrays()
    assert float(step(jnp.float32(1.0), search([0], [0.4], [1.0]), custom)) == pytest.approx(0.5)  # 0.4 < 0.5
    assert float(step(jnp.float32(1.0), search([0], [0.8], [1.0]), custom)) == pytest.approx(1.0)  # 0.8 < 0.9
    assert float(step(jnp.float32(1.0), search([0], [0.95], [1.0]), custom)) == pytest.approx(3.0)


def test_bad_trust_region_options_are_one_line():
    from jtroac.config import ConfigError

    for fields, message in [
        ({"delta_min": 5.0, "delta_max": 1.0}, "--delta-min (5) must not exceed --delta-max (1)"),
        ({"rho_low": 0.8, "rho_high": 0.5}, "--rho-low (0.8) must be below --rho-high (0.5)"),
        ({"delta_grow": 1.0}, "--delta-grow must be a finite number > 1, got 1"),
        ({"delta_shrink": 1.5}, "--delta-shrink must be in (0, 1), got 1.5"),
        ({"delta_min": 0.0}, "--delta-min must be a finite number > 0 (the adaptive delta's floor), got 0"),
        ({"delta": 0.0}, "--delta (0) must lie in [--delta-min, --delta-max] = [0.01, 100] with --delta-rule "
                         "adaptive: it is where the adaptive delta starts"),
        ({"delta": 500.0}, "--delta (500) must lie in [--delta-min, --delta-max] = [0.01, 100]"),
    ]:
        with pytest.raises(ConfigError) as error:
            HParams.create("troac", adaptive_delta=True, **fields)
        assert str(error.value).startswith(message)
    # a fixed delta ignores the rule's options, so does not check them
    assert HParams.create("oac", delta_min=5.0, delta_max=1.0, rho_low=0.9, rho_high=0.1).delta_min == 5.0
    assert math.isclose(HParams.create("sac", adaptive_delta=True).adaptive_delta, False)  # SAC has no delta to adapt
