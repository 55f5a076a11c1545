"""--physics fast sets Brax's own MJX ant solver settings; brax leaves the env as Brax defines it."""

import mujoco
import pytest

from jtroac.envs import make_env


@pytest.fixture(scope="module")
def hoppers():
    return make_env("hopper", "brax"), make_env("hopper", "fast")


def test_fast_physics_uses_newton_one_iteration_four_line_search_steps_no_euler_damping(hoppers):
    default, fast = hoppers
    assert int(fast.sys.opt.solver) == int(mujoco.mjtSolver.mjSOL_NEWTON)
    assert int(fast.sys.opt.iterations) == 1
    assert int(fast.sys.opt.ls_iterations) == 4
    assert int(fast.sys.opt.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    assert int(default.sys.opt.iterations) > 1
    assert not int(default.sys.opt.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)


def test_fast_physics_keeps_the_task(hoppers):
    default, fast = hoppers
    assert fast.action_size == default.action_size
    assert float(fast.sys.opt.timestep) == float(default.sys.opt.timestep)
