"""The gradient-variance lab: ``python -m experiments.variance``.

Trains a policy for K epochs (or not: K = 0), freezes it, draws M independent batches from it, and computes
every estimator's policy-gradient vector on the same batch (a paired comparison). For each estimator it
reports the mean gradient norm, the total variance (trace of the covariance over the M batches) and its
ratio to the ``full`` estimator, whether its mean differs from ``full``'s (paired differences with their
standard errors), and the cosine between the mean gradients. Files: ``variance.csv``, ``variance.json``,
``variance.png`` and TensorBoard scalars (one run per estimator) in ``--out``.

Every gradient here is the essay's estimate (1/N) sum_i sum_t grad log pi(a_t|s_t) w_it over the N
trajectories of a batch; training divides by the number of steps instead, a positive per-batch scale.
The lab itself is :mod:`experiments.variance_lab`; this module is the command.
"""
from __future__ import annotations

import os
import signal
import sys
import tempfile
from typing import Sequence

from blocs.config import HYPERPARAMETERS
from blocs.errors import UsageError
from experiments import runs
from experiments.cli import stopping
from experiments.cli.arguments import (ArgumentParser, add_config_arguments, config_from_args, display_path, int_list,
                                       run_failures)
from experiments.variance_lab.estimators import DEFAULT_ESTIMATORS, parse_estimators
from experiments.variance_lab.lab import GradientLab, measure_at
from experiments.variance_lab.output import format_table, write_results

PROG = "python -m experiments.variance"
DEFAULT_TRAIN_EPOCHS = (0, 10)
DEFAULT_BATCHES = 300
DEFAULT_VALUE_WARMUP = 5
MIN_BATCHES_FOR_NORMAL = 30
"""Below this many batches the normal approximation of the z-scores is rough; the lab says so."""



def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Measure the variance and bias of policy-gradient estimators on "
                                              "the same batches from a frozen policy.")
    # The lab trains for --train-epochs and writes no run folder: of the config, it honours what decides the numbers.
    add_config_arguments(p, only=HYPERPARAMETERS)
    p.add_argument("--train-epochs", type=int_list, default=DEFAULT_TRAIN_EPOCHS, metavar="K[,K...]",
                   help="epochs of training before freezing the policy; several values measure at each "
                        "(training continues between them); default: 0,10")
    p.add_argument("--batches", type=int, default=DEFAULT_BATCHES, metavar="M",
                   help=f"independent batches drawn from the frozen policy (default: {DEFAULT_BATCHES})")
    p.add_argument("--estimators", default=DEFAULT_ESTIMATORS, metavar="LIST",
                   help="comma-separated: full or rtg, optionally +mean, +mean-loo, +optimal, +optimal-loo or "
                        "+value; full (the reference) is always measured; default: " + DEFAULT_ESTIMATORS)
    p.add_argument("--value-warmup", type=int, default=DEFAULT_VALUE_WARMUP, metavar="W",
                   help="batches the value net is fitted on before the measured ones (default: "
                        f"{DEFAULT_VALUE_WARMUP}); it is then fitted on each batch after its gradients")
    p.add_argument("--out", metavar="DIR", help="output folder (default: tb_logs/variance/<date-time>-seed<S>); "
                                                "must not already hold a lab's results")
    return p


def check_args(args) -> None:
    if not args.train_epochs or any(k < 0 for k in args.train_epochs) or list(args.train_epochs) != sorted(
            set(args.train_epochs)):
        raise UsageError(f"invalid --train-epochs {','.join(map(str, args.train_epochs))}: "
                         "must be increasing integers >= 0, e.g. 0,10")
    if args.batches < 2:
        raise UsageError(f"invalid --batches {args.batches}: must be >= 2 (a variance needs two batches)")
    if args.value_warmup < 0:
        raise UsageError(f"invalid --value-warmup {args.value_warmup}: must be >= 0")


def output_dir(args, config) -> str:
    """Make the output folder; only once the results are there to write, so a stopped lab leaves none."""
    if args.out is None:
        return runs.create_run_dir("tb_logs", "variance", runs.default_run_name(config))
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create --out folder {args.out!r}: {exc.strerror}") from None
    return args.out


def check_out(out: str | None) -> None:
    """Refuse, before any work, an ``--out`` that cannot become a folder (under a file, a read-only place)."""
    folder = os.path.abspath(out if out is not None else "tb_logs")
    while not os.path.exists(folder):
        folder = os.path.dirname(folder)
    if not os.path.isdir(folder):
        raise UsageError(f"cannot create --out folder {out!r}: {folder!r} is a file")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise UsageError(f"cannot create --out folder {out!r}: {folder!r} is not writable ({exc.strerror})") \
            from None


def print_k(k: int, picked: Sequence[dict], uses_value: bool) -> None:
    """The table of one K, with the frozen policy's return, the batch size in trajectories and the value fit."""
    first = picked[0]
    print(f"\nK = {k}: frozen policy's batch mean return {first['return_mean']:.1f}, "
          f"{first['trajectories_mean']:.1f} trajectories per batch (1/N = {1 / first['trajectories_mean']:.2%})"
          + (f", value net explained variance {first['value_explained_variance']:.3f}" if uses_value else ""))
    print(f"bias checked against {first['bias_reference']} (the exactly unbiased estimator of lowest "
          f"variance); * = baseline estimated from the same batch")
    print(format_table(picked), flush=True)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    check_args(args)
    estimators = parse_estimators(args.estimators)
    config = config_from_args(args).replace(name="variance")
    if args.out is not None and os.path.exists(os.path.join(args.out, "variance.csv")):
        raise UsageError(f"{args.out!r} already holds variance.csv; choose another --out")

    from agents.trainer import Trainer
    from blocs.envs import make_vector_env

    check_out(args.out)
    with stopping.StopSignals() as stop:  # a stop is polled between batches and epochs, never raised inside them
        stop.armed = True  # a second signal stops at once
        env = make_vector_env(config.env_id, config.num_envs)
        trainer = Trainer(config, env=env)
        try:
            trainer.first_reset()  # an env whose reset fails: one line before anything is measured
        except BaseException:
            trainer.close()
            raise
        print(f"measuring {', '.join(e.name for e in estimators)} on {config.env_id}; the results are written at "
              f"the end", flush=True)
        rows, lab = measure(args, config, trainer, estimators, stop)  # a stop ends it in entry()'s one line
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # the results are written whole (a few seconds)
    try:
        out_dir = output_dir(args, config)
        command = " ".join([PROG] + (sys.argv[1:] if argv is None else list(argv)))
        write_results(out_dir, command, args, config, estimators, rows)
    finally:
        signal.signal(signal.SIGINT, previous)
    report(args, rows, lab, estimators, out_dir)
    return 0


def measure(args, config, trainer, estimators, stop: stopping.StopSignals) -> tuple[list, GradientLab]:
    """Train to each ``--train-epochs`` value and measure the estimators there; the rows and the lab. A stop
    asked through ``stop`` raises between two epochs or two batches (KeyboardInterrupt, or Stopped); a NaN/Inf
    stop or the user's code (an env, a baseline) failing once the lab has started raises RunFailed."""
    rows = []
    try:
        lab = GradientLab(trainer.agent, estimators)  # a plug-in's build() or start() failing: exit 2
        with run_failures("the lab stopped"):  # a NaN/Inf or the user's code failing from here on: exit 3
            for k in args.train_epochs:
                stop.raise_if_asked()
                if k > trainer.epoch:
                    trained = trainer.train(epochs=k, should_stop=stop)
                    stop.raise_if_asked()
                    print(f"trained to epoch {k}: batch mean return {trained[-1]['return_mean']:.1f}")
                picked = measure_at(lab, trainer, k, args.batches, args.value_warmup, config.seed,
                                    stop.raise_if_asked)
                rows += picked
                print_k(k, picked, lab.uses_value)  # as soon as it is measured, before training to the next K
        stop.raise_if_asked()
    finally:
        trainer.close()
    return rows, lab


def report(args, rows, lab, estimators, out_dir) -> None:
    if args.batches < MIN_BATCHES_FOR_NORMAL:
        print(f"note: with fewer than {MIN_BATCHES_FOR_NORMAL} batches the z-scores' normal approximation is rough")
    print(f"\nwrote {', '.join(['variance.csv', 'variance.json', 'variance.png'])} and TensorBoard runs to "
          f"{display_path(out_dir)}")


def entry(argv: list[str] | None = None) -> int:
    """The command, with Ctrl-C before the results are written ending it in one line (exit 130)."""
    return stopping.entry(main, argv, PROG, "interrupted; nothing was written")


if __name__ == "__main__":
    sys.exit(entry())
