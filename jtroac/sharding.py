"""The agent axis sharded over every device (of every host), with jax.sharding.

All leaves of the training state and the hyperparameters carry the agent axis first, so one
NamedSharding over a 1-D mesh ('agents') shards them all; agents never communicate, so XLA
runs each device's agents independently. Several hosts join with jax.distributed (see cli).
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


class ShardingError(ValueError):
    pass


def agent_sharding(num_agents: int) -> NamedSharding:
    devices = jax.devices()
    if num_agents % len(devices):
        raise ShardingError(
            f"{num_agents} agents do not divide over {len(devices)} devices: choose --seeds (or the grid) "
            f"so that the number of agents is a multiple of {len(devices)}"
        )
    return NamedSharding(Mesh(np.array(devices), ("agents",)), PartitionSpec("agents"))


def put(tree, sharding: NamedSharding):
    """Host arrays (identical on every host) onto the agent sharding."""

    def one(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

    return jax.tree_util.tree_map(one, tree)


def gather(tree):
    """Every agent's values on this host, as numpy."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return multihost_utils.process_allgather(tree, tiled=True)
    return jax.device_get(tree)
