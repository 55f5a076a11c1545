"""Orbax checkpoints of the whole training state, and of the policy alone.

Brax's SAC checkpoints keep only the policy and normaliser (google/brax#655), so a resumed
run has lost its critics, optimisers and buffer. Here a checkpoint holds every agent's whole
state (networks, targets, optimiser states, temperature, replay buffer, environments, RNG,
metric accumulators) plus the epoch counter, and separately the actors' parameters, which is
all `jtroac.evaluate` needs. Orbax writes each step into a temporary directory and renames
it when complete, so a process killed mid-write never replaces the last good checkpoint, and
Ctrl-C or SIGTERM during a save is held until the save is complete. A checkpoint is read
through once, one array at a time, before it is restored: a damaged file (lost, or cut short)
is then one `Unreadable` error, not orbax's concurrent reads failing into a closed event loop.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading

import jax
import orbax.checkpoint as ocp


class Unreadable(RuntimeError):
    """A checkpoint that cannot be read: its path, and the first line of what failed."""

    def __init__(self, path: str, error: BaseException):
        self.path = path
        super().__init__(f"the checkpoint {path} cannot be read ({what_failed(error)})")


def what_failed(error: BaseException, limit: int = 160) -> str:
    """An error's type and the first line of its message, cut to `limit` characters and before any
    pointer to more details: enough to tell a damaged file from, say, a device out of memory."""
    lines = str(error).strip().splitlines()
    first = lines[0].split(" See full TensorStore details")[0] if lines else ""
    text = f"{type(error).__name__}: {first}" if first else type(error).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def manager(folder: str, read_only: bool = False) -> ocp.CheckpointManager:
    """The orbax manager of a run's checkpoint folder (absolute, as orbax needs)."""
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
            cleanup_tmp_directories=not read_only,  # what a save cut short (SIGKILL, a full disk) left
        )
        return ocp.CheckpointManager(os.path.abspath(folder), options=options, item_names=("state", "policy", "meta"))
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


@contextlib.contextmanager
def interrupts_held():
    """Ctrl-C and SIGTERM wait until the block is done, then take effect as they would have: a
    save cut short would leave orbax's temporary directory and its tasks half done. Outside the
    main thread (where Python delivers signals) there is nothing to hold."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = []
    previous = {sig: signal.signal(sig, lambda signum, frame: held.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in dict.fromkeys(held):
            handler = previous[sig]
            if callable(handler):
                handler(sig, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(sig)


def save(mngr: ocp.CheckpointManager, epochs_done: int, states, with_buffer: bool):
    """Saves after `epochs_done` epochs, whole or not at all. Without the buffer, the state item
    keeps everything else."""
    state = states if with_buffer else states.replace(buffer=None)
    meta = {"epochs_done": epochs_done, "with_buffer": with_buffer, "layout": layout(state)}
    with interrupts_held():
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


def step_path(mngr: ocp.CheckpointManager, step: int) -> str:
    return os.path.join(str(mngr.directory), str(step))


def _verify(mngr: ocp.CheckpointManager, step: int, item: str):
    """Reads every array of one item once, in turn: a lost or cut file fails here, alone."""
    import tensorstore as ts

    path = os.path.join(step_path(mngr, step), item)
    kvstore = ts.KvStore.open({"driver": "ocdbt", "base": f"file://{path}/"}).result()
    for key in kvstore.list().result():
        kvstore.read(key).result()


@contextlib.contextmanager
def _reading(mngr: ocp.CheckpointManager, step: int, *items: str):
    """Verifies `items` of the checkpoint, then lets the block restore them; any failure is Unreadable."""
    try:
        for item in items:
            _verify(mngr, step, item)
        yield
    except Exception as error:  # tensorstore raises a bare Exception for some damaged files
        raise Unreadable(step_path(mngr, step), error) from None


def restore_meta(mngr: ocp.CheckpointManager, step: int) -> dict:
    try:
        return mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
    except Exception as error:
        raise Unreadable(step_path(mngr, step), error) from None


def abstract(tree):
    """`tree` with its non-empty arrays replaced by their shapes, dtypes and shardings: a target for
    restore_state that holds no device memory, so the state it stands for can be freed first."""
    return jax.tree_util.tree_map(lambda x: ocp.utils.to_shape_dtype_struct(x) if x.size > 0 else x, tree)


def restore_state(mngr: ocp.CheckpointManager, step: int, like):
    """The whole state, shaped and sharded like `like` (a state from init, or its `abstract`: its
    empty leaves are kept)."""
    target = ocp.args.StandardRestore(abstract(_non_empty(like)))
    with _reading(mngr, step, "state"):
        saved = mngr.restore(step, args=ocp.args.Composite(state=target))["state"]
    leaves, treedef = jax.tree_util.tree_flatten(like)
    return jax.tree_util.tree_unflatten(treedef, [saved.get(str(i), leaf) for i, leaf in enumerate(leaves)])


def restore_policy(mngr: ocp.CheckpointManager, step: int, like):
    """policy_of(states) [agents, ...], shaped like `like`, on this process's first device
    wherever the run was sharded: a sweep trained over eight GPUs evaluates on one."""
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    target = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=device), like)
    with _reading(mngr, step, "policy"):
        return mngr.restore(step, args=ocp.args.Composite(policy=ocp.args.StandardRestore(target)))["policy"]
