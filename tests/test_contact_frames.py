"""A capsule steeper than 60 degrees on a plane: its contacts framed as C MuJoCo frames them."""

import math

import jax
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from jtroac import contact_frames  # noqa: E402

ELEVATION = 70.0  # degrees above the floor: MJX 3.17's own plane_capsule falls back past 60


def capsule_on_a_plane():
    e = math.radians(ELEVATION)
    half = 0.2
    # the lower end touches the floor (radius 0.05, 1 mm in)
    z = half * math.sin(e) + 0.05 - 0.001
    return mujoco.MjModel.from_xml_string(f"""
    <mujoco><worldbody>
      <geom type="plane" size="5 5 0.1"/>
      <body pos="0 0 {z}" euler="0 {90 - ELEVATION} 0"><freejoint/>
        <geom type="capsule" size="0.05 {half}"/></body>
    </worldbody></mujoco>""")


def test_the_tangent_runs_along_the_capsule_projected_on_the_plane_as_in_mujoco():
    from mujoco import mjx

    model = capsule_on_a_plane()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert data.ncon == 1
    ours = mjx.put_model(model)
    with contact_frames.as_in_mujoco():
        contact = jax.jit(mjx.forward)(ours, mjx.put_data(model, data))._impl.contact
    touching = np.asarray(contact.dist) < 0
    assert touching.sum() == 1
    frame = np.asarray(contact.frame)[touching][0]
    # by hand: normal +z; the axis (cos 70, 0, sin 70) projected on the floor is +x; then z x x = +y
    np.testing.assert_allclose(frame, [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-6)
    np.testing.assert_allclose(frame, data.contact.frame[0].reshape(3, 3), atol=1e-6)


def test_outside_a_gymnasium_tasks_physics_mjx_keeps_its_own_collider():
    own = contact_frames.collision_driver._COLLISION_FUNC[contact_frames.PLANE_CAPSULE]
    with pytest.raises(RuntimeError):
        with contact_frames.as_in_mujoco():
            assert contact_frames.collision_driver._COLLISION_FUNC[contact_frames.PLANE_CAPSULE] is not own
            raise RuntimeError("a failure while tracing")
    assert contact_frames.collision_driver._COLLISION_FUNC[contact_frames.PLANE_CAPSULE] is own
