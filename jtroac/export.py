"""Export a trained policy: python -m jtroac.export RUN_DIR [--agent NAME] --format onnx|jax --out FILE.

Writes one agent's deterministic policy, action = tanh(mu(observation)), from the run's latest
checkpoint, as a file that runs without jtroac: an ONNX model (onnxruntime and the like) or a
serialized jax.export artefact (jax.export.deserialize(...).call(observation)). Both take a batch
of float32 observations [batch, observation size], the batch size left open, and return actions
[batch, action size] in [-1, 1]. A run trained with --normalize-observations has its saved
observation statistics built in as constants: the exported policy takes raw observations.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import os
import sys
from typing import NamedTuple, Optional

import tyro

from jtroac.cli import parse_options
from jtroac.config import ConfigError, check

FORMATS = ("onnx", "jax")
# The exported functions' names for their input and output (ONNX's graph names them; a
# jax.export artefact has positional arguments only, so there they are the messages' words).
INPUT_NAME, OUTPUT_NAME = "observation", "action"
BATCH = "B"  # the name of the open batch dimension in the ONNX model's input and output
# A jax.export artefact runs only on the platforms it was lowered for: lowering needs no device,
# so a policy exported on a CPU also runs on an NVIDIA GPU, and one exported on a GPU on a CPU.
JAX_PLATFORMS = ("cpu", "cuda")


@dataclasses.dataclass
class Args:
    """Write one agent's deterministic policy tanh(mu) as an ONNX model or a jax.export artefact."""

    run_dir: tyro.conf.Positional[str]
    """A run directory written by python -m jtroac.train."""
    out: str
    """The file to write (its directories are created)."""
    format: str = "onnx"
    """onnx (for onnxruntime and other ONNX runtimes) or jax (a serialized jax.export artefact)."""
    agent: Optional[str] = None
    """The agent to export, by its name in the run (e.g. sac-seed0); needed when the run has several."""


class Exported(NamedTuple):
    path: str  # the file written
    format: str  # one of FORMATS
    agent: str  # the agent's name in the run
    epochs: int  # of the checkpoint exported
    observation_size: int
    action_size: int


def export_policy(run_dir: str, out: str, format: str = "onnx", agent: str | None = None) -> str:
    """Writes `agent`'s deterministic policy tanh(mu) from the run's latest checkpoint to `out` as
    an ONNX model (format "onnx") or a serialized jax.export artefact ("jax"), observations
    [batch, observation size] float32 in, actions [batch, action size] out, the run's observation
    normalisation built in. `agent` may be None when the run has one. Returns the path written;
    a ConfigError (one line) for an option that does not fit the run or a run that cannot be read."""
    return write_policy(run_dir, out, format, agent).path


def write_policy(run_dir: str, out: str, format: str = "onnx", agent: str | None = None) -> Exported:
    """export_policy, with what was written described (for the command line's message)."""
    import jax

    from jtroac.evaluate import deterministic_actor, load_policies
    from jtroac.rundir import agent_index, read_config

    check(format in FORMATS, f"--format must be one of {', '.join(FORMATS)}, got {format!r}")
    # an optional extra: it pins orbax-checkpoint below what jtroac needs otherwise. Looked for
    # before the policy loads.
    check(format != "onnx" or importlib.util.find_spec("jax2onnx") is not None,
          '--format onnx needs jax2onnx: pip install "jtroac[export]"')
    check_out(out)
    # The agent is checked against config.json before the checkpoint is read: a wrong name
    # should not wait for the policies to load.
    saved = read_config(run_dir, option="RUN_DIR")
    index = agent_index(saved, agent, run_dir)
    config, _, program, policy, epochs = load_policies(run_dir, saved)
    params, obs_stats = jax.tree_util.tree_map(lambda x: x[index], (policy["actor"], policy["obs_stats"]))
    # The parameters and statistics are bound, not arguments: they become constants of the
    # exported function, whose one input is the observation.
    act = functools.partial(deterministic_actor(program, config), params, obs_stats)
    sizes = program.env.observation_size, program.env.action_size
    serialized = to_onnx_bytes(act, sizes[0]) if format == "onnx" else to_jax_bytes(act, sizes[0])
    write_file(out, serialized)
    return Exported(out, format, saved["agents"][index]["name"], epochs, *sizes)


def to_onnx_bytes(act, observation_size: int) -> bytes:
    from jax2onnx import to_onnx

    # A string dimension is symbolic in jax2onnx: the model takes any batch size.
    model = to_onnx(act, [(BATCH, observation_size)], model_name="jtroac_policy",
                    input_names=[INPUT_NAME], output_names=[OUTPUT_NAME])
    return model.SerializeToString()


def to_jax_bytes(act, observation_size: int) -> bytes:
    import jax
    import jax.numpy as jnp

    batch = jax.export.symbolic_shape(f"b, {observation_size}")
    observation = jax.ShapeDtypeStruct(batch, jnp.float32)
    return jax.export.export(jax.jit(act), platforms=JAX_PLATFORMS)(observation).serialize()


def check_out(out: str):
    """Refuses an --out that cannot be a file before the export's work, not after it."""
    from jtroac.rundir import check_not_below_a_file

    check(isinstance(out, (str, os.PathLike)) and str(out).strip() != "", f"--out must name the file to write, got {out!r}")
    check(not os.path.isdir(out), f"--out {out}: is a directory; name the file to write")
    check_not_below_a_file(out)


def write_file(out: str, data: bytes):
    """`data` into `out`, whole or not at all (a failed export leaves no half-written file)."""
    from jtroac.rundir import cause, write_atomically

    try:
        if os.path.dirname(out):
            os.makedirs(os.path.dirname(out), exist_ok=True)
        write_atomically(out, lambda f: f.write(data), binary=True)
    except OSError as error:
        if os.path.isfile(out + ".tmp"):  # written, but not renamed over `out` (a directory, say)
            os.remove(out + ".tmp")
        raise ConfigError(f"--out {out}: cannot be written ({cause(error)})") from None


def main(argv=None) -> int:
    try:
        args = parse_options(Args, argv, "python -m jtroac.export")
        written = write_policy(args.run_dir, args.out, args.format, args.agent)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {written.path}: {written.format} policy of agent {written.agent} (epoch {written.epochs} of "
          f"{args.run_dir}), {INPUT_NAME} float32 [batch, {written.observation_size}] -> "
          f"{OUTPUT_NAME} float32 [batch, {written.action_size}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
