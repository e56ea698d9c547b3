"""Train REINFORCE on a gymnasium env: ``python -m experiments.train --config essay-cartpole``.

Every flag overrides the chosen preset. The run goes to ``<logdir>/<experiment>/<run>/``.
``--resume RUN_DIR [--epochs TOTAL]`` continues a stopped run in place, from its last checkpoint.
"""
from __future__ import annotations

import os
import shlex
import signal
import sys

from experiments.cli import ArgumentParser, add_config_arguments, config_from_args, display_path, folder_name, \
    run_main

PROG = "python -m experiments.train"

NUMERICS_EXIT = 3
"""Exit code when a NaN or Inf stopped training."""

STOP_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}
"""Exit codes after a stop by signal: 128 + the signal number, as a shell reports it."""

def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Train REINFORCE (basic policy gradient) as a TF1 graph.")
    add_config_arguments(p)
    p.add_argument("--logdir", default="tb_logs", metavar="DIR", help="log root (default: tb_logs)")
    p.add_argument("--run-name", type=folder_name, metavar="NAME",
                   help="run folder name (default: date-time and seed); never overwritten, a suffix is added")
    p.add_argument("--resume", metavar="RUN_DIR",
                   help="continue the run in RUN_DIR from its last checkpoint, appending to its logs; "
                        "--epochs TOTAL raises its number of epochs")
    return p


def experiment_name(config, preset: str) -> str:
    """The experiment folder of a run: the preset's name, or ``<preset>@<env>`` when ``--env`` replaced the
    preset's env, so such runs are not filed (and played, and plotted) as the preset's own."""
    import re

    from experiments.configs import get_preset

    if config.env_id == get_preset(preset).env_id:
        return config.name
    return f"{config.name}@{re.sub(r'[^A-Za-z0-9._-]+', '-', config.env_id)}"


def run_hparams(config) -> dict:
    """The run's HParams values (every config field but the preset name), so that TensorBoard's HParams
    dashboard compares any runs, not only those of a sweep."""
    from experiments.hparams import config_hparams

    return {key: value for key, value in config_hparams(config).items() if key != "name"}


def tensorboard_command(logdir: str) -> str:
    """The command that serves ``logdir``: this environment's ``tensorboard`` script, or its module."""
    exe = os.path.join(os.path.dirname(sys.executable), "tensorboard")
    exe = display_path(exe) if os.path.exists(exe) else f"{display_path(sys.executable)} -m tensorboard.main"
    return f"{exe} --logdir {logdir} --host 127.0.0.1"


def resume_command(run_dir: str) -> str:
    """The exact command that continues ``run_dir``, with this interpreter."""
    return f"{shlex.quote(display_path(sys.executable))} -m experiments.train --resume {shlex.quote(run_dir)}"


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

    given = parser.given_flags(args, allowed=("resume", "epochs"))
    if given:
        raise UsageError(f"--resume continues a run with its own config.json; only --epochs TOTAL may be given "
                         f"with it, not {', '.join(given)}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.resume is not None:
        check_resume_flags(parser, args)
        return resume(args)
    config = config_from_args(args)  # validates every field before anything is built

    from experiments import runs

    trainer = runs.build_trainer(config)  # env id and spaces checked before TF loads
    run_dir = runs.create_run_dir(args.logdir, experiment_name(config, args.config),
                                  args.run_name or runs.default_run_name(config))
    print(f"run folder: {display_path(run_dir)}")
    return train_run(trainer, run_dir)


def resume(args) -> int:
    """Continue ``args.resume`` in place: check everything first, then restore, then append."""
    from experiments import runs

    run_dir = args.resume.rstrip("/") or args.resume
    config = runs.read_config(run_dir)
    total = config.epochs if args.epochs is None else args.epochs
    resumed = config.replace(epochs=total)  # validates --epochs

    from agents.checkpoints import Checkpoints
    from blocs.errors import UsageError

    checkpoints = Checkpoints(os.path.join(run_dir, runs.CHECKPOINT_DIR), config.checkpoint_every,
                              config.keep_checkpoints)
    last = checkpoints.latest("last")
    if last is None:
        raise UsageError(f"{run_dir!r} has no checkpoint to resume from (checkpoints/last.json is missing)")
    if last.epochs_done >= total:
        raise UsageError(f"run {run_dir!r} has completed {last.epochs_done} of {total} epochs; pass --epochs TOTAL "
                         f"with TOTAL > {last.epochs_done} to train it further")
    trainer = runs.build_trainer(resumed)
    try:
        checkpoints.resume(trainer)
        lock = runs.RunLock(run_dir)
    except BaseException:
        trainer.close()
        raise
    try:
        if total != config.epochs:
            runs.write_config(run_dir, resumed)
        runs.keep_progress_rows(run_dir, last.epochs_done)
        print(f"run folder: {display_path(run_dir)} (resumed after epoch {last.epochs_done - 1}, "
              f"training to {total} epochs)")
        return train_run(trainer, run_dir, checkpoints=checkpoints, resumed=True)
    finally:
        lock.release()


def train_run(trainer, run_dir: str, checkpoints=None, resumed: bool = False) -> int:
    """Train ``trainer`` to its config's epochs into ``run_dir``; report stops by signal and NaN/Inf stops."""
    from agents.checkpoints import Checkpoints
    from blocs.errors import NumericsError
    from experiments import runs

    config = trainer.config
    shown = display_path(run_dir)
    if checkpoints is None:
        checkpoints = Checkpoints(os.path.join(run_dir, runs.CHECKPOINT_DIR), config.checkpoint_every,
                                  config.keep_checkpoints)
    stop = StopSignals()
    try:
        with stop:
            outcome = runs.train_in_folder(trainer, run_dir, checkpoints=checkpoints, resumed=resumed,
                                           should_stop=stop, hparams=run_hparams(config),
                                           trial_id=os.path.relpath(os.path.abspath(run_dir),
                                                                    os.path.dirname(os.path.dirname(
                                                                        os.path.abspath(run_dir)))))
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
    print(f"trained {trainer.epoch} epochs, {trainer.env_steps} env steps in {trainer.train_seconds:.1f} s "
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
