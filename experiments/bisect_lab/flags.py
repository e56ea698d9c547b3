"""The bisect's flags: its parser, the learning check they choose, and the checks of what cannot run, shared
by ``python -m experiments.bisect`` and the measurement that chose the check
(:mod:`experiments.bisect_lab.calibrate`)."""
from __future__ import annotations

import argparse
import math
import os

from agents.reference.names import PART_NAMES, REFERENCE_FIELDS
from blocs.config import SEED_LIMIT
from blocs.criterion import WINDOW
from blocs.errors import UsageError
from experiments.cli.arguments import ArgumentParser, add_config_arguments, int_list
from experiments.bisect_lab import engine, limits
from experiments.bisect_lab.criteria import CHECKS, DEFAULT_CHECK, FLOOR_FIELDS
from experiments.bisect_lab.plan import part_assignment

PROG = "python -m experiments.bisect"


def bug_list() -> str:
    from agents.reference.injected_bugs import BUGS
    width = max(len(name) for name in BUGS)
    return "\n".join(f"{name:<{width}}  {bug.part:<10}  {bug.summary}" for name, bug in BUGS.items())



def name_list(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in PART_NAMES]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown part(s) {', '.join(unknown)}; parts: {', '.join(PART_NAMES)}")
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"a part is listed twice in {text!r}")
    if not names:
        raise argparse.ArgumentTypeError("expected at least one part")
    return names


def build_parser(prog: str = PROG) -> ArgumentParser:
    p = ArgumentParser(prog=prog, description=(
        "The essay's debugging procedure: run a plain reference REINFORCE as an integration test, then insert "
        "parts into it (cumulatively, or one at a time) until the test fails; the last part inserted is the "
        "suspect."))
    p.add_argument("--check", choices=tuple(CHECKS), default=None,
                   help="the learning check's budget and criterion: " + "; ".join(
                       f"{name}, {check.summary}" for name, check in CHECKS.items())
                   + f" (default: {DEFAULT_CHECK}; see docs/debugging.md)")
    p.add_argument("--seeds", type=int_list, default=None, metavar="0,1,2",
                   help="seeds; every one must pass (default: the check's, 0,1,2)")
    p.add_argument("--goal", type=float, metavar="R",
                   help="the moving average of the batch mean return must reach this (default: the check's, or "
                        "the --config preset's learning target; 195 for both checks)")
    p.add_argument("--window", type=int, metavar="N",
                   help=f"epochs in the moving average (default: the check's or the preset's target's, {WINDOW})")
    p.add_argument("--order", type=name_list, default=PART_NAMES, metavar="PARTS",
                   help=f"parts to insert, in order (default: {','.join(PART_NAMES)})")
    p.add_argument("--one-at-a-time", action="store_true",
                   help="try each part alone in the reference instead of inserting them cumulatively")
    p.add_argument("--part", type=part_assignment, action="append", default=[], metavar="NAME=module:factory",
                   help="use your own implementation of a part (repeatable); see agents/reference/parts.py for the "
                        "signatures")
    p.add_argument("--inject", metavar="BUG", help="insert a known-broken project part; --inject list lists them")
    p.add_argument("--exercise", type=part_assignment, metavar="PART=module:function",
                   help="check your solution of an exercise (docs/exercises/<part>.py): its contract, then the part "
                        "alone in the reference on every seed")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="parallel processes (default: the number of seeds, at most the number of CPUs)")
    p.add_argument("--time-limit", type=float, default=limits.DEFAULT_TIME_LIMIT, metavar="SECONDS",
                   help=limits.FLAG_HELP)
    add_config_arguments(p, only=REFERENCE_FIELDS + ("check_numerics",))
    p.set_defaults(config=None)  # not given: the --check's settings
    from experiments.presets import PRESETS

    for action in p._actions:
        if action.dest == "config":
            action.help = (f"start from this preset and its learning target instead of a --check's settings: "
                           f"{', '.join(sorted(PRESETS))} (default: none, the --check's)")
    return p


def learning_check(args):
    """(the check's settings as a preset with its changes, its criterion, its seeds) from ``--check`` and
    ``--config``; UsageError when both are given."""
    from blocs.criterion import Criterion
    from experiments.presets import TARGETS, get_preset

    if args.config is not None:
        if args.check is not None:
            raise UsageError(f"--check {args.check} and --config {args.config}: choose one (a preset brings its "
                             f"own budget and learning target)")
        return get_preset(args.config), TARGETS[args.config].criterion, CHECKS[DEFAULT_CHECK].seeds
    check = CHECKS[args.check or DEFAULT_CHECK]
    return (get_preset(check.preset).replace(**check.changes), Criterion(check.goal, check.window, check.floors),
            check.seeds)


def settings_from_args(args):
    """The reference's settings: the ``--config`` preset with the flags given, and its target's criterion
    (``--goal``, ``--window`` override it); UsageError if the preset is not the reference's algorithm."""
    from agents.reference.settings import ALGORITHM, Settings
    from blocs.criterion import Criterion
    from experiments.cli.arguments import config_from_run

    base, target, _ = learning_check(args)
    config = config_from_run(base, args)
    other = [f"{name}={getattr(config, name)!r}" for name, value in ALGORITHM.items() if getattr(config, name) != value]
    if other:
        raise UsageError(f"preset {args.config!r} has {', '.join(other)}, which the reference (plain REINFORCE with "
                         f"reward-to-go, a tanh MLP, no baseline) has no part for; choose another --config")
    goal = target.goal if args.goal is None else args.goal
    window = target.window if args.window is None else args.window
    if not math.isfinite(goal):
        raise UsageError(f"invalid --goal {goal}: must be finite")
    if window < 1:
        raise UsageError(f"invalid --window {window}: must be >= 1")
    if config.epochs < window:
        raise UsageError(f"invalid --epochs {config.epochs}: must be >= {window} (the criterion's window)")
    same = window == target.window and all(getattr(config, name) == getattr(base, name) for name in FLOOR_FIELDS)
    return Settings.from_config(config, Criterion(goal, window, target.floors if same else ()))


def default_settings():
    """The settings of ``python -m experiments.bisect`` without flags (the default --check)."""
    return settings_from_args(build_parser().parse_args([]))


def essay_settings():
    """The settings of ``python -m experiments.bisect --check essay``."""
    return settings_from_args(build_parser().parse_args(["--check", "essay"]))


def planned_workers(args) -> int:
    """The worker processes: ``--workers``, or one per seed, at most one per CPU."""
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"invalid --workers {args.workers}: must be >= 1")
    seeds = args.seeds if args.seeds is not None else learning_check(args)[2]
    return args.workers or max(1, min(len(seeds), os.cpu_count() or 1))


def checked_args(args, pool) -> tuple:
    """(seeds, the reference's settings, part -> module:factory) from the flags; UsageError for what cannot run.
    A user's module is imported in a worker of ``pool`` (the runs'), never in this process. Of the project's
    code, only ``--inject``'s bugs (graph code) import TensorFlow here: an exercise's flags are checked without."""
    bugs = _bugs(args.inject)
    seeds = tuple(args.seeds) if args.seeds is not None else learning_check(args)[2]
    if not seeds or min(seeds) < 0 or max(seeds) >= SEED_LIMIT or len(set(seeds)) != len(seeds):
        raise UsageError(f"--seeds: expected distinct seeds >= 0 and < 2**63, "
                         f"got {','.join(map(str, seeds)) or 'none'}")
    settings = settings_from_args(args)
    if not 0 < args.time_limit <= limits.MAX_TIME_LIMIT:
        raise UsageError(f"invalid --time-limit {args.time_limit:.12g}: must be > 0 and at most "
                         f"{limits.MAX_TIME_LIMIT:,.0f} seconds")
    user_parts = dict(args.part)
    if len(user_parts) != len(args.part):
        raise UsageError("--part: a part is given twice")
    if args.inject is not None and bugs[args.inject].part in user_parts:
        raise UsageError(f"--inject {args.inject} breaks the {bugs[args.inject].part} part, which --part replaces")
    from blocs.envs import check_env

    import gymnasium as gym

    with limits.limited(args.time_limit, f"making the env {settings.env_id!r}", "the env"):
        _, action_space = check_env(settings.env_id)  # an unknown id, an unsupported space, a failing reset: now
    if not isinstance(action_space, gym.spaces.Discrete):
        raise UsageError(f"{settings.env_id}: action space {action_space} is not supported by the bisect; its "
                         f"reference is the essay's categorical policy, for Discrete action spaces")
    if args.exercise is not None and (user_parts or args.inject is not None or args.one_at_a_time
                                      or args.order != PART_NAMES):
        raise UsageError("--exercise checks one part alone: it cannot be combined with --part, --inject, --order "
                         "or --one-at-a-time")
    for spec in user_parts.values():  # fails now, on one line, rather than in every run
        thread_errors = engine.imported(pool, spec, args.time_limit)
        if thread_errors:
            raise UsageError(f"a thread that module {spec.partition(':')[0]!r} started at import raised "
                             f"{thread_errors[0]}; what a part's threads raise is the part's failure")
    return seeds, settings, user_parts


def _bugs(inject: str | None) -> dict:
    """The known bugs of ``--inject`` (none when it is not given: they import TensorFlow); UsageError for an
    unknown one."""
    if inject is None:
        return {}
    from agents.reference.injected_bugs import BUGS

    if inject not in BUGS:
        raise UsageError(f"unknown bug {inject!r}; choose one of {', '.join(BUGS)} (or list)")
    return BUGS
