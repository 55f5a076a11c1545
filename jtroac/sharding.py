"""The agent axis sharded over every device (of every host), with jax.sharding.

The leaves of the training state and the hyperparameters carry the agent axis first, so one
NamedSharding over a 1-D mesh ('agents') shards them; agents never communicate, so XLA runs
each device's agents independently. The exception: MuJoCo Warp's contact buffer, one for all
worlds (jtroac.warp_physics), which stays whole (warp runs on one device). Several hosts join
with jax.distributed when the usual variables (JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES,
JAX_PROCESS_ID) are set.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jtroac.config import ConfigError


class ShardingError(ConfigError):
    """Agents that cannot be spread evenly over the devices."""


def agent_sharding(num_agents: int) -> NamedSharding:
    devices = jax.devices()
    if num_agents % len(devices):
        raise ShardingError(
            f"{num_agents} agents do not divide over {len(devices)} devices: choose --seeds (or the grid) "
            f"so that the number of agents is a multiple of {len(devices)}"
        )
    return NamedSharding(Mesh(np.array(devices), ("agents",)), PartitionSpec("agents"))


def state_shardings(tree, sharding: NamedSharding):
    """Each leaf's sharding: `sharding` (the agent axis), but replicated for the fields MuJoCo Warp
    shares among all worlds, which have no agent axis."""
    from jtroac.warp_physics import is_shared

    whole = NamedSharding(sharding.mesh, PartitionSpec())
    return jax.tree_util.tree_map_with_path(lambda path, _: whole if is_shared(path) else sharding, tree)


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


def several_hosts() -> bool:
    """Whether the usual variables (a coordinator address and a process count) join hosts."""
    return bool(os.environ.get("JAX_COORDINATOR_ADDRESS") and os.environ.get("JAX_NUM_PROCESSES"))


def check_one_out(given: bool):
    """Hosts that run one sweep write one run directory: each would stamp its own default name."""
    if several_hosts() and not given:
        raise ConfigError("--out is needed when several hosts run (JAX_COORDINATOR_ADDRESS and JAX_NUM_PROCESSES "
                          "are set): give every host the same directory, on a filesystem they share")


def initialize_distributed():
    """Joins several hosts when the usual variables are set (see several_hosts)."""
    if several_hosts():
        jax.distributed.initialize(
            coordinator_address=os.environ["JAX_COORDINATOR_ADDRESS"],
            num_processes=int(os.environ["JAX_NUM_PROCESSES"]),
            process_id=int(os.environ.get("JAX_PROCESS_ID", "0")),
        )
