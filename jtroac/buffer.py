"""A pure ring replay buffer: init / add / sample, state in and state out, O(1) per insert.

Brax's SAC buffer rolls the whole array on every insert once full (google-deepmind/mujoco#1431);
here an insert writes only the new rows at the write position, modulo the capacity.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Buffer:
    data: object  # a pytree of arrays with leading axis [capacity]
    position: jax.Array  # next row to write
    size: jax.Array  # rows filled so far, at most capacity

    @property
    def capacity(self) -> int:
        return jax.tree_util.tree_leaves(self.data)[0].shape[0]


def init(example, capacity: int) -> Buffer:
    """An empty buffer shaped for items like `example` (one transition, no batch axis)."""
    data = jax.tree_util.tree_map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example)
    return Buffer(data=data, position=jnp.int32(0), size=jnp.int32(0))


def add(buffer: Buffer, items) -> Buffer:
    """Writes a batch of items (leading axis [n], n <= capacity) at the write position."""
    n = jax.tree_util.tree_leaves(items)[0].shape[0]
    rows = (buffer.position + jnp.arange(n)) % buffer.capacity
    data = jax.tree_util.tree_map(lambda store, x: store.at[rows].set(x), buffer.data, items)
    return Buffer(
        data=data,
        position=(buffer.position + n) % buffer.capacity,
        size=jnp.minimum(buffer.size + n, buffer.capacity),
    )


def sample(buffer: Buffer, key, batch_size: int):
    """Uniform sample with replacement over the filled rows."""
    rows = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    return jax.tree_util.tree_map(lambda store: store[rows], buffer.data)
