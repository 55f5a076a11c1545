"""Eq. 3 (OAC) and Eq. 4 with backtracking (TROAC): jtroac.exploration, checked against numpy."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from absl.testing import parameterized

from jtroac.exploration import SHIFT_EPS, explore, exploration_mean

DELTA = 23.5298  # the paper's delta (Table 2)


def np_shift(g, std, delta):
    """Eq. 3 in numpy, float64: sqrt(2 delta) std**2 g / (sqrt(sum(g**2 std**2)) + 1e-5)."""
    g, std = np.asarray(g, np.float64), np.asarray(std, np.float64)
    return np.sqrt(2 * delta) * std**2 * g / (np.sqrt(np.sum(g**2 * std**2)) + 1e-5)


def np_line_search(q, g, mu, std, delta, alpha, k):
    """Algorithm 1 in numpy: the first j in 0..K with q(mu + alpha**j shift) > q(mu), else K+1."""
    shift = np_shift(g, std, delta)
    q_mu = q(mu)
    for j in range(k + 1):
        candidate = mu + alpha**j * shift
        if q(candidate) > q_mu:
            return candidate, j
    return np.asarray(mu, np.float64), k + 1


def linear(w):
    w = jnp.asarray(w, jnp.float32)
    return lambda a: jnp.dot(w, a)


def quadratic(h, b):
    """q(a) = -0.5 a^T H a + b.a: grad = b - H a."""
    h, b = jnp.asarray(h, jnp.float32), jnp.asarray(b, jnp.float32)
    return lambda a: -0.5 * a @ h @ a + b @ a


def peak_at(c, h=None):
    """Concave q(a) = -sum(h (a - c)**2), maximum at c."""
    c = jnp.asarray(c, jnp.float32)
    h = jnp.ones_like(c) if h is None else jnp.asarray(h, jnp.float32)
    return lambda a: -jnp.sum(h * (a - c) ** 2)


def kink_max_at(mu, w):
    """q(a) = w.(a - mu) - 2 |w.(a - mu)| <= 0 = q(mu): a maximum at mu with a nonzero gradient
    at mu whatever convention jax takes for |x|'(0), so every candidate is strictly worse."""
    mu, w = jnp.asarray(mu, jnp.float32), jnp.asarray(w, jnp.float32)

    def q(a):
        x = jnp.dot(w, a - mu)
        return x - 2.0 * jnp.abs(x)

    return q


def flat_with_gradient(w, value=3.0):
    """Value exactly `value` everywhere, gradient w: flat along every direction, shift included."""
    w = jnp.asarray(w, jnp.float32)

    def q(a):
        x = jnp.dot(w, a)
        return value + (x - jax.lax.stop_gradient(x))

    return q


# --- SAC ---------------------------------------------------------------------------------


class SacTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    @parameterized.parameters(True, False)
    def test_delta_zero_returns_mu_exactly_and_j_zero(self, line_search):
        mu = jnp.array([0.3, -1.2, 2.0])
        std = jnp.array([0.5, 1.0, 0.1])
        q = linear([1.0, -2.0, 0.5])  # nonzero gradient: an OAC step would move mu
        fn = self.variant(
            lambda mu, std, ls: exploration_mean(q, mu, std, delta=0.0, alpha=0.5, max_backtracks=10, line_search=ls)
        )
        mean, j = fn(mu, std, line_search)
        np.testing.assert_array_equal(np.asarray(mean), np.asarray(mu))
        assert int(j) == 0


# --- OAC (Eq. 3) ---------------------------------------------------------------------------


class OacTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_linear_q_shift_matches_eq3(self):
        w = np.array([1.0, -2.0, 0.5])
        mu = np.array([0.3, -1.2, 2.0])
        std = np.array([0.5, 1.0, 0.1])
        fn = self.variant(
            lambda mu, std: exploration_mean(
                linear(w), mu, std, delta=DELTA, alpha=0.5, max_backtracks=10, line_search=False
            )
        )
        mean, j = fn(jnp.asarray(mu, jnp.float32), jnp.asarray(std, jnp.float32))
        np.testing.assert_allclose(np.asarray(mean), mu + np_shift(w, std, DELTA), rtol=1e-5)
        assert int(j) == 0

    @chex.variants(with_jit=True, without_jit=True)
    def test_quadratic_q_shift_matches_eq3(self):
        h = np.array([[2.0, 0.5], [0.5, 1.0]])
        b = np.array([1.0, -3.0])
        mu = np.array([0.7, 0.2])
        std = np.array([0.3, 2.0])
        g = b - h @ mu  # the closed-form gradient at mu
        fn = self.variant(
            lambda mu, std: exploration_mean(
                quadratic(h, b), mu, std, delta=1.5, alpha=0.5, max_backtracks=10, line_search=False
            )
        )
        mean, j = fn(jnp.asarray(mu, jnp.float32), jnp.asarray(std, jnp.float32))
        np.testing.assert_allclose(np.asarray(mean), mu + np_shift(g, std, 1.5), rtol=1e-5)
        assert int(j) == 0

    def test_oac_takes_the_full_step_even_when_it_is_worse(self):
        # Peak at 1, full step ~6.86 overshoots to q ~ -34 < q(mu) = -1: OAC does not check.
        mean, j = exploration_mean(
            peak_at([1.0]), jnp.zeros(1), jnp.ones(1), delta=DELTA, alpha=0.5, max_backtracks=10, line_search=False
        )
        np.testing.assert_allclose(np.asarray(mean), np_shift([2.0], [1.0], DELTA), rtol=1e-5)
        assert int(j) == 0

    def test_shift_has_kl_size_sqrt_2_delta(self):
        # ||shift||_{Sigma^-1} = sqrt(2 delta) ||g||_Sigma / (||g||_Sigma + 1e-5): the KL bound of Eq. 3.
        g = np.array([3.0, -4.0])
        std = np.array([0.5, 2.0])
        mean, _ = exploration_mean(
            linear(g), jnp.zeros(2), jnp.asarray(std, jnp.float32), delta=2.0, alpha=0.5, max_backtracks=3,
            line_search=False,
        )
        norm_g = np.sqrt(np.sum(g**2 * std**2))
        mahalanobis = np.sqrt(np.sum(np.asarray(mean, np.float64) ** 2 / std**2))
        np.testing.assert_allclose(mahalanobis, np.sqrt(4.0) * norm_g / (norm_g + SHIFT_EPS), rtol=1e-5)


# --- TROAC (Eq. 4, Algorithm 1) ------------------------------------------------------------


# 1-D peak at c, mu = 0, std = 1: the shift is s = sqrt(2 delta) * 2c / (2|c| + 1e-5) ~ 6.86 sign(c),
# and mu + t s improves strictly iff 0 < t s < 2c. With alpha = 0.5: 6.86 < 8, 3.43 < 4, 1.715 < 2,
# 0.857 < 1, 0.429 < 0.5 give the first accepted j below.
@pytest.mark.parametrize("c, expected_j", [(4.0, 0), (2.0, 1), (1.0, 2), (0.5, 3), (0.25, 4), (-1.0, 2)])
def test_troac_accepts_first_strictly_improving_step(c, expected_j):
    mean, j = exploration_mean(
        peak_at([c]), jnp.zeros(1), jnp.ones(1), delta=DELTA, alpha=0.5, max_backtracks=10, line_search=True
    )
    s = np_shift([2.0 * c], [1.0], DELTA)
    assert int(j) == expected_j
    np.testing.assert_allclose(np.asarray(mean), 0.5**expected_j * s, rtol=1e-5)


def test_troac_step_zero_is_oac_step():
    # Peak far away: the full step improves, so TROAC takes OAC's step with j = 0.
    kwargs = dict(delta=DELTA, alpha=0.5, max_backtracks=10)
    mu, std = jnp.array([0.1, -0.2]), jnp.array([0.5, 1.5])
    q = peak_at([30.0, -40.0])
    troac = exploration_mean(q, mu, std, line_search=True, **kwargs)
    oac = exploration_mean(q, mu, std, line_search=False, **kwargs)
    assert int(troac[1]) == 0
    chex.assert_trees_all_close(troac, oac)


def test_troac_with_alpha_other_than_half():
    # Peak at 1 along 1-D, alpha = 0.3: 6.86, 2.058 > 2, 0.617 < 2 -> j = 2.
    mean, j = exploration_mean(
        peak_at([1.0]), jnp.zeros(1), jnp.ones(1), delta=DELTA, alpha=0.3, max_backtracks=10, line_search=True
    )
    assert int(j) == 2
    np.testing.assert_allclose(np.asarray(mean), 0.09 * np_shift([2.0], [1.0], DELTA), rtol=1e-5)


def test_troac_anisotropic_quadratic_matches_numpy_search():
    # A peak near mu with anisotropic curvature and std: the full step overshoots.
    c = np.array([0.4, -0.1, 0.2])
    h = np.array([1.0, 5.0, 0.5])
    mu = np.array([0.0, 0.1, -0.3])
    std = np.array([0.8, 0.3, 1.2])
    g = -2.0 * h * (mu - c)
    expected_mean, expected_j = np_line_search(
        lambda a: -np.sum(h * (a - c) ** 2), g, mu, std, DELTA, 0.5, 10
    )
    assert 0 < expected_j <= 10  # the full step overshoots, some smaller one improves
    mean, j = exploration_mean(
        peak_at(c, h), jnp.asarray(mu, jnp.float32), jnp.asarray(std, jnp.float32), delta=DELTA, alpha=0.5,
        max_backtracks=10, line_search=True,
    )
    assert int(j) == expected_j
    np.testing.assert_allclose(np.asarray(mean), expected_mean, rtol=1e-5)


def test_troac_falls_back_when_every_candidate_overshoots_within_k():
    # Peak at 1 needs j = 2; with K = 1 the candidates j = 0, 1 both overshoot: fallback, j = K + 1.
    mean, j = exploration_mean(
        peak_at([1.0]), jnp.zeros(1), jnp.ones(1), delta=DELTA, alpha=0.5, max_backtracks=1, line_search=True
    )
    assert int(j) == 2
    np.testing.assert_array_equal(np.asarray(mean), np.zeros(1))


@pytest.mark.parametrize("k", [0, 1, 3, 10])
def test_troac_falls_back_at_a_maximum_of_q_ub(k):
    mu = jnp.array([0.2, -0.7, 1.1])
    std = jnp.array([0.5, 1.0, 2.0])
    mean, j = exploration_mean(
        kink_max_at(mu, [1.0, 2.0, -1.0]), mu, std, delta=DELTA, alpha=0.5, max_backtracks=k, line_search=True
    )
    assert int(j) == k + 1
    np.testing.assert_array_equal(np.asarray(mean), np.asarray(mu))


def test_kink_q_ub_really_has_a_nonzero_gradient_at_mu():
    # Guards the fallback test above: it must exercise the search, not the zero-gradient case.
    mu = jnp.array([0.2, -0.7, 1.1])
    grad = jax.grad(kink_max_at(mu, [1.0, 2.0, -1.0]))(mu)
    assert float(jnp.linalg.norm(grad)) > 1.0


@pytest.mark.parametrize("k", [0, 4])
def test_troac_zero_gradient_falls_back(k):
    mu = jnp.array([0.5, -0.5])
    mean, j = exploration_mean(
        lambda a: jnp.float32(2.0) + 0.0 * jnp.sum(a), mu, jnp.ones(2), delta=DELTA, alpha=0.5, max_backtracks=k,
        line_search=True,
    )
    assert int(j) == k + 1
    np.testing.assert_array_equal(np.asarray(mean), np.asarray(mu))


def test_a_zero_gradient_falls_back_even_where_two_evaluations_of_q_ub_at_mu_disagree():
    # On a GPU, value_and_grad's forward pass and a plain call of q_ub are compiled apart and may
    # round differently. Mimic that: the primal under differentiation comes out 1e-3 below the
    # plain value, with a zero gradient. Every candidate is mu itself, so none may be accepted.
    @jax.custom_jvp
    def q(a):
        return jnp.float32(2.0) + 0.0 * jnp.sum(a)

    @q.defjvp
    def q_jvp(primals, tangents):
        (a,), _ = primals, tangents
        return q(a) - 1e-3, jnp.float32(0.0)

    mu = jnp.array([0.5, -0.5])
    q_mu, grad = jax.value_and_grad(q)(mu)
    assert float(q(mu)) > float(q_mu) and not np.any(np.asarray(grad))  # the mismatch is there
    search = lambda m: exploration_mean(q, m, jnp.ones(2), delta=DELTA, alpha=0.5, max_backtracks=4, line_search=True)
    for run in (search, jax.jit(search)):
        mean, j = run(mu)
        assert int(j) == 5
        np.testing.assert_array_equal(np.asarray(mean), np.asarray(mu))


def test_troac_equality_is_not_improvement():
    # q_ub(candidate) == q_ub(mu) exactly for every candidate, the gradient is nonzero: strict > fails.
    mu = jnp.array([0.1, 0.2])
    q = flat_with_gradient([1.0, -1.0])
    assert float(jnp.linalg.norm(jax.grad(q)(mu))) > 1.0
    mean, j = exploration_mean(q, mu, jnp.ones(2), delta=DELTA, alpha=0.5, max_backtracks=5, line_search=True)
    assert int(j) == 6
    np.testing.assert_array_equal(np.asarray(mean), np.asarray(mu))


@pytest.mark.parametrize("c, expected_j", [(4.0, 0), (1.0, 1)])
def test_troac_k_zero_tries_one_candidate(c, expected_j):
    # K = 0: the only candidate is OAC's step; it is accepted (j = 0) or the search falls back (j = 1).
    mean, j = exploration_mean(
        peak_at([c]), jnp.zeros(1), jnp.ones(1), delta=DELTA, alpha=0.5, max_backtracks=0, line_search=True
    )
    assert int(j) == expected_j
    expected = np_shift([2.0 * c], [1.0], DELTA) if expected_j == 0 else np.zeros(1)
    np.testing.assert_allclose(np.asarray(mean), expected, rtol=1e-5)


def test_troac_never_worse_than_mu_on_random_quadratics():
    # Random (indefinite) quadratics per state, random states and hyperparameters, vmapped.
    n, a = 512, 4
    rng = np.random.default_rng(0)
    m = rng.normal(size=(n, a, a))
    m = (m + np.swapaxes(m, 1, 2)) / 2 * rng.uniform(0.1, 5.0, size=(n, 1, 1))
    b = rng.normal(size=(n, a))
    mu = rng.normal(size=(n, a))
    std = np.exp(rng.uniform(-2.0, 1.0, size=(n, a)))
    delta = rng.uniform(0.1, 30.0, size=n)
    alpha = rng.uniform(0.2, 0.8, size=n)
    k = rng.integers(0, 11, size=n)

    def one(m, b, mu, std, delta, alpha, k):
        q = lambda x: x @ m @ x + b @ x
        result = explore(q, mu, std, delta=delta, alpha=alpha, max_backtracks=k, line_search=True)
        return result, q(result.mean), q(mu)

    f32 = lambda x: jnp.asarray(x, jnp.float32)
    result, q_mean, q_mu = jax.jit(jax.vmap(one))(
        f32(m), f32(b), f32(mu), f32(std), f32(delta), f32(alpha), jnp.asarray(k, jnp.int32)
    )
    j = np.asarray(result.j)
    accepted = j <= k
    fell_back = j == k + 1
    assert np.all(accepted | fell_back)
    assert accepted.sum() > n // 4 and fell_back.sum() > 0  # both branches exercised
    assert np.all(np.asarray(q_mean)[accepted] > np.asarray(q_mu)[accepted])
    assert np.all(np.asarray(result.q_mean)[accepted] > np.asarray(result.q_mu)[accepted])
    np.testing.assert_array_equal(np.asarray(result.mean)[fell_back], mu.astype(np.float32)[fell_back])
    assert np.all(np.asarray(q_mean) >= np.asarray(q_mu))

    # The accepted j is the numpy search's, wherever no candidate is a near-tie in float32.
    compared = 0
    for i in range(n):
        q = lambda x: x @ m[i] @ x + b[i] @ x
        g = 2 * m[i] @ mu[i] + b[i]
        shift = np_shift(g, std[i], delta[i])
        gaps = [q(mu[i] + alpha[i] ** t * shift) - q(mu[i]) for t in range(k[i] + 1)]
        if min(abs(x) for x in gaps) < 1e-3 * (1 + abs(q(mu[i]))):
            continue
        _, expected_j = np_line_search(q, g, mu[i], std[i], delta[i], alpha[i], k[i])
        assert j[i] == expected_j, i
        compared += 1
    assert compared > 0.8 * n  # most states have no near-tie


def test_explore_reports_q_ub_at_mu_and_at_the_exploration_mean():
    q = peak_at([1.0, 0.5])
    mu, std = jnp.array([0.0, 0.0]), jnp.array([1.0, 0.5])
    result = explore(q, mu, std, delta=DELTA, alpha=0.5, max_backtracks=10, line_search=True)
    np.testing.assert_allclose(float(result.q_mu), float(q(mu)), rtol=1e-6)
    np.testing.assert_allclose(float(result.q_mean), float(q(result.mean)), rtol=1e-6)
    assert float(result.q_mean) > float(result.q_mu)


# --- q_ub evaluations --------------------------------------------------------------------


def _counting(q):
    """q plus a host callback recording every point it is evaluated at (traced once, run each call)."""
    points = []

    def counted(a):
        jax.debug.callback(lambda x: points.append(np.array(x)), a)
        return q(a)

    return counted, points


@pytest.mark.parametrize("k", [0, 3, 10])
def test_search_evaluates_at_most_k_plus_one_candidates(k):
    mu = jnp.array([0.2, -0.7])
    std = jnp.array([0.5, 2.0])
    q, points = _counting(kink_max_at(mu, [1.0, 2.0]))
    run = jax.jit(lambda k: exploration_mean(q, mu, std, delta=DELTA, alpha=0.5, max_backtracks=k, line_search=True))
    mean, j = run(k)
    jax.effects_barrier()
    assert int(j) == k + 1
    # The points other than mu (the gradient at mu and q_ub(mu_E) = q_ub(mu) are evaluated at mu)
    # are the candidates: exactly mu + alpha**j shift for j = 0..K, in that order.
    candidates = [p for p in points if not np.array_equal(p, np.asarray(mu))]
    assert len(candidates) == k + 1
    assert len(points) == k + 3
    shift = candidates[0] - np.asarray(mu)
    for t, p in enumerate(candidates):
        np.testing.assert_allclose(p - np.asarray(mu), 0.5**t * shift, rtol=1e-5, atol=1e-6)


def test_search_stops_at_the_first_accepted_candidate():
    q, points = _counting(peak_at([1.0]))
    _, j = exploration_mean(
        q, jnp.zeros(1), jnp.ones(1), delta=DELTA, alpha=0.5, max_backtracks=10, line_search=True
    )
    jax.effects_barrier()
    assert int(j) == 2
    # value_and_grad at mu, candidates j = 0, 1, 2, then q_ub(mu_E) once more
    assert len(points) == 1 + 3 + 1


def test_oac_and_sac_evaluate_no_candidate_in_the_loop():
    for delta, line_search in [(DELTA, False), (0.0, True), (0.0, False)]:
        q, points = _counting(peak_at([1.0]))
        exploration_mean(q, jnp.zeros(1), jnp.ones(1), delta=delta, alpha=0.5, max_backtracks=10,
                         line_search=line_search)
        jax.effects_barrier()
        assert len(points) == 2, (delta, line_search)  # value_and_grad at mu and q_ub(mu_E)


# --- jit and vmap over states and over agents --------------------------------------------

AGENTS = {  # sac / oac / troac as hyperparameters, stacked on one axis
    "delta": np.array([0.0, DELTA, DELTA], np.float32),
    "alpha": np.array([0.5, 0.5, 0.5], np.float32),
    "max_backtracks": np.array([10, 10, 3], np.int32),
    "line_search": np.array([False, False, True]),
}


def _state_q(obs):
    """A per-state q_ub: a concave peak at a state-dependent point, anisotropic."""
    c = jnp.tanh(obs[:2]) * 1.5
    h = 1.0 + obs[2:] ** 2
    return lambda a: -jnp.sum(h * (a - c) ** 2)


def _per_state(obs, mu, std, delta, alpha, max_backtracks, line_search):
    return exploration_mean(
        _state_q(obs), mu, std, delta=delta, alpha=alpha, max_backtracks=max_backtracks, line_search=line_search
    )


def test_vmap_over_states_and_agents_matches_per_example_calls():
    n = 6
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(n, 4)).astype(np.float32)
    mu = rng.normal(size=(n, 2)).astype(np.float32)
    std = np.exp(rng.uniform(-1.5, 0.5, size=(n, 2))).astype(np.float32)

    over_states = jax.vmap(_per_state, in_axes=(0, 0, 0, None, None, None, None))
    over_agents = jax.vmap(over_states, in_axes=(None, None, None, 0, 0, 0, 0))
    batched = jax.jit(over_agents)(
        obs, mu, std, AGENTS["delta"], AGENTS["alpha"], AGENTS["max_backtracks"], AGENTS["line_search"]
    )
    means, js = np.asarray(batched[0]), np.asarray(batched[1])
    assert means.shape == (3, n, 2) and js.shape == (3, n)

    for agent in range(3):
        for i in range(n):
            mean, j = _per_state(
                obs[i], mu[i], std[i],
                float(AGENTS["delta"][agent]), float(AGENTS["alpha"][agent]),
                int(AGENTS["max_backtracks"][agent]), bool(AGENTS["line_search"][agent]),
            )
            assert js[agent, i] == int(j), (agent, i)
            np.testing.assert_allclose(means[agent, i], np.asarray(mean), rtol=1e-5, atol=1e-6)

    np.testing.assert_array_equal(means[0], mu)  # sac
    assert np.all(js[0] == 0) and np.all(js[1] == 0)  # sac and oac
    assert len(set(js[2].tolist())) > 1  # troac: states stop at different j in one batched loop


def test_jit_with_traced_hyperparameters_matches_eager():
    obs = jnp.array([0.3, -0.2, 1.0, 0.5])
    mu, std = jnp.array([0.0, 0.0]), jnp.array([1.0, 0.7])
    jitted = jax.jit(_per_state)
    for agent in range(3):
        hp = [AGENTS[name][agent] for name in ("delta", "alpha", "max_backtracks", "line_search")]
        traced = jitted(obs, mu, std, *[jnp.asarray(x) for x in hp])
        eager = _per_state(obs, mu, std, float(hp[0]), float(hp[1]), int(hp[2]), bool(hp[3]))
        chex.assert_trees_all_close(traced, eager, rtol=1e-5, atol=1e-6)


def test_traced_k_does_not_recompile():
    obs = jnp.array([0.3, -0.2, 1.0, 0.5])
    mu, std = jnp.array([0.0, 0.0]), jnp.array([1.0, 0.7])

    @jax.jit
    @chex.assert_max_traces(n=1)
    def run(delta, alpha, k, line_search):
        return _per_state(obs, mu, std, delta, alpha, k, line_search)

    for k in (0, 3, 10):
        for line_search in (False, True):
            run(jnp.float32(DELTA), jnp.float32(0.5), jnp.int32(k), jnp.bool_(line_search))


def test_all_candidates_variant_of_the_benchmark_matches_the_while_loop():
    # experiments/bench.py times this batched variant against the while_loop: it must be the
    # same search (first strictly improving j, fallback K + 1, SAC and OAC untouched).
    from bench import explore_all_candidates  # experiments/ is on the path: conftest.py

    n, a, k_max = 256, 3, 10
    rng = np.random.default_rng(1)
    m = rng.normal(size=(n, a, a))
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    args = (f32((m + np.swapaxes(m, 1, 2)) / 2), f32(rng.normal(size=(n, a))), f32(rng.normal(size=(n, a))),
            f32(np.exp(rng.uniform(-2.0, 1.0, size=(n, a)))), f32(rng.uniform(0.0, 30.0, size=n)),
            f32(rng.uniform(0.2, 0.8, size=n)), jnp.asarray(rng.integers(0, k_max + 1, size=n), jnp.int32),
            jnp.asarray(rng.random(n) < 0.7))

    def both(m, b, mu, std, delta, alpha, k, line_search):
        q = lambda x: x @ m @ x + b @ x
        kw = dict(delta=delta, alpha=alpha, max_backtracks=k, line_search=line_search)
        loop = explore(q, mu, std, **kw)
        return loop.mean, loop.j, *explore_all_candidates(q, mu, std, k_max=k_max, **kw)

    loop_mean, loop_j, all_mean, all_j = jax.jit(jax.vmap(both))(*args)
    np.testing.assert_array_equal(loop_j, all_j)
    np.testing.assert_allclose(loop_mean, all_mean, rtol=1e-6, atol=1e-6)
    assert len(np.unique(np.asarray(loop_j))) > 3  # early, late and fallback j all occur
