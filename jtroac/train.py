"""python -m jtroac.train: parse the options, run the host loop, map its outcome to an exit code.

Exit codes: 0 finished (or nothing left to train), 3 stopped at --time-limit with epochs left,
2 an option or the run directory refused, 1 values stopped being finite or a file could not be
written, 130 Ctrl-C, 143 SIGTERM.
"""

from __future__ import annotations

import dataclasses
import signal
import sys

from jtroac import cli
from jtroac.config import ConfigError


def what_next(out: str, finished: bool) -> str:
    """The closing lines of a run: where it wrote, and the commands that evaluate, plot and continue it."""
    from jtroac.rundir import latest_checkpoint

    kept = latest_checkpoint(out)
    lines = [f"wrote {out}", f"  plot:     python -m jtroac.plot {out}"]
    if kept:
        lines.insert(1, f"  evaluate: python -m jtroac.evaluate {out}")
    if kept and kept[1]:
        more = "--steps N (more than now) " if finished else ""
        lines.append(f"  continue: python -m jtroac.train --resume {out} {more}".rstrip())
    return "\n".join(lines)


def main(argv=None) -> int:
    try:
        args = cli.parse(argv)
        out = cli.out_dir(args)
        from jtroac import loop, rundir, sharding, warp_physics

        agents = cli.agents(args)
        config = cli.config(args, agents)
        warp_physics.check_runs(config.physics_impl)
        loop.check_options(args.checkpoint_every, cli.time_limit_s(args), args.checkpoint_buffer)
        rundir.check_not_in_use(out, "--resume" if args.resume else "--out")
        rundir.check_run_dir(out, config, agents, resume=bool(args.resume))
        rundir.check_writable(out, "--resume" if args.resume else "--out")
        sharding.check_one_out(given=args.out is not None or args.resume is not None)
        sharding.initialize_distributed()
        sharding.agent_sharding(len(agents))
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"{len(agents)} agent(s) on {args.env}, {args.steps} steps each, writing {out}", flush=True)

    def log(line):
        print(line, flush=True)

    callbacks = cli.callbacks(args, out, log, config.total_steps)
    try:
        rows = loop.train_agents(
            config,
            agents,
            run_dir=out,
            callbacks=callbacks,
            log=log,
            checkpoint_every=args.checkpoint_every,
            checkpoint_buffer=args.checkpoint_buffer,
            resume=bool(args.resume),
            extra={"args": dataclasses.asdict(args)},
            time_limit_s=cli.time_limit_s(args),
        )
    except KeyboardInterrupt as interrupt:  # loop.Interrupted, or a Ctrl-C before the loop took signals
        signum = getattr(interrupt, "signum", signal.SIGINT)
        how = "stopped by SIGTERM" if signum == signal.SIGTERM else "interrupted (Ctrl-C)"
        after = getattr(interrupt, "after_epoch", None)
        when = f" after epoch {after}" if after is not None else ""
        print(f"error: {how}{when}; {loop.what_is_kept(out)}", file=sys.stderr)
        return 143 if signum == signal.SIGTERM else 130
    except ConfigError as error:  # a run directory that cannot continue: refused like a bad option
        print(f"error: {error}", file=sys.stderr)
        return 2
    except (loop.Diverged, loop.WriteFailed) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    finished = not rows or rows[-1]["epoch"] + 1 == config.num_epochs
    import jax

    if rows and jax.process_index() == 0:  # the first host writes the run directory
        print(what_next(out, finished), flush=True)
    # Stopped at its time limit before its last epoch: 3, as reproduce.py, so a script can go on.
    return 0 if finished else 3


if __name__ == "__main__":
    try:
        code = main()
    except KeyboardInterrupt:  # in the imports or checks, before training began: nothing to keep
        print("error: interrupted (Ctrl-C) before training began", file=sys.stderr)
        code = 130
    raise SystemExit(code)
