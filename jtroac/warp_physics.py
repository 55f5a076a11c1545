"""MuJoCo Warp physics (--physics-impl warp): a task's MJX model stepped by MJX's warp implementation.

The model and its solver options are the task's own either way: the MjModel, carrying the
options the task sets on its MJX model (Brax's ant sets its own, --physics fast others), goes to
`mjx.put_model(..., impl="warp")`; only the implementation of the same physics changes. Two
things of MuJoCo Warp reach a trainer:

- It keeps one contact buffer for all the worlds of one call (every env of every agent, stepped
  together), sized for a single world unless told. `data_template` sizes it for the run's
  largest call, or contacts past it would be lost (the worlds part from a lone world's).
- Those shared fields have no world axis under vmap, so a reset keeps them from the stepped state
  (mjx.Data.where does; jtroac.envs.select uses it), and the agents' sharding leaves them
  replicated (`is_shared`).

Refused in one line (`unavailable`): where warp-lang is not installed, and on more than one
device (MJX's warp calls are not partitioned over devices).
"""

from __future__ import annotations

import copy
import sys

import jax
import jax.numpy as jnp
import numpy as np

from jtroac.config import check

# The solver options a task may set on its MJX model apart from its MuJoCo model (Brax's ant does).
SOLVER_OPTIONS = ("timestep", "solver", "iterations", "ls_iterations", "integrator", "disableflags", "cone",
                  "tolerance", "ls_tolerance", "impratio")
INSTALL = 'pip install "jtroac[warp]"'


def unavailable() -> str | None:
    """Why MJX's warp implementation cannot run here (one line), or None."""
    from mujoco.mjx import warp as mjx_warp

    if not mjx_warp.WARP_INSTALLED:
        return f"--physics-impl warp needs warp-lang (MuJoCo Warp's kernels), which is not installed: {INSTALL}"
    quiet(mjx_warp.warp)  # before warp initialises, which it announces in eight lines
    if jax.device_count() > 1:
        return (f"--physics-impl warp runs on one device and jax sees {jax.device_count()}: MJX's warp calls are not "
                "partitioned over devices; choose one (e.g. CUDA_VISIBLE_DEVICES=0) or --physics-impl jax")
    return None


def solver_model(mj_model, opt):
    """A copy of `mj_model` carrying the solver options `opt` of an MJX model built from it, so that
    either implementation, built from the copy, runs the physics the task defines."""
    model = copy.copy(mj_model)
    for name in SOLVER_OPTIONS:
        setattr(model.opt, name, np.asarray(getattr(opt, name)).item())
    return model


def warp_model(model):
    """The MJX model of `model` (an MjModel) on MuJoCo Warp. Warp prints a warning whenever a solve
    stops at its iteration limit; Brax's tasks set theirs low on purpose (hopper 4, ant 1), and MJX's
    jax implementation stops there without a word, so those two warnings are off. Those of lost
    contacts or constraints stay on."""
    from mujoco import mjx
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    mx = mjx.put_model(model, impl="warp")
    options = mx.opt._impl
    quiet_limits = options.warn_overflow & ~(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    return mx.replace(opt=mx.opt.replace(_impl=options.replace(warn_overflow=int(quiet_limits))))


def data_template(model, worlds: int):
    """One world's MuJoCo Warp data, its shared contact buffer sized for `worlds` worlds stepped in one
    call: at batch 256 hopper's worlds overflowed one world's 48 contacts and lost some."""
    from mujoco import mjx

    one_world = int(mjx.make_data(model, impl="warp")._impl.naconmax)
    return mjx.make_data(model, impl="warp", naconmax=worlds * one_world)


def traced_copy(template):
    """The template's arrays built inside the trace: a uniform array (the contact buffer is one, of
    naconmax entries) as a broadcast of its one value, so the program holds no large constants."""

    def rebuild(x):
        if isinstance(x, (jax.Array, np.ndarray)) and x.size > 1:
            values = np.asarray(x)
            if (values == values.flat[0]).all():
                return jnp.full(values.shape, values.flat[0], values.dtype)
        return x

    return jax.tree_util.tree_map(rebuild, template)


def quiet(warp):
    """Warp's messages down to its warnings: else it prints a line per kernel module it loads."""
    warp.config.quiet = True  # warp-lang 1.18
    if hasattr(warp, "LOG_WARNING"):  # later versions ask for a log level
        warp.config.log_level = warp.LOG_WARNING


def is_shared(path) -> bool:
    """Whether a leaf's path (jax.tree_util) ends in a field MuJoCo Warp shares among all worlds."""
    types = sys.modules.get("mujoco.mjx.warp.types")
    if types is None or len(path) < 2:
        return False
    *_, parent, field = path
    return getattr(parent, "name", None) == "_impl" and getattr(field, "name", None) in types.DATA_NON_VMAP


def check_runs(impl: str = "warp"):
    """A ConfigError (one line) where `impl` is warp and warp cannot run here."""
    error = unavailable() if impl == "warp" else None
    check(error is None, error)


class BraxPipeline:
    """Brax's MJX pipeline (brax.mjx.pipeline: init and step building a brax.mjx.base.State) on a
    warp model, each state started from the template rather than mjx.make_data inside the trace."""

    def __init__(self, template):
        self.template = template

    def init(self, sys_, q, qd, act=None, ctrl=None, unused_debug=False):
        from mujoco import mjx

        data = traced_copy(self.template).replace(qpos=q, qvel=qd)
        if act is not None:
            data = data.replace(act=act)
        if ctrl is not None:
            data = data.replace(ctrl=ctrl)
        data = mjx.forward(sys_, data)
        from brax.mjx.base import State

        return State(q=data.qpos, qd=data.qvel, **self._frames(sys_, data), **dict(data.__dict__, contact=None))

    def step(self, sys_, state, act, unused_debug=False):
        from mujoco import mjx

        data = mjx.step(sys_, state.replace(ctrl=act))
        return data.replace(q=data.qpos, qd=data.qvel, **self._frames(sys_, data))

    @staticmethod
    def _frames(sys_, data) -> dict:
        """Brax's link frames and velocities, as brax.mjx.pipeline computes them."""
        from brax.base import Motion, Transform

        x = Transform(pos=data.xpos[1:], rot=data.xquat[1:])
        cvel = Motion(vel=data.cvel[1:, 3:], ang=data.cvel[1:, :3])
        offset = Transform.create(pos=data.xpos[1:, :] - data.subtree_com[sys_.body_rootid[1:]])
        return {"x": x, "xd": offset.vmap().do(cvel)}


def put_brax_env(env, worlds: int):
    """A Brax MJX task, in place, on MuJoCo Warp for calls of up to `worlds` worlds."""
    model = solver_model(env.sys.mj_model, env.sys.opt)
    env.sys = env.sys.replace(**warp_model(model).__dict__)
    env._pipeline = BraxPipeline(data_template(model, worlds))
    return env
