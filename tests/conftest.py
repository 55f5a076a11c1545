"""Shared test setup: experiments/ on the import path (for the tests of bench.py and
reproduce.py); XLA's CPU optimisations lowered; one persistent compilation cache for the whole
test run, so that the tests and CLI subprocesses that compile the same programs (those of a
second or more: JAX's threshold) compile each once, shared by pytest-xdist's workers; and the
MJX smoke runs started with the test run, their tests last."""

import atexit
import importlib.metadata
import os
import pathlib
import shutil
import signal
import sys
import tempfile

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "experiments"))
# XLA's CPU backend optimisations lowered, unless XLA_FLAGS is set: compiling dominates the
# suite's tiny programs, and this cuts the whole suite by about a third on two cores (the
# pendulum learning test, whose run time dominates, compiles with them on again through
# train(..., compiler_options=...)). Set before jax is imported, and inherited by the
# subprocesses the tests start.
FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
# jaxlib 0.10's CPU backend can still emit its fusions the older way, which costs about 40 %
# less CPU time to compile here (the hopper smoke run: 105 s against 178 s) and gives the same
# numbers in the runs compared. jaxlib 0.11 removed the flag, and XLA aborts on a flag it does
# not know, so it is given only to older versions.
if tuple(int(part) for part in importlib.metadata.version("jaxlib").split(".")[:2]) < (0, 11):
    FAST_COMPILE += " --xla_cpu_use_fusion_emitters=false"
os.environ.setdefault("XLA_FLAGS", FAST_COMPILE)
# A fresh directory per test run, removed at its end; set before jax is imported, and inherited
# by the subprocesses the tests start.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jtroac-test-jax-cache-")
    atexit.register(shutil.rmtree, os.environ["JAX_COMPILATION_CACHE_DIR"], True)

SMOKE_FILE = "test_mjx_smoke.py"
# Where the MJX smoke runs write: one directory for the controller and every pytest-xdist worker
# (they inherit the variable), removed by the process that made it.
SMOKE_DIR_VAR = "JTROAC_TEST_MJX_DIR"
if SMOKE_DIR_VAR not in os.environ:
    os.environ[SMOKE_DIR_VAR] = tempfile.mkdtemp(prefix="jtroac-test-mjx-")
    atexit.register(shutil.rmtree, os.environ[SMOKE_DIR_VAR], True)
smoke_runs = []  # the processes this process started


def start_smoke_runs(test_ids):
    """Starts the MJX smoke runs, once, if any of their tests is among `test_ids`. Called where
    the tests to run are first known and the test run lasts longest: after collection without
    xdist, and in xdist's controller (not a worker) when a worker has collected."""
    if smoke_runs or not any(SMOKE_FILE in test_id for test_id in test_ids):
        return
    import test_mjx_smoke  # tests/ is on the path: this file's directory

    smoke_runs.extend(test_mjx_smoke.start_runs(pathlib.Path(os.environ[SMOKE_DIR_VAR])))


def pytest_collection_modifyitems(items):
    # The MJX smoke tests only wait for training processes started with the test run (below):
    # last, they let those minutes of MJX compilation overlap every other test.
    items.sort(key=lambda item: item.path.name == SMOKE_FILE)  # a stable sort keeps the rest in order


def is_xdist_worker(config) -> bool:
    return hasattr(config, "workerinput")


def pytest_collection_finish(session):
    if not is_xdist_worker(session.config):  # xdist's workers leave the runs to its controller
        start_smoke_runs([item.nodeid for item in session.items])


@pytest.hookimpl(optionalhook=True)  # a hook of pytest-xdist's: unknown without it
def pytest_xdist_node_collection_finished(node, ids):
    start_smoke_runs(ids)


def pytest_sessionfinish(session):
    if is_xdist_worker(session.config):
        return
    for process in smoke_runs:  # still running only if the test run stopped early
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
