"""Orbax checkpoints of the whole training state, and of the policy alone.

Brax's SAC checkpoints keep only the policy and normaliser (brax issue 655), so a resumed
run has lost its critics, optimisers and buffer. Here a checkpoint holds every agent's whole
state (networks, targets, optimiser states, temperature, replay buffer, environments, RNG,
metric accumulators) plus the epoch counter, and separately the actors' parameters, which is
all `jtroac.evaluate` needs. Orbax writes each step into a temporary directory and renames
it when complete, so a process killed mid-write never replaces the last good checkpoint.
"""

from __future__ import annotations

import logging

import jax
import orbax.checkpoint as ocp

from jtroac.rundir import checkpoint_dir


def manager(run_dir: str, read_only: bool = False) -> ocp.CheckpointManager:
    # A read-only manager (evaluate, the messages that name a run's last checkpoint) makes orbax
    # warn, through absl, that it is read-only: three lines that would bury a one-line message.
    absl = logging.getLogger("absl")
    level = absl.level
    if read_only:
        absl.setLevel(logging.ERROR)
    try:
        options = ocp.CheckpointManagerOptions(
            max_to_keep=2,  # the latest, and the one before it in case the latest is unreadable
            enable_async_checkpointing=False,  # the next epoch donates the state's buffers
            read_only=read_only,
            create=not read_only,
        )
        return ocp.CheckpointManager(checkpoint_dir(run_dir), options=options, item_names=("state", "policy", "meta"))
    finally:
        absl.setLevel(level)


def _non_empty(tree) -> dict:
    """The leaves that hold data, by position: orbax cannot save zero-size arrays, and MJX
    states have some (e.g. `act` of an env without actuator activations)."""
    leaves = jax.tree_util.tree_leaves(tree)
    return {str(i): leaf for i, leaf in enumerate(leaves) if leaf.size > 0}


def layout(tree) -> list[str]:
    """Each leaf that `_non_empty` numbers, in its order: its path in the state, shape and dtype.
    Saved beside the state, it tells a checkpoint of another version of the state's fields from
    one whose arrays would merely load into the wrong fields."""
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return [f"{jax.tree_util.keystr(path)} {tuple(leaf.shape)} {leaf.dtype}" for path, leaf in leaves if leaf.size > 0]


def layout_difference(meta: dict, like) -> str | None:
    """The first leaf where the checkpoint's layout (its meta) and `like`'s differ, or None. Checkpoints
    saved before layouts were recorded have none, and pass."""
    saved, now = meta.get("layout"), layout(like)
    if saved is None or saved == now:
        return None
    i = next(i for i in range(max(len(saved), len(now))) if saved[i:i + 1] != now[i:i + 1])
    old, new = (saved[i] if i < len(saved) else "nothing"), (now[i] if i < len(now) else "nothing")
    return f"array {i} is {old} there, {new} here"


def save(mngr: ocp.CheckpointManager, epochs_done: int, states, with_buffer: bool):
    """Saves after `epochs_done` epochs. Without the buffer, the state item keeps everything else."""
    state = states if with_buffer else states.replace(buffer=None)
    meta = {"epochs_done": epochs_done, "with_buffer": with_buffer, "layout": layout(state)}
    mngr.save(
        epochs_done,
        args=ocp.args.Composite(
            state=ocp.args.StandardSave(_non_empty(state)),
            policy=ocp.args.StandardSave(policy_of(states)),
            meta=ocp.args.JsonSave(meta),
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


def abstract(tree):
    """`tree` with its non-empty arrays replaced by their shapes, dtypes and shardings: a target for
    restore_state that holds no device memory, so the state it stands for can be freed first."""
    return jax.tree_util.tree_map(lambda x: ocp.utils.to_shape_dtype_struct(x) if x.size > 0 else x, tree)


def restore_state(mngr: ocp.CheckpointManager, step: int, like):
    """The whole state, shaped and sharded like `like` (a state from init, or its `abstract`: its
    empty leaves are kept)."""
    target = ocp.args.StandardRestore(abstract(_non_empty(like)))
    saved = mngr.restore(step, args=ocp.args.Composite(state=target))["state"]
    leaves, treedef = jax.tree_util.tree_flatten(like)
    return jax.tree_util.tree_unflatten(treedef, [saved.get(str(i), leaf) for i, leaf in enumerate(leaves)])


def restore_policy(mngr: ocp.CheckpointManager, step: int, like):
    """policy_of(states) [agents, ...], shaped like `like`, on this process's first device
    wherever the run was sharded: a sweep trained over eight GPUs evaluates on one."""
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    target = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=device), like)
    return mngr.restore(step, args=ocp.args.Composite(policy=ocp.args.StandardRestore(target)))["policy"]
