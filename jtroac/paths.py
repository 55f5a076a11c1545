"""Path checks shared by the trainer's CLI and jtroac.plot, which must not import JAX to start fast."""

from __future__ import annotations

import os


def file_in_the_way(out: str) -> str | None:
    """The file that `out`, a directory to create or write into, is or lies below; None if none."""
    existing = os.path.abspath(out)
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    return None if os.path.isdir(existing) else existing
