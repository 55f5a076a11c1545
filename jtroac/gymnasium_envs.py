"""Gymnasium's MuJoCo locomotion tasks (v5), on MJX: the tasks the paper and published SAC curves use.

Each task loads the model file that the installed `gymnasium` package ships, with its own
options (integrator, solver, timestep), and follows Gymnasium's v5 code: frame skip,
observation (the x position excluded, and for Ant the y position, with its clipped contact
forces; velocities clipped where Gymnasium clips them), reward terms, healthy and termination
rules, and reset noise. The time limit (1000 steps) is jtroac's AutoReset, as Gymnasium's
TimeLimit wrapper. Their physics is traced with plane-capsule contacts framed as C MuJoCo frames
them (jtroac.contact_frames); what remains different is arithmetic: MJX computes in float32,
MuJoCo in float64 (tests/test_gymnasium_envs.py checks them step for step against Gymnasium's
own environments).

Not offered: Humanoid-v5, whose model asks for MuJoCo's PGS solver, which MJX lacks.
"""

from __future__ import annotations

import dataclasses
import os

import jax
import jax.numpy as jnp

from jtroac import contact_frames, warp_physics
from jtroac.brax_base import Env, State


# Gymnasium's v5 defaults, task by task (gymnasium/envs/mujoco/*_v5.py).
@dataclasses.dataclass(frozen=True)
class Task:
    xml: str
    frame_skip: int
    ctrl_cost_weight: float
    reset_noise_scale: float
    qvel_noise: str  # "uniform" or "normal" (scaled by reset_noise_scale)
    clip_qvel: float | None = None  # Hopper and Walker2d clip velocities in the observation
    healthy_reward: float = 0.0
    healthy_z: tuple[float, float] | None = None  # open intervals
    healthy_angle: tuple[float, float] | None = None
    healthy_state: tuple[float, float] | None = None  # Hopper: every entry of qpos[2:], qvel
    z_index: int = 1  # the torso's height in qpos
    closed_z: bool = False  # Ant's healthy_z range includes its ends, Hopper's and Walker2d's do not
    finite_state: bool = False  # Ant: unhealthy once qpos or qvel is not finite
    skipped_qpos: int = 1  # the positions left out of the observation: x, and for Ant also y
    contact_cost_weight: float = 0.0  # Ant: on cfrc_ext clipped to [-1, 1]
    contact_forces_observed: bool = False  # Ant: the same clipped cfrc_ext ends its observation
    # Ant's forward velocity is its torso body's, from xpos, which mj_step leaves one substep
    # behind qpos (kinematics run before the integration); the others' is qpos[0]'s.
    main_body: int | None = None


TASKS = {
    "Hopper-v5": Task("hopper.xml", 4, 1e-3, 5e-3, "uniform", clip_qvel=10.0, healthy_reward=1.0,
                      healthy_z=(0.7, float("inf")), healthy_angle=(-0.2, 0.2), healthy_state=(-100.0, 100.0)),
    "HalfCheetah-v5": Task("half_cheetah.xml", 5, 0.1, 0.1, "normal"),
    "Walker2d-v5": Task("walker2d_v5.xml", 4, 1e-3, 5e-3, "uniform", clip_qvel=10.0, healthy_reward=1.0,
                        healthy_z=(0.8, 2.0), healthy_angle=(-1.0, 1.0)),
    "Ant-v5": Task("ant.xml", 5, 0.5, 0.1, "normal", healthy_reward=1.0, healthy_z=(0.2, 1.0), z_index=2,
                   closed_z=True, finite_state=True, skipped_qpos=2, contact_cost_weight=5e-4,
                   contact_forces_observed=True, main_body=1),
}


def model_path(name: str) -> str:
    """The model file of the installed gymnasium package."""
    import gymnasium

    return os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", TASKS[name].xml)


def contact_forces(data) -> jax.Array:
    """Gymnasium's Ant contact_forces: cfrc_ext clipped to its contact_force_range (-1, 1)."""
    return jnp.clip(data._impl.cfrc_ext, -1.0, 1.0)  # MJX keeps it with its implementation's fields


class GymnasiumTask(Env):
    """One of TASKS as a Brax-style environment (reset / step on a State) over an MJX model."""

    def __init__(self, name: str, mj_model=None):
        import mujoco
        from mujoco import mjx

        self.name, self.task = name, TASKS[name]
        self.mj_model = mj_model if mj_model is not None else mujoco.MjModel.from_xml_path(model_path(name))
        self.sys = mjx.put_model(self.mj_model)
        self.warp_template = None  # MuJoCo Warp's data, once put_on_warp has run
        self.init_qpos = jnp.asarray(self.mj_model.qpos0, jnp.float32)
        self.dt = self.mj_model.opt.timestep * self.task.frame_skip

    def put_on_warp(self, worlds: int) -> "GymnasiumTask":
        """This task, in place, on MuJoCo Warp for calls of up to `worlds` worlds (jtroac.warp_physics):
        the same model and solver options (--physics fast's too)."""
        model = warp_physics.solver_model(self.mj_model, self.sys.opt)
        self.sys = warp_physics.warp_model(model)
        self.warp_template = warp_physics.data_template(model, worlds)
        return self

    def new_data(self):
        """Fresh MJX data of this task's implementation, inside a trace."""
        from mujoco import mjx

        return mjx.make_data(self.sys) if self.warp_template is None else warp_physics.traced_copy(self.warp_template)

    @property
    def observation_size(self) -> int:
        m, t = self.mj_model, self.task
        return m.nq - t.skipped_qpos + m.nv + (6 * (m.nbody - 1) if t.contact_forces_observed else 0)

    @property
    def action_size(self) -> int:
        return self.mj_model.nu

    @property
    def backend(self) -> str:
        return "mjx"

    def observe(self, data) -> jax.Array:
        """qpos without x (and y), qvel, clipped where Gymnasium clips it, and for Ant the external
        forces on each body but the world, clipped."""
        t = self.task
        qvel = data.qvel if t.clip_qvel is None else jnp.clip(data.qvel, -t.clip_qvel, t.clip_qvel)
        parts = [data.qpos[t.skipped_qpos:], qvel]
        if t.contact_forces_observed:
            parts.append(contact_forces(data)[1:].ravel())
        return jnp.concatenate(parts).astype(jnp.float32)

    def healthy(self, data) -> jax.Array:
        """Gymnasium's is_healthy: the torso's height in range, for Hopper and Walker2d its angle
        (qpos[2]) too, for Hopper every other entry of the state, for Ant a finite state."""
        t, qpos = self.task, data.qpos
        ok = jnp.bool_(True)
        if t.healthy_z is not None:
            z, (low, high) = qpos[t.z_index], t.healthy_z
            ok &= ((low <= z) & (z <= high)) if t.closed_z else ((low < z) & (z < high))
        if t.healthy_angle is not None:
            ok &= (t.healthy_angle[0] < qpos[2]) & (qpos[2] < t.healthy_angle[1])
        if t.healthy_state is not None:
            state = jnp.concatenate([qpos[2:], data.qvel])
            ok &= ((t.healthy_state[0] < state) & (state < t.healthy_state[1])).all()
        if t.finite_state:
            ok &= jnp.isfinite(qpos).all() & jnp.isfinite(data.qvel).all()
        return ok

    def state_from(self, qpos, qvel) -> State:
        """The state at (qpos, qvel), as Gymnasium's set_state leaves it (mj_forward)."""
        from mujoco import mjx

        qpos = jnp.asarray(qpos, jnp.float32)
        data = self.new_data().replace(qpos=qpos, qvel=jnp.asarray(qvel, jnp.float32))
        with contact_frames.as_in_mujoco():
            data = mjx.forward(self.sys, data)
        # MJX's kinematics write the free joint's quaternion back normalised; MuJoCo's leave qpos
        # as set, so Ant's first observation holds the quaternion with its reset noise.
        data = data.replace(qpos=qpos)
        zero = jnp.float32(0.0)
        return State(pipeline_state=data, obs=self.observe(data), reward=zero, done=zero)

    def reset(self, rng: jax.Array) -> State:
        t, m = self.task, self.mj_model
        k_qpos, k_qvel = jax.random.split(rng)
        s = t.reset_noise_scale
        qpos = self.init_qpos + jax.random.uniform(k_qpos, (m.nq,), minval=-s, maxval=s)
        if t.qvel_noise == "uniform":
            qvel = jax.random.uniform(k_qvel, (m.nv,), minval=-s, maxval=s)
        else:
            qvel = s * jax.random.normal(k_qvel, (m.nv,))
        return self.state_from(qpos, qvel)

    def step(self, state: State, action: jax.Array) -> State:
        from mujoco import mjx

        t = self.task
        before = state.pipeline_state
        data = before.replace(ctrl=action)
        with contact_frames.as_in_mujoco():
            data = jax.lax.fori_loop(0, t.frame_skip, lambda _, d: mjx.step(self.sys, d), data)
        if t.main_body is None:
            x_velocity = (data.qpos[0] - before.qpos[0]) / self.dt
        else:
            x_velocity = (data.xpos[t.main_body, 0] - before.xpos[t.main_body, 0]) / self.dt
        healthy = self.healthy(data)
        # Gymnasium's forward reward (weight 1), healthy reward and control cost
        reward = x_velocity + t.healthy_reward * healthy - t.ctrl_cost_weight * jnp.sum(action**2)
        if t.contact_cost_weight:
            data = mjx.rne_postconstraint(self.sys, data)  # as Gymnasium's step: cfrc_ext
            reward -= t.contact_cost_weight * jnp.sum(contact_forces(data) ** 2)
        terminated = ~healthy if t.healthy_z is not None else jnp.bool_(False)
        return state.replace(pipeline_state=data, obs=self.observe(data), reward=reward.astype(jnp.float32),
                             done=terminated.astype(jnp.float32))
