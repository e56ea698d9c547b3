"""``python -m experiments.doctor --probe``: the probe ladder from the command line - what is probed (a config
from the train flags, or parts as the bisect takes them), one line per rung as it finishes, and for the first
rung that fails the capability, the parts it implicates and the bisect command that localises it further."""
from __future__ import annotations

import dataclasses
import json
import shlex

from agents.reference.names import PART_NAMES
from blocs.envs import check_env
from blocs.errors import UsageError
from experiments.bisect_lab.engine import load_factory
from experiments.cli.arguments import display_path, flag_spellings
from experiments.doctor_lab import probes
from experiments.doctor_lab.probes import LADDER, Outcome, Probe

PROBE_FIELDS = ("lr", "gamma", "hidden_sizes", "activation", "reward_to_go", "log_std_init", "normalize_obs",
                "baseline", "baseline_leave_one_out", "normalize_advantages", "value_hidden_sizes", "value_lr",
                "value_iters", "entropy_coef", "check_numerics", "fast_paths", "env_id")
"""The train flags ``--probe`` honours: the hyperparameters, but the env, the batch and the seed, which each
rung sets itself (the env given is made once, for its module and spaces to be checked)."""
PARTS_FIELDS = ("lr", "gamma", "hidden_sizes", "check_numerics")
"""What the bisect's reference loop takes from the flags when parts are probed."""
BISECT = "python -m experiments.bisect"


@dataclasses.dataclass(frozen=True)
class Subject:
    """What the ladder trains: ``config``, and ``parts`` (None: the config in the project's Trainer)."""

    config: object
    parts: object
    part_flags: tuple
    """The ``--part``/``--inject`` flags as given, for the bisect command."""
    label: str


def subject(args, config) -> Subject:
    """The config and parts of ``--probe``'s flags; UsageError for parts or flags it cannot honour."""
    given = [f"--{name}" for name in ("part", "inject")]
    user_parts = dict(args.part)
    if len(user_parts) != len(args.part):
        raise UsageError("--part: a part is given twice")
    if not user_parts and args.inject is None:
        _check_env(config.env_id)
        return Subject(config, None, (), f"{config.name}'s configuration in the project's Trainer")
    other = [name for name in PROBE_FIELDS if name not in PARTS_FIELDS and name != "env_id"
             and getattr(args, name, None) is not None]
    if other:
        raise UsageError(f"with {' or '.join(given)} the ladder trains the bisect's reference loop, which takes "
                         f"only {', '.join(PARTS_FIELDS)} from the flags; drop "
                         f"{', '.join(flag_spellings(name)[0][0] for name in other)}")
    parts, flags = _parts(user_parts, args.inject)
    names = [name for name in PART_NAMES if name in dict(flags)]
    return Subject(config, parts, tuple(flags),
                   f"the project's parts with {', '.join(f'{n} {dict(flags)[n]}' for n in names)}, in the bisect's "
                   f"reference loop")


def _check_env(env_id: str) -> None:
    check_env(env_id)  # a plug-in env's module imports, its spaces are supported: else one line, now


def _parts(user_parts: dict, inject: str | None):
    from agents.reference import harness, project_parts
    from agents.reference.injected_bugs import BUGS
    chosen = dict(project_parts.parts(True))
    flags = []
    if inject is not None:
        if inject not in BUGS:
            raise UsageError(f"unknown bug {inject!r}; choose one of {', '.join(BUGS)}")
        if BUGS[inject].part in user_parts:
            raise UsageError(f"--inject {inject} breaks the {BUGS[inject].part} part, which --part replaces")
        chosen[BUGS[inject].part] = BUGS[inject].make(True)
        flags.append((BUGS[inject].part, f"--inject {inject}"))
    for name, spec in user_parts.items():
        chosen[name] = load_factory(spec)
        flags.append((name, f"--part {name}={spec}"))
    return harness.Parts(**chosen), flags


def rung_line(index: int, total: int, probe: Probe, outcomes: list[Outcome], seeds: tuple) -> str:
    cells = []
    for seed, outcome in zip(seeds, outcomes):
        state = f"pass@{outcome.epoch}" if outcome.passed else "error" if outcome.error else f"fail {outcome.best:.3g}"
        cells.append(f"seed {seed} {state:<10}")
    seconds = sum(o.seconds for o in outcomes)
    result = "PASS" if all(o.passed for o in outcomes) and len(outcomes) == len(seeds) else "FAIL"
    return f"[{index}/{total}] {probe.name:<16} {' '.join(cells)} {seconds:5.1f} s  {result}"


def bisect_command(probe: Probe, subject: Subject, seeds: tuple) -> str:
    """The bisect on the failing rung's env and budget, its parts in the order the rung suspects them."""
    config = subject.config
    words = [*BISECT.split(), "--env", probe.env_id, "--goal", f"{probe.goal:g}", "--window", str(probe.window),
             "--epochs", str(probe.epochs), "--batch-size", str(probe.batch_size), "--num-envs",
             str(probe.num_envs), "--lr", f"{config.lr:g}", "--hidden", ",".join(map(str, config.hidden_sizes)),
             "--gamma", f"{config.gamma:g}", "--seeds", ",".join(map(str, seeds))]
    if probe.parts:
        words += ["--order", ",".join(probe.parts)]
    for _, flag in subject.part_flags:
        words += flag.split(" ", 1)
    return " ".join(shlex.quote(word) for word in words)


def failure(probe: Probe, outcome: Outcome, seed: int, subject: Subject, seeds: tuple) -> dict:
    """The failed rung as the report gives it: capability, evidence, the parts it implicates, what to run."""
    if outcome.error:
        evidence = f"seed {seed} stopped at epoch {len(outcome.returns)}: {outcome.error}"
    else:
        evidence = (f"seed {seed}: best {probe.window}-epoch average return {outcome.best:.3g} in {probe.epochs} "
                    f"epochs of {probe.batch_size} steps; the goal is {probe.goal:g}, a random policy gets "
                    f"{probe.random:g}")
    if probe.parts:
        suggestion = f"localise it: {bisect_command(probe, subject, seeds)}"
        implicated = ", ".join(probe.parts)
    else:
        suggestion = ("the bisect's reference is categorical, so it cannot take a Gaussian head apart: check "
                      "blocs/policy.py's gaussian_policy (its log-probability of the action sampled, its log_std) "
                      "against a hand-computed normal density")
        implicated = "the Gaussian policy head (blocs/policy.py), not one of the bisect's parts"
    if subject.parts is None and probe.name == "reward-scale":
        suggestion = (f"the set-up, not a part: try --normalize-advantages or a baseline (it has --baseline "
                      f"{subject.config.baseline}); {suggestion}")
    return {"probe": probe.name, "capability": probe.capability, "implicates": implicated, "evidence": evidence,
            "suggestion": suggestion, "seed": seed, "best": outcome.best, "goal": probe.goal,
            "random": probe.random, "error": outcome.error}


def run(args, config, seeds: tuple, out) -> int:
    """The ladder, printed to ``out`` as it goes; 0 every rung passed, 1 one failed."""
    chosen = subject(args, config)
    rungs = [p for p in LADDER if chosen.parts is None or p.discrete]
    print(f"probe ladder: {chosen.label}; lr {config.lr:g}, hidden {','.join(map(str, config.hidden_sizes))}, "
          f"gamma {config.gamma:g}; seeds {','.join(map(str, seeds))}; each rung stops once its moving average "
          f"reaches its goal", file=out, flush=True)
    if chosen.parts is not None:
        print("(the continuous rung is left out: the reference's policy is categorical)", file=out)
    found, results = None, []
    for index, probe in enumerate(rungs, start=1):
        outcomes = []
        for seed in seeds:
            outcome = probes.train_config(probe, config, seed) if chosen.parts is None \
                else probes.train_parts(probe, chosen.parts, config, seed)
            outcomes.append(outcome)
            if not outcome.passed:
                found = failure(probe, outcome, seed, chosen, seeds)
                break
        print(rung_line(index, len(rungs), probe, outcomes, seeds), file=out, flush=True)
        results.append({"probe": probe.name, "passed": found is None, "seeds": [
            {"seed": s, "passed": o.passed, "epoch": o.epoch, "best": o.best, "seconds": o.seconds}
            for s, o in zip(seeds, outcomes)]})
        if found is not None:
            break
    if found is None:
        print(f"every rung passed: no capability the ladder probes is broken (the goals: {goals()})", file=out)
    else:
        print(f"failed: {found['probe']}: {found['capability']}", file=out)
        print(f"  evidence: {found['evidence']}", file=out)
        print(f"  implicates: {found['implicates']}", file=out)
        print(f"  do: {found['suggestion']}", file=out)
    if args.json:
        from agents.files import write_atomic

        write_atomic(args.json, json.dumps({"rungs": results, "failed": found}, indent=2) + "\n")
        print(f"wrote {display_path(args.json)}", file=out)
    return 0 if found is None else 1


def goals() -> str:
    return ", ".join(f"{p.name} {p.goal:g}" for p in LADDER)
