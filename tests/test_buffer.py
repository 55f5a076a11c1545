"""The O(1) ring replay buffer: init / add / sample (jtroac.buffer)."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jtroac import buffer

# Jitted once here: eager op-by-op dispatch of randint costs ~1 s a call on a CPU. JitTest
# below runs add and sample both with and without jit.
add = jax.jit(buffer.add)
sample = jax.jit(buffer.sample, static_argnums=2)


def example():
    return {"obs": jnp.zeros((2,), jnp.float32), "done": jnp.bool_(False), "step": jnp.int32(0)}


def items(start, n):
    """n distinctive transitions numbered start..start+n-1."""
    step = jnp.arange(start, start + n, dtype=jnp.int32)
    return {
        "obs": jnp.stack([step * 10.0, step * 10.0 + 1.0], axis=-1).astype(jnp.float32),
        "done": step % 2 == 0,
        "step": step,
    }


def test_init_is_empty_with_capacity_rows_shaped_like_the_example():
    buf = buffer.init(example(), 5)
    assert buf.capacity == 5
    assert int(buf.position) == 0 and int(buf.size) == 0
    chex.assert_shape(buf.data["obs"], (5, 2))
    chex.assert_shape(buf.data["done"], (5,))
    assert buf.data["obs"].dtype == jnp.float32
    assert buf.data["done"].dtype == jnp.bool_
    assert buf.data["step"].dtype == jnp.int32


def test_add_writes_rows_at_the_position_and_advances_it():
    buf = add(buffer.init(example(), 5), items(0, 3))
    assert int(buf.position) == 3 and int(buf.size) == 3
    np.testing.assert_array_equal(np.asarray(buf.data["step"]), [0, 1, 2, 0, 0])
    np.testing.assert_array_equal(np.asarray(buf.data["obs"][:3]), [[0, 1], [10, 11], [20, 21]])
    np.testing.assert_array_equal(np.asarray(buf.data["done"]), [True, False, True, False, False])


def test_wrap_around_overwrites_the_oldest_rows_in_order():
    buf = buffer.init(example(), 5)
    buf = add(buf, items(0, 3))  # rows 0..2 <- 0, 1, 2
    buf = add(buf, items(3, 3))  # rows 3, 4, 0 <- 3, 4, 5
    np.testing.assert_array_equal(np.asarray(buf.data["step"]), [5, 1, 2, 3, 4])
    assert int(buf.position) == 1 and int(buf.size) == 5
    buf = add(buf, items(6, 2))  # rows 1, 2 <- 6, 7: the two oldest (1, 2) go
    np.testing.assert_array_equal(np.asarray(buf.data["step"]), [5, 6, 7, 3, 4])
    np.testing.assert_array_equal(np.asarray(buf.data["obs"][:, 0]), [50, 60, 70, 30, 40])
    assert int(buf.position) == 3 and int(buf.size) == 5


def test_size_caps_at_capacity():
    buf = buffer.init(example(), 4)
    sizes = []
    for start in range(0, 30, 3):
        buf = add(buf, items(start, 3))
        sizes.append(int(buf.size))
    assert sizes == [3, 4, 4, 4, 4, 4, 4, 4, 4, 4]
    assert int(buf.position) == 30 % 4
    # the last four inserted (26..29) are what is left, at rows 26 % 4 .. 29 % 4
    np.testing.assert_array_equal(np.asarray(buf.data["step"]), [28, 29, 26, 27])


def test_add_of_exactly_capacity_rows_fills_the_buffer_and_returns_to_the_same_position():
    buf = add(buffer.init(example(), 4), items(0, 1))
    buf = add(buf, items(1, 4))
    assert int(buf.position) == 1 and int(buf.size) == 4
    np.testing.assert_array_equal(np.asarray(buf.data["step"]), [4, 1, 2, 3])


def test_sample_returns_only_filled_rows():
    buf = buffer.init(example(), 16)
    buf = add(buf, items(1, 7))  # 7 of 16 rows filled; the rest are zeros (step 0)
    batch = sample(buf, jax.random.PRNGKey(0), 2000)
    steps = np.asarray(batch["step"])
    assert set(steps.tolist()) == set(range(1, 8))  # all filled rows seen, nothing else
    # rows are sampled whole: obs and done belong to the same transition as step
    np.testing.assert_array_equal(np.asarray(batch["obs"][:, 0]), steps * 10.0)
    np.testing.assert_array_equal(np.asarray(batch["obs"][:, 1]), steps * 10.0 + 1.0)
    np.testing.assert_array_equal(np.asarray(batch["done"]), steps % 2 == 0)


def test_sample_is_roughly_uniform_over_filled_rows():
    buf = add(buffer.init(example(), 16), items(0, 8))
    steps = np.asarray(sample(buf, jax.random.PRNGKey(1), 2000)["step"])
    counts = np.bincount(steps, minlength=8)
    assert counts.shape == (8,)
    assert np.all(np.abs(counts - 250) < 75)  # 250 +- 5 sigma


def test_sample_after_wrap_around_sees_every_row_and_no_overwritten_one():
    buf = buffer.init(example(), 5)
    buf = add(buf, items(0, 4))
    buf = add(buf, items(4, 4))  # rows 4, 0, 1, 2 <- 4..7: 0..2 overwritten
    steps = np.asarray(sample(buf, jax.random.PRNGKey(2), 2000)["step"])
    assert set(steps.tolist()) == set(range(3, 8))


class JitTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_add_and_sample_under_jit(self):
        add = self.variant(buffer.add)
        buf = buffer.init(example(), 5)
        for start in (0, 3, 6):
            buf = add(buf, items(start, 3))
        np.testing.assert_array_equal(np.asarray(buf.data["step"]), [5, 6, 7, 8, 4])
        assert int(buf.position) == 4 and int(buf.size) == 5

        sample = self.variant(buffer.sample, static_argnums=2)
        steps = np.asarray(sample(buf, jax.random.PRNGKey(3), 500)["step"])
        assert set(steps.tolist()) == {4, 5, 6, 7, 8}

    def test_jitted_add_compiles_once_for_every_position(self):
        @jax.jit
        @chex.assert_max_traces(n=1)
        def add(buf, items):
            return buffer.add(buf, items)

        buf = buffer.init(example(), 5)
        for start in range(0, 12, 2):
            buf = add(buf, items(start, 2))
        np.testing.assert_array_equal(np.asarray(buf.data["step"]), [10, 11, 7, 8, 9])

    def test_sample_inside_scan_with_the_buffer_as_carry(self):
        def body(buf, start):
            buf = buffer.add(buf, items(0, 2) | {"step": start + jnp.arange(2, dtype=jnp.int32)})
            return buf, buffer.sample(buf, jax.random.fold_in(jax.random.PRNGKey(4), start), 8)["step"]

        buf, sampled = jax.jit(lambda b: jax.lax.scan(body, b, jnp.arange(0, 20, 2, dtype=jnp.int32)))(
            buffer.init(example(), 5)
        )
        sampled = np.asarray(sampled)
        for t in range(10):  # after t + 1 adds, rows hold steps max(0, 2t - 3)..2t + 1
            assert sampled[t].min() >= max(0, 2 * t + 2 - 5) and sampled[t].max() <= 2 * t + 1, t
        assert int(buf.size) == 5
