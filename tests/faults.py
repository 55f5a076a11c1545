"""Runs `python -m jtroac.train ARGS` with one fault injected, for tests/test_faults.py.

    python tests/faults.py SPEC ARGS...

SPEC is `save:M:K:SIG` (the signal at the K-th file operation that Python makes during the M-th
checkpoint save: a folder made, a file opened for writing, a rename or a removal), or
`epoch:M:SIG` (the signal while the M-th epoch's training steps run). SIG is `kill` (SIGKILL)
or `int` (SIGINT, as Ctrl-C). `count` as SPEC prints the number of file operations of each save
to stderr instead (`save N: K operations`).
"""

from __future__ import annotations

import builtins
import os
import shutil
import signal
import sys
import threading

SIGNALS = {"kill": signal.SIGKILL, "int": signal.SIGINT}


def main(spec: str, argv: list[str]) -> int:
    from jtroac import checkpoint, loop, program
    from jtroac.train import main as train_main

    kind, *where = spec.split(":")
    saves = {"index": 0, "ops": 0, "inside": False}

    def fire(sig: str):
        os.kill(os.getpid(), SIGNALS[sig])

    if kind in ("save", "count"):
        def counted(function):
            def wrapper(*args, **kwargs):
                if saves["inside"] and (function is not builtins.open or _writes(args, kwargs)):
                    saves["ops"] += 1
                    if kind == "save" and saves["index"] == int(where[0]) and saves["ops"] == int(where[1]):
                        fire(where[2])
                return function(*args, **kwargs)
            return wrapper

        for module, name in ((os, "mkdir"), (os, "rename"), (os, "replace"), (os, "remove"), (os, "unlink"),
                             (os, "rmdir"), (shutil, "rmtree"), (builtins, "open")):
            setattr(module, name, counted(getattr(module, name)))
        save = checkpoint.save

        def watched_save(*args, **kwargs):
            saves["index"] += 1
            saves["ops"], saves["inside"] = 0, True
            try:
                return save(*args, **kwargs)
            finally:
                saves["inside"] = False
                if kind == "count":
                    print(f"save {saves['index']}: {saves['ops']} operations", file=sys.stderr, flush=True)

        checkpoint.save = watched_save
    elif kind == "epoch":
        compile_epoch = program.compile_epoch
        calls = {"n": 0}

        def faulty_compile(*args, **kwargs):
            compiled = compile_epoch(*args, **kwargs)
            train_steps = compiled.train_steps

            def faulty_steps(*a, **k):
                calls["n"] += 1
                if calls["n"] == int(where[0]):  # from another thread, while the steps run
                    threading.Timer(0.0, fire, args=(where[1],)).start()
                return train_steps(*a, **k)

            return compiled._replace(train_steps=faulty_steps)

        loop.compile_epoch = faulty_compile
    else:
        raise SystemExit(f"unknown fault {spec!r}")
    return train_main(argv)


def _writes(args, kwargs) -> bool:
    mode = kwargs.get("mode", args[1] if len(args) > 1 else "r")
    return isinstance(mode, str) and any(c in mode for c in "wax+")


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1], sys.argv[2:]))
