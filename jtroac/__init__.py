"""jtroac: SAC, OAC and TROAC trained end to end on the accelerator over batched MuJoCo MJX envs.

The public API, imported on first use (so that `import jtroac` and the command lines' `--help`
start without JAX):

    config = jtroac.Config(env="hopper", total_steps=300_000, num_envs=16)   # validated
    agents = jtroac.make_agents(("sac", "oac", "troac"), seeds=5, delta=(5.0, 23.53))
    rows = jtroac.train_agents(config, agents, run_dir="runs/hopper", callbacks=[print])
    returns, epochs, _ = jtroac.evaluate_run("runs/hopper")

`jtroac.make_train(config)` is the pure program (init, the jitted epoch's parts) for a loop of
one's own; the building blocks (envs, networks, losses, learner, exploration, buffer, metrics)
are modules of the package.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Config": "config", "ConfigError": "config", "PRESETS": "config", "preset_config": "config",
    "ALGOS": "config", "ENVS": "config",
    "HParams": "hparams",
    "Agent": "sweep", "make_agents": "sweep", "largest_k": "sweep",
    "AgentState": "program", "Program": "program", "make_train": "program", "compile_epoch": "program",
    "train_agents": "loop", "EpochRecord": "loop", "Diverged": "loop",
    "ProgressLine": "progress",
    "RunDirError": "rundir", "RunWriter": "rundir", "read_run": "rundir", "read_config": "rundir",
    "config_of": "rundir", "learning_metrics": "rundir", "read_metrics": "rundir",
    "evaluate_run": "evaluate", "load_policies": "evaluate",
    "export_policy": "export", "render_policy": "render",
    "TensorBoardLog": "tensorboard",
}
_MODULES = ("brax_base", "buffer", "checkpoint", "cli", "config", "contact_frames", "dmc_envs", "envs", "evaluate",
            "exploration", "export", "gymnasium_envs", "hparams", "learner", "loop", "losses", "metrics", "networks",
            "normalizer", "plot", "program", "progress", "render", "rundir", "sharding", "statistics", "sweep",
            "tensorboard", "trust_region")

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f"jtroac.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    if name in _MODULES:
        return importlib.import_module(f"jtroac.{name}")
    raise AttributeError(f"module 'jtroac' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS) | set(_MODULES))
