"""Plane-capsule contact frames as C MuJoCo builds them, for the Gymnasium tasks on MJX.

A contact's frame orients its friction pyramid (MuJoCo's default cone), so two frames with the
same normal give different friction forces. C MuJoCo takes a plane-capsule contact's first
tangent along the capsule's axis projected onto the plane, whatever the capsule's tilt
(mjc_PlaneCapsule, then mju_makeFrame). MJX 3.17's plane_capsule instead falls back to a fixed
axis once that projection is shorter than 0.5, that is for a capsule steeper than 60 degrees:
Ant's lower legs, most of the time they touch the floor. That alone made MJX's Ant-v5 steps part
from MuJoCo's by up to 1.2 in a joint velocity within one step.

`as_in_mujoco()` swaps this collider into MJX's table while a Gymnasium task's physics is traced,
so the compiled step keeps it and the Brax tasks keep MJX's own.
"""

from __future__ import annotations

import contextlib

import jax.numpy as jnp

import jtroac.brax_base  # noqa: F401  (imports MJX first, without its notice that Warp is missing)
from mujoco.mjx._src import collision_driver, collision_primitive, math
from mujoco.mjx._src.types import GeomType

PLANE_CAPSULE = (GeomType.PLANE, GeomType.CAPSULE)


@collision_primitive.collider(ncon=2)
def plane_capsule(plane, cap):
    """Two contacts, one at each end of the capsule, framed as C MuJoCo frames them."""
    n, axis = plane.mat[:, 2], cap.mat[:, 2]
    tangent, length = math.normalize_with_norm(axis - n * jnp.dot(n, axis))
    # Only a capsule standing exactly on the normal leaves no tangent; any orthonormal one will do.
    tangent = jnp.where(length < 1e-6, math.orthogonals(n)[0], tangent)
    frame = jnp.array([[n, tangent, jnp.cross(n, tangent)]])
    segment = axis * cap.size[1]
    contacts = []
    for end in (segment, -segment):
        dist, pos = collision_primitive._plane_sphere(n, plane.pos, cap.pos + end, cap.size[0])
        contacts.append((dist[None], pos[None], frame))
    return tuple(jnp.concatenate(parts) for parts in zip(*contacts))


@contextlib.contextmanager
def as_in_mujoco():
    """MJX collides planes with capsules as C MuJoCo does while the body runs (at trace time)."""
    table = collision_driver._COLLISION_FUNC
    mjx_own = table[PLANE_CAPSULE]
    table[PLANE_CAPSULE] = plane_capsule
    try:
        yield
    finally:
        table[PLANE_CAPSULE] = mjx_own
