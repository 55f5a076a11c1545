"""Running observation statistics match numpy's over everything seen, batch by batch."""

import chex
import jax
import numpy as np

from jtroac import normalizer


def test_batched_updates_match_the_mean_and_variance_of_all_observations():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=(n, 4)).astype(np.float32) for n in (1, 16, 5, 128)]
    stats = normalizer.init(4)
    update = jax.jit(normalizer.update)
    for batch in batches:
        stats = update(stats, batch)
    everything = np.concatenate(batches)
    np.testing.assert_allclose(stats.mean, everything.mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats.sum_squares / stats.count, everything.var(0), rtol=1e-4)
    normalized = normalizer.normalize(stats, everything)
    np.testing.assert_allclose(normalized.mean(0), 0.0, atol=1e-4)
    np.testing.assert_allclose(normalized.std(0), 1.0, rtol=1e-4)


def test_a_constant_dimension_is_centred_not_divided_by_zero():
    stats = normalizer.update(normalizer.init(2), np.array([[1.0, 5.0], [3.0, 5.0]], np.float32))
    out = np.asarray(normalizer.normalize(stats, np.array([[2.0, 5.0]], np.float32)))
    np.testing.assert_allclose(out, [[0.0, 0.0]], atol=1e-6)


class NormalizerVariants(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_two_observations_by_hand(self):
        stats = self.variant(normalizer.update)(normalizer.init(1), np.array([[1.0], [3.0]], np.float32))
        # mean 2, population variance 1: (3 - 2) / 1 = 1
        chex.assert_trees_all_close((stats.count, stats.mean, stats.sum_squares), (2.0, np.array([2.0]), np.array([2.0])))
        chex.assert_trees_all_close(self.variant(normalizer.normalize)(stats, np.array([3.0], np.float32)),
                                    np.array([1.0]), rtol=1e-6)
