"""Shared command-line plumbing: one-line usage errors with exit code 2, never a traceback."""
from __future__ import annotations

import argparse
import os
import sys
from typing import Callable

from blocs.errors import UsageError

USAGE_EXIT = 2


class ArgumentParser(argparse.ArgumentParser):
    """argparse with its errors on one line (``<prog>: error: ...``) and exit code 2."""

    def error(self, message: str):
        self.exit(USAGE_EXIT, f"{self.prog}: error: {message} (see --help)\n")


def run_main(main: Callable[[list[str] | None], int], argv: list[str] | None = None, prog: str = "") -> int:
    """Call ``main``; a UsageError becomes one line on stderr and exit code 2."""
    try:
        return main(argv)
    except UsageError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return USAGE_EXIT
    except BrokenPipeError:
        # The reader of our output went away (e.g. `| head`): stop quietly, as shell tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


def int_list(text: str) -> tuple[int, ...]:
    """``"32,32"`` -> ``(32, 32)`` for argparse; an empty item (``64,``, ``,64``, ``64,,64``) is refused."""
    try:
        values = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers such as 32,32, got {text!r}") from None
    return values


def display_path(path: str) -> str:
    """``path`` relative to the working directory when it lies below it, absolute otherwise."""
    rel = os.path.relpath(path)
    return rel if not rel.startswith("..") else os.path.abspath(path)


def folder_name(text: str) -> str:
    from blocs.config import has_control_characters

    if not text or "/" in text or "\\" in text or text in (".", ".."):
        raise argparse.ArgumentTypeError(f"expected a plain folder name without '/', got {text!r}")
    if has_control_characters(text):
        raise argparse.ArgumentTypeError(f"expected a folder name without control characters (newline, tab, "
                                         f"ESC...), got {text!r}")
    return text


def folder_path(text: str) -> str:
    """A folder path for argparse (``--logdir``): not empty, no control characters."""
    from blocs.config import has_control_characters

    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder such as tb_logs, got an empty path")
    if has_control_characters(text):
        raise argparse.ArgumentTypeError(f"expected a folder path without control characters, got {text!r}")
    return text


def add_config_arguments(p: argparse.ArgumentParser, exclude: tuple[str, ...] = ()) -> None:
    """The flags every experiment command shares: a preset, then overrides of its fields.

    ``exclude`` names config fields (argparse dests) a command sets in its own way.
    """
    from experiments.configs import PRESETS

    p.add_argument("--config", default="essay-cartpole", metavar="NAME",
                   help=f"preset to start from: {', '.join(sorted(PRESETS))} (default: essay-cartpole)")
    flags = (
        ("--env", dict(dest="env_id", metavar="ID",
                       help="gymnasium env id, or package.module:EnvName-v0 to import your module first")),
        ("--epochs", dict(dest="epochs", type=int, metavar="N",
                          help="number of epochs (one batch, one update each)")),
        ("--batch-size", dict(dest="batch_size", type=int, metavar="STEPS",
                              help="minimum env steps per batch; complete trajectories only, so batches may "
                                   "overshoot")),
        ("--num-envs", dict(dest="num_envs", type=int, metavar="N", help="sub-environments of the vector env")),
        ("--seed", dict(dest="seed", type=int, metavar="S", help="seed of graph, env and sampling")),
        ("--lr", dict(dest="lr", type=float, metavar="X", help="Adam learning rate")),
        ("--gamma", dict(dest="gamma", type=float, metavar="X", help="discount factor in (0, 1]")),
        ("--hidden", dict(dest="hidden_sizes", type=int_list, metavar="32,32",
                          help="hidden layer sizes of the policy MLP, comma-separated")),
        ("--full-return", dict(dest="reward_to_go", action="store_false", default=None,
                               help="weight every step by the full trajectory return instead of the reward-to-go")),
        *estimator_flags(),
    )
    for flag, kwargs in flags:
        if kwargs["dest"] not in exclude:
            p.add_argument(flag, **kwargs)
    if "check_numerics" not in exclude:
        add_checks_argument(p)


def add_checks_argument(p: argparse.ArgumentParser) -> None:
    """``--no-checks``: turn off the assertions between blocs (see :mod:`blocs.checks`)."""
    from blocs.checks import ENV_VAR

    p.add_argument("--no-checks", dest="checks", action="store_false", default=True,
                   help=f"turn off the shape/dtype/mask/NaN assertions between blocs, for speed "
                        f"(also {ENV_VAR}=0 in the environment)")


def checks_from_args(args: argparse.Namespace) -> bool:
    """Whether checks run: not turned off by ``--no-checks`` nor by the environment variable."""
    from blocs.checks import active

    return active(getattr(args, "checks", True))


def estimator_flags() -> tuple:
    """Baseline, normalisation and value-fit flags, as (flag, argparse keywords) pairs."""
    from blocs.config import BASELINES

    return (
        ("--baseline", dict(dest="baseline", choices=BASELINES, metavar="NAME",
                            help="subtracted from the weights: none (default), mean (batch average), optimal "
                                 "(per parameter component, in the graph) or value (a learned V(s_t))")),
        ("--leave-one-out", dict(dest="baseline_leave_one_out", action="store_true", default=None,
                                 help="mean/optimal: each trajectory's baseline from the other trajectories only "
                                      "(unbiased)")),
        ("--normalize-advantages", dict(dest="normalize_advantages", action="store_true", default=None,
                                        help="rescale the weights to zero mean and unit std over the batch's real "
                                             "steps")),
        ("--value-hidden", dict(dest="value_hidden_sizes", type=int_list, metavar="64",
                                help="hidden layer sizes of the value MLP (baseline value), comma-separated")),
        ("--value-lr", dict(dest="value_lr", type=float, metavar="X", help="Adam learning rate of the value fit")),
        ("--value-iters", dict(dest="value_iters", type=int, metavar="N",
                               help="full-batch Adam steps of the value fit per epoch")),
    )


CONFIG_FLAG_FIELDS = ("env_id", "epochs", "batch_size", "num_envs", "seed", "lr", "gamma", "hidden_sizes",
                      "reward_to_go", "baseline", "baseline_leave_one_out", "normalize_advantages",
                      "value_hidden_sizes", "value_lr", "value_iters")
"""Config fields set by :func:`add_config_arguments` (argparse dest = field name)."""


def config_from_args(args: argparse.Namespace):
    """The preset named by ``--config`` with every given flag applied; validated (ConfigError otherwise)."""
    from experiments.configs import get_preset

    overrides = {key: getattr(args, key) for key in CONFIG_FLAG_FIELDS if getattr(args, key, None) is not None}
    if not checks_from_args(args):
        overrides["check_numerics"] = False
    return get_preset(args.config).replace(**overrides)
