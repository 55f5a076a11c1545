"""Brax's environment interface (Env, State), which jtroac's tasks implement.

Imported without the two lines MJX prints when its optional Warp backend is not installed
("Failed to import warp", "Failed to import mujoco_warp"): without it jtroac runs MJX's JAX
implementation, and --physics-impl warp says in one line what to install (jtroac.warp_physics).
Anything else printed is passed on.
"""

from __future__ import annotations

import contextlib
import io


def _import_brax_base():
    """brax.envs.base, its import's Warp notice left out."""
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        from brax.envs import base
    for line in printed.getvalue().splitlines():
        if not line.startswith(("Failed to import warp", "Failed to import mujoco_warp")):
            print(line)
    return base


_brax_base = _import_brax_base()
Env, State = _brax_base.Env, _brax_base.State
