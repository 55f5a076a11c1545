"""Shared test setup: experiments/ on the import path (for the tests of bench.py and
reproduce.py), and one persistent compilation cache for the whole session, so that the tests
and CLI subprocesses that compile the same programs (those of a second or more: JAX's
threshold) compile each once."""

import atexit
import os
import shutil
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "experiments"))
# A fresh directory per session, removed at its end; set before jax is imported, and inherited
# by the subprocesses the tests start.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jtroac-test-jax-cache-")
    atexit.register(shutil.rmtree, os.environ["JAX_COMPILATION_CACHE_DIR"], True)
