"""Train REINFORCE on a gymnasium env: ``python -m experiments.train --config essay-cartpole``.

Every flag overrides the chosen preset. The run goes to ``<logdir>/<experiment>/<run>/``.
``--resume RUN_DIR [--epochs TOTAL]`` continues a stopped run in place, from its last checkpoint.
"""
from __future__ import annotations

import os
import signal
import sys

from experiments.cli import ArgumentParser, add_config_arguments, config_from_args, display_path, folder_name, \
    folder_path, run_main

PROG = "python -m experiments.train"

NUMERICS_EXIT = 3
"""Exit code when a NaN or Inf stopped training."""

STOP_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}
"""Exit codes after a stop by signal: 128 + the signal number, as a shell reports it."""

TRAIN_FLAG_FIELDS = ("checkpoint_every", "keep_checkpoints")
"""Config fields set by flags of this command only (argparse dest = field name)."""


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Train REINFORCE (basic policy gradient) as a TF1 graph.")
    add_config_arguments(p)
    p.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, metavar="K",
                   help="save the 'last' checkpoint every K epochs (default 1; always after the last one and at a stop)")
    p.add_argument("--keep-checkpoints", dest="keep_checkpoints", type=int, metavar="N",
                   help="how many 'last' and how many 'best' checkpoints to keep (default 2)")
    p.add_argument("--logdir", default="tb_logs", type=folder_path, metavar="DIR", help="log root (default: tb_logs)")
    p.add_argument("--run-name", type=folder_name, metavar="NAME",
                   help="run folder name (default: date-time and seed); never overwritten, a suffix is added")
    p.add_argument("--resume", metavar="RUN_DIR",
                   help="continue the run in RUN_DIR from its last checkpoint, appending to its logs; "
                        "--epochs TOTAL raises its number of epochs")
    return p


def tensorboard_command(logdir: str) -> str:
    """The command that serves ``logdir``: this environment's ``tensorboard`` script, or its module."""
    from experiments.commands import shell_path

    exe = os.path.join(os.path.dirname(sys.executable), "tensorboard")
    exe = shell_path(exe) if os.path.exists(exe) else f"{shell_path(sys.executable)} -m tensorboard.main"
    return f"{exe} --logdir {shell_path(logdir)} --host 127.0.0.1"


def resume_command(run_dir: str) -> str:
    """The exact command that continues ``run_dir``, with this interpreter (paths quoted for the shell)."""
    from experiments.commands import shell_path

    return f"{shell_path(sys.executable)} -m experiments.train --resume {shell_path(run_dir)}"


class StopSignals:
    """While active, SIGINT and SIGTERM ask training to stop after the last completed epoch; a second one
    stops at once (KeyboardInterrupt). Called with no argument, it answers whether a stop was asked."""

    def __init__(self):
        self.signum: int | None = None
        self._previous = {}

    def _handle(self, signum, frame) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def __call__(self) -> bool:
        return self.signum is not None

    def __enter__(self) -> "StopSignals":
        for signum in STOP_EXIT:
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else "SIGINT"

    @property
    def exit_code(self) -> int:
        return STOP_EXIT.get(self.signum, 130)


def check_resume_flags(parser: ArgumentParser, args) -> None:
    """With --resume the run's own config.json rules: only --epochs may be given."""
    from blocs.errors import UsageError

    given = []
    for action in parser._actions:
        if action.dest in ("help", "resume", "epochs") or not action.option_strings:
            continue
        if getattr(args, action.dest) != action.default:
            given.append(action.option_strings[0])
    if given:
        raise UsageError(f"--resume continues a run with its own config.json; only --epochs TOTAL may be given "
                         f"with it, not {', '.join(given)}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.resume is not None:
        check_resume_flags(parser, args)
        return resume(args)
    overrides = {key: getattr(args, key) for key in TRAIN_FLAG_FIELDS if getattr(args, key) is not None}
    config = config_from_args(args).replace(**overrides)  # validates every field before anything is built

    from experiments import runs

    agent = runs.build_agent(config)  # env id and spaces checked before TF loads
    run_dir = runs.create_run_dir(args.logdir, config.name, args.run_name or runs.default_run_name(config))
    with runs.RunLock(run_dir):  # from its first moment: a --resume of it is refused while it trains
        print(f"run folder: {display_path(run_dir)}")
        return train_run(agent, run_dir)


def resume(args) -> int:
    """Continue ``args.resume`` in place: lock the folder, check everything, then restore, then append."""
    from experiments import runs

    run_dir = args.resume.rstrip("/") or args.resume
    config = runs.read_config(run_dir)
    total = config.epochs if args.epochs is None else args.epochs
    resumed = config.replace(epochs=total)  # validates --epochs
    with runs.RunLock(run_dir):  # before anything is read for good: another writer would change it
        return _resume_locked(run_dir, config, resumed, total)


def _resume_locked(run_dir: str, config, resumed, total: int) -> int:
    from agents.checkpoints import Checkpoints, check_config
    from blocs.errors import UsageError
    from blocs.logger import PROGRESS_COLUMNS
    from experiments import runs

    checkpoints = Checkpoints(os.path.join(run_dir, runs.CHECKPOINT_DIR), config.checkpoint_every,
                              config.keep_checkpoints)
    last = checkpoints.latest("last")
    if last is None:
        raise UsageError(f"{run_dir!r} has no checkpoint to resume from (checkpoints/last.json is missing)")
    if last.epochs_done >= total:
        raise UsageError(f"run {run_dir!r} has completed {last.epochs_done} of {total} epochs; pass --epochs TOTAL "
                         f"with TOTAL > {last.epochs_done} to train it further")
    check_config(last, config.to_dict(), os.path.join(run_dir, runs.CONFIG_FILE))
    runs.check_progress(run_dir, last.epochs_done, last.env_steps, PROGRESS_COLUMNS)
    agent = runs.build_agent(resumed)
    try:
        checkpoints.resume(agent)
    except BaseException:
        agent.close()
        raise
    if total != config.epochs:
        runs.write_config(run_dir, resumed)
    runs.keep_progress_rows(run_dir, last.epochs_done)
    checkpoints.remove_stale()
    print(f"run folder: {display_path(run_dir)} (resumed after epoch {last.epochs_done - 1}, "
          f"training to {total} epochs)")
    return train_run(agent, run_dir, checkpoints=checkpoints, resumed=True)


def train_run(agent, run_dir: str, checkpoints=None, resumed: bool = False) -> int:
    """Train ``agent`` to its config's epochs into ``run_dir``; report stops by signal and NaN/Inf stops."""
    from agents.checkpoints import Checkpoints
    from blocs.errors import NumericsError
    from experiments import runs

    config = agent.config
    shown = display_path(run_dir)
    if checkpoints is None:
        checkpoints = Checkpoints(os.path.join(run_dir, runs.CHECKPOINT_DIR), config.checkpoint_every,
                                  config.keep_checkpoints)
    stop = StopSignals()
    try:
        with stop:
            outcome = runs.train_in_folder(agent, run_dir, checkpoints=checkpoints, resumed=resumed,
                                           should_stop=stop)
    except NumericsError as exc:
        last = checkpoints.latest("last")
        kept = (f"the last good checkpoint is {display_path(last.prefix)} (after {last.epochs_done} epochs)"
                if last is not None else "no checkpoint was saved yet")
        print(f"{PROG}: error: {exc}; training stopped, {kept}; lower --lr or check the env's rewards",
              file=sys.stderr)
        return NUMERICS_EXIT
    code = 0
    if outcome.interrupted:
        last = checkpoints.latest("last")
        saved = f"{last.epochs_done} completed epoch(s) are saved" if last is not None else "no epoch completed"
        print(f"\nstopped by {stop.name}: {saved} in {shown}", file=sys.stderr)
        print(f"resume with: {resume_command(shown)}", file=sys.stderr)
        code = stop.exit_code
    print(f"trained {agent.epoch} epochs, {agent.env_steps} env steps in {agent.train_seconds:.1f} s "
          f"of training time")
    print(f"run folder: {shown}")
    print(f"look at it: {tensorboard_command(os.path.dirname(shown))}")
    return code


def entry(argv: list[str] | None = None) -> int:
    try:
        return run_main(main, argv, prog=PROG)
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted before training started", file=sys.stderr)
        return STOP_EXIT[signal.SIGINT]


if __name__ == "__main__":
    sys.exit(entry())
