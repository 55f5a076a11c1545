"""Orbax checkpoints of the whole training state, and of the policy alone.

Brax's SAC checkpoints keep only the policy and normaliser (brax issue 655), so a resumed
run has lost its critics, optimisers and buffer. Here a checkpoint holds every agent's whole
state (networks, targets, optimiser states, temperature, replay buffer, environments, RNG,
metric accumulators) plus the epoch counter, and separately the actors' parameters, which is
all `jtroac.evaluate` needs. Orbax writes each step into a temporary directory and renames
it when complete, so a process killed mid-write never replaces the last good checkpoint.
"""

from __future__ import annotations

import jax
import orbax.checkpoint as ocp

from jtroac.rundir import checkpoint_dir


def manager(run_dir: str, read_only: bool = False) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(
        max_to_keep=2,  # the latest, and the one before it in case the latest is unreadable
        enable_async_checkpointing=False,  # the next epoch donates the state's buffers
        read_only=read_only,
        create=not read_only,
    )
    return ocp.CheckpointManager(checkpoint_dir(run_dir), options=options, item_names=("state", "policy", "meta"))


def _non_empty(tree) -> dict:
    """The leaves that hold data, by position: orbax cannot save zero-size arrays, and MJX
    states have some (e.g. `act` of an env without actuator activations)."""
    leaves = jax.tree_util.tree_leaves(tree)
    return {str(i): leaf for i, leaf in enumerate(leaves) if leaf.size > 0}


def save(mngr: ocp.CheckpointManager, epochs_done: int, states, with_buffer: bool):
    """Saves after `epochs_done` epochs. Without the buffer, the state item keeps everything else."""
    state = states if with_buffer else states.replace(buffer=None)
    mngr.save(
        epochs_done,
        args=ocp.args.Composite(
            state=ocp.args.StandardSave(_non_empty(state)),
            policy=ocp.args.StandardSave(policy_of(states)),
            meta=ocp.args.JsonSave({"epochs_done": epochs_done, "with_buffer": with_buffer}),
        ),
    )
    mngr.wait_until_finished()


def policy_of(states) -> dict:
    """What a rollout needs: the actors and the observation statistics they were trained with."""
    return {"actor": states.learner.actor_params, "obs_stats": states.obs_stats}


def latest(mngr: ocp.CheckpointManager) -> int | None:
    return mngr.latest_step()


def restore_meta(mngr: ocp.CheckpointManager, step: int) -> dict:
    return mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]


def _abstract(tree):
    return jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, tree)


def restore_state(mngr: ocp.CheckpointManager, step: int, like):
    """The whole state, shaped and sharded like `like` (a state from init: its empty leaves are kept)."""
    target = ocp.args.StandardRestore(_abstract(_non_empty(like)))
    saved = mngr.restore(step, args=ocp.args.Composite(state=target))["state"]
    leaves, treedef = jax.tree_util.tree_flatten(like)
    return jax.tree_util.tree_unflatten(treedef, [saved.get(str(i), leaf) for i, leaf in enumerate(leaves)])


def restore_policy(mngr: ocp.CheckpointManager, step: int, like):
    """policy_of(states) [agents, ...], shaped like `like`, on this process's first device
    wherever the run was sharded: a sweep trained over eight GPUs evaluates on one."""
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    target = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=device), like)
    return mngr.restore(step, args=ocp.args.Composite(policy=ocp.args.StandardRestore(target)))["policy"]
