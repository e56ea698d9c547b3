"""Train REINFORCE on a gymnasium env: ``python -m experiments.train --config essay-cartpole``.

Every flag overrides the chosen preset. The run goes to ``<logdir>/<experiment>/<run>/``.
``--resume RUN_DIR [--epochs TOTAL]`` continues a stopped run in place, from its last checkpoint.
"""
from __future__ import annotations

import os
import sys

from blocs.commands import shell_path
from experiments.cli import stopping
from experiments.cli.arguments import (RUN_FAILED_EXIT, USAGE_EXIT, ArgumentParser, RunFailed, add_config_arguments,
                                      config_from_args, display_path, folder_name, folder_path)
from experiments.cli.stopping import StopSignals

PROG = "python -m experiments.train"

STOPPED = "stopped by {signal} before training started; nothing was trained"
"""What a stop before training says (once training runs, it stops after its last completed epoch)."""


EXAMPLES = """examples:
  {prog} --config essay-cartpole
      the essay's preset: REINFORCE with the reward-to-go on CartPole-v0, seed 0
  {prog} --config essay-cartpole --seed 1 --epochs 20 --run-name seed1
      the same preset on seed 1 for 20 epochs, into the run folder seed1
  {prog} --resume tb_logs/essay-cartpole/RUN --epochs 80
      continue a stopped run from its last checkpoint, up to 80 epochs in all"""
"""The epilog of ``train --help``: three commands a newcomer runs first, spelled as the command was typed."""


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Train REINFORCE (basic policy gradient) as a TF1 graph.",
                       epilog=EXAMPLES.format(prog=PROG))
    add_config_arguments(p)
    p.add_argument("--logdir", default="tb_logs", type=folder_path, metavar="DIR", help="log root (default: tb_logs)")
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

    from experiments.presets import get_preset

    if config.env_id == get_preset(preset).env_id:
        return config.name
    return f"{config.name}@{re.sub(r'[^A-Za-z0-9._-]+', '-', config.env_id)}"


def run_hparams(config) -> dict:
    """The run's HParams values (every config field but the preset name), so that TensorBoard's HParams
    dashboard compares any runs, not only those of a sweep."""
    from experiments.runs.hparams import config_hparams

    return {key: value for key, value in config_hparams(config).items() if key != "name"}


def tensorboard_command(logdir: str) -> str:
    """The command that serves ``logdir``: this environment's ``tensorboard`` script, or its module."""
    from blocs.commands import shell_path

    exe = os.path.join(os.path.dirname(sys.executable), "tensorboard")
    exe = shell_path(exe) if os.path.exists(exe) else f"{shell_path(sys.executable)} -m tensorboard.main"
    return f"{exe} --logdir {shell_path(logdir)} --host 127.0.0.1"


def resume_command(run_dir: str) -> str:
    """The exact command that continues ``run_dir``, with this interpreter (paths quoted for the shell)."""
    from blocs.commands import shell_path

    return f"{shell_path(sys.executable)} -m experiments.train --resume {shell_path(run_dir)}"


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

    watcher = runs.start_watcher(config)  # its rendering child starts while TensorFlow loads here
    try:
        trainer = runs.build_trainer(config)  # env id and spaces checked before TF loads
        try:
            if watcher is not None:
                watcher.wait_ready()  # an env that cannot render: one line, before the run folder exists
            run_dir = runs.create_run_dir(args.logdir, experiment_name(config, args.config),
                                          args.run_name or runs.default_run_name(config))
        except BaseException:
            trainer.close()
            raise
        with runs.RunLock(run_dir):  # from its first moment: a --resume of it is refused while it trains
            print(f"run folder: {display_path(run_dir)}")
            return train_run(trainer, run_dir, runs.of_run(run_dir, config), watcher=watcher)
    finally:
        if watcher is not None:
            watcher.close()  # closing again does nothing


def resume(args) -> int:
    """Continue ``args.resume`` in place: lock the folder, check everything, then restore, then append."""
    from experiments import runs

    run_dir = args.resume.rstrip("/") or args.resume
    config = runs.read_config(run_dir)
    total = config.epochs if args.epochs is None else args.epochs
    config.replace(epochs=total)  # validates --epochs before the folder is locked
    with runs.RunLock(run_dir):  # before anything is read for good: another writer would change it
        resumed = runs.resume_trainer(run_dir, config, total,
                                      announce=os.path.join(display_path(run_dir), runs.CONFIG_FILE))
        going = f"training to {total} epochs" if resumed.epochs_done < total else \
            f"all {total} epochs are trained: it films the episodes it owes"
        print(f"run folder: {display_path(run_dir)} (resumed after epoch {resumed.epochs_done - 1}, {going})")
        return train_run(resumed.trainer, run_dir, resumed.checkpoints, resumed=True)


def train_run(trainer, run_dir: str, checkpoints, resumed: bool = False, watcher=None) -> int:
    """Train ``trainer`` to its config's epochs into ``run_dir`` (whose lock the caller holds) with
    ``checkpoints``, the folder's store; report stops by signal, and raise :class:`RunFailed` for NaN/Inf stops
    and files that cannot be written (a full disk...), each saying what is kept and how to go on."""
    from blocs.errors import NumericsError, UserCodeError, WriteError, numerics_hint
    from experiments import runs
    from experiments.episodes.watch import RecordingFailed

    config = trainer.config
    shown = display_path(run_dir)
    reporting = runs.Reporting(hparams=run_hparams(config), trial_id=os.path.relpath(
        os.path.abspath(run_dir), os.path.dirname(os.path.dirname(os.path.abspath(run_dir)))))
    interrupted = False
    with StopSignals() as stop:  # held through the report too: a late signal cannot cut it short
        stop.armed = True
        try:
            interrupted = runs.train_in_folder(trainer, run_dir, checkpoints=checkpoints, resumed=resumed,
                                               should_stop=stop, reporting=reporting,
                                               watcher=watcher).interrupted
        except KeyboardInterrupt:  # a second signal, during the clean-up after training
            interrupted = True
        except NumericsError as exc:
            stop.armed = False
            raise RunFailed(f"{exc}; training stopped, {runs.after_numerics(checkpoints, exc, display_path)}; "
                            f"{numerics_hint(exc.tensor)}") from None
        except RecordingFailed as exc:
            stop.armed = False
            raise RunFailed(recording_failure(exc, config, checkpoints, run_dir, shown),
                            exit_code=USAGE_EXIT if exc.unwritable else RUN_FAILED_EXIT) from None
        except UserCodeError as exc:
            stop.armed = False
            raise RunFailed(f"{exc}; {user_failure_kept(checkpoints, shown, config.epochs)}") from None
        except (WriteError, OSError) as exc:
            stop.armed = False
            raise RunFailed(write_failure(exc, checkpoints, shown), exit_code=USAGE_EXIT) from None
        finally:
            stop.armed = False
        code = 0
        if interrupted:
            last = checkpoints.latest("last")
            saved = f"{last.epochs_done} completed epoch(s) are saved" if last is not None else "no epoch completed"
            print(f"\nstopped by {stop.name}: {saved} in {shown}", file=sys.stderr)
            if last is not None:
                print(f"resume with: {resume_command(shown)}", file=sys.stderr)
            code = stop.exit_code
        print_what_next(trainer, run_dir, shown)
        return code


def print_what_next(trainer, run_dir: str, shown: str) -> None:
    """The closing lines of a run: what it did, where it is, and the commands that look at it."""
    config = trainer.config
    print(f"trained {trainer.epoch} epochs, {trainer.env_steps} env steps in {trainer.train_seconds:.1f} s "
          f"of training time")
    print(f"run folder: {shown}")
    print(f"look at it: {tensorboard_command(os.path.dirname(shown))}")
    if config.record_every and trainer.epoch > 0:
        strip = os.path.join(shown, "film-strip.png")
        print(f"its recorded episodes: {os.path.join(shown, 'videos')} (all on one picture: "
              f"{tool_command('play', 'experiments.play')} {shell_path(shown)} --film-strip {shell_path(strip)})")
    if trainer.epoch > 0 and below_target(config, run_dir):
        print(f"diagnose it: {doctor_command(shown)}")


def below_target(config, run_dir: str) -> bool:
    """True when the run is a preset's with a learning target (on the preset's env) and ended below it."""
    from experiments.presets import PRESETS, TARGETS, epoch_reaching
    from experiments.runs.progress import read_rows

    preset = PRESETS.get(config.name)
    if config.name not in TARGETS or preset is None or preset.env_id != config.env_id:
        return False
    return epoch_reaching(read_rows(run_dir), TARGETS[config.name]) is None


def doctor_command(run_dir: str) -> str:
    """The doctor's command for ``run_dir``, with this environment's script."""
    return f"{tool_command('doctor', 'experiments.doctor')} {shell_path(run_dir)}"


def tool_command(tool: str, module: str) -> str:
    """This environment's ``reinforce-<tool>`` script, or ``python -m <module>`` with this interpreter."""
    exe = os.path.join(os.path.dirname(sys.executable), f"reinforce-{tool}")
    return shell_path(exe) if os.path.exists(exe) else f"{shell_path(sys.executable)} -m {module}"


def user_failure_kept(checkpoints, shown: str, epochs: int) -> str:
    """What a run stopped by the user's code keeps, and how to go on, as a clause."""
    last = checkpoints.latest("last")
    if last is None:
        return "training stopped, no epoch completed, so the run cannot be resumed: fix it, then start the run again"
    if last.epochs_done >= epochs:  # the env's close() after the last epoch: nothing is left to resume
        return f"after the run's last epoch: its {last.epochs_done} epoch(s) are complete and saved in {shown}"
    return (f"training stopped, {last.epochs_done} completed epoch(s) are saved in {shown}; fix it, then resume with: "
            f"{resume_command(shown)}")


def recording_failure(exc, config, checkpoints, run_dir: str, shown: str) -> str:
    """One line for a recording that failed (``exc`` a RecordingFailed): what failed, what is kept, the films
    not written (they are owed), and the command that makes them (and trains on)."""
    from agents.checkpoint_store import CheckpointError
    from experiments.episodes.owed import epochs_text, owed_epochs

    try:
        last = checkpoints.latest("last")
    except CheckpointError:
        last = None
    fix = "fix the disk (free space, a writable folder)" if isinstance(exc.cause, OSError) else "fix it"
    if last is None:
        return (f"{exc}; training stopped and no epoch completed, so the run cannot be resumed: {fix}, then start "
                f"it again")
    done = last.epochs_done >= config.epochs
    kept = "the training is kept" if done else \
        f"training stopped, {last.epochs_done} completed epoch(s) are saved in {shown}"
    owed = owed_epochs(run_dir, config, last.epochs_done, checkpoints.directory)
    films = f"the films of epoch(s) {epochs_text(owed)} were not written" if owed else "no film is owed"
    then = "make them" if done else ("make them and train on" if owed else "train on")
    return f"{exc}; {kept}; {films}: {fix}, then {then} with: {resume_command(shown)}"


def write_failure(exc: OSError, checkpoints, shown: str) -> str:
    """One line for a file training could not write: which and why, what is kept, and how to go on."""
    from agents.checkpoint_store import CheckpointError

    if isinstance(exc, OSError):
        where = f"cannot write {exc.filename}" if exc.filename else "cannot write the run's files"
        problem = f"{where}: {exc.strerror or exc}"
    else:
        problem = str(exc)
    try:
        last = checkpoints.latest("last")
    except CheckpointError:
        last = None
    if last is None:
        return (f"{problem}; training stopped and no checkpoint was written, so the run cannot be resumed: fix the "
                f"disk (free space, a writable folder), then start it again")
    return (f"{problem}; training stopped, the last complete checkpoint is {display_path(last.prefix)} (after "
            f"{last.epochs_done} epochs); fix the disk (free space, a writable folder), then resume with: "
            f"{resume_command(shown)}")


def entry(argv: list[str] | None = None) -> int:
    return stopping.entry(main, argv, PROG, STOPPED)


if __name__ == "__main__":
    sys.exit(entry())
