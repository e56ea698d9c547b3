"""Where the time goes: ``python -m experiments.benchmark [--num-envs 1,16,25,32,64] [--json OUT.json]``.

Measures, in one process and back to back, for each sub-env count:

- (a)  the ceiling: the vector env stepping with random actions, no policy;
- (a') the acting ceiling: one in-graph ``sample_action`` call plus one vector step, nothing recorded;
- (b)  the collector with the policy: complete trajectories, padded batches, no learning;
- (c)  end-to-end training: sampling, weights, one update and all logging, per epoch;

and once:

- (d)  the one-``sess.run``-per-single-env-step design (one env, Python lists), written out in
  :mod:`experiments.benchmark_lab.single_step` with the same graph pieces and hyperparameters, as the usual TF1
  REINFORCE loop does it;
- the scaling of (c) with the batch size at each sub-env count, and the preset's full training run.

Throughput counts env steps that entered a batch only; sub-env steps that did not (autoreset steps, and
sub-envs idling while the others finish their trajectories) are reported as overhead. The measurements are
:mod:`experiments.benchmark_lab`; this module is the command.
"""
from __future__ import annotations

import json
import os
import sys

from blocs.config import HYPERPARAMETERS
from blocs.envs import check_env
from blocs.errors import UsageError
from experiments.benchmark_lab.suite import SCALING_EPOCHS, run
from experiments.cli import stopping
from experiments.cli.arguments import ArgumentParser, add_config_arguments, config_from_args, int_list, run_failures
from experiments.presets import get_preset

PROG = "python -m experiments.benchmark"
DEFAULT_NUM_ENVS = (1, 16, 25, 32, 64)
SCALING_BATCH_SIZES = (5000, 20000, 80000)
DEFAULT_REPEATS = 3
"""Every measurement runs this many times, in rounds over all of them (a fresh env or agent each time, same
seed); the fastest run of each counts."""


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Measure sampling and training speed against the env's own limit.")
    # What decides the numbers (num_envs is swept by --num-envs), the epochs and the histograms' cadence, which
    # the timed runs pay for; the benchmark writes no run folder, so no checkpoint or recording flag.
    add_config_arguments(p, only=tuple(n for n in HYPERPARAMETERS if n != "num_envs") + ("epochs", "histogram_every"))
    p.set_defaults(epochs=10)
    p.add_argument("--num-envs", dest="num_envs_list", type=int_list, default=DEFAULT_NUM_ENVS, metavar="1,16,32",
                   help="sub-env counts to measure (default: %s)" % ",".join(map(str, DEFAULT_NUM_ENVS)))
    p.add_argument("--single-step-epochs", type=int, default=None, metavar="N",
                   help="epochs of the one-step-at-a-time design (d) (default: as --epochs)")
    p.add_argument("--full-run-epochs", type=int, default=None, metavar="N",
                   help="epochs of the preset's full training run (default: the preset's own; 0 skips it)")
    p.add_argument("--scaling", type=int_list, default=SCALING_BATCH_SIZES, metavar="5000,20000",
                   help="batch sizes of the scaling table (default: 5000,20000,80000; empty skips it)")
    p.add_argument("--repeats", type=int, default=DEFAULT_REPEATS, metavar="N",
                   help="run every measurement N times, in N rounds over all of them, and keep the fastest "
                        "(default: %d); the full run is measured once" % DEFAULT_REPEATS)
    p.add_argument("--json", metavar="OUT.json", help="also write every number to this file")
    return p


def check_args(args) -> tuple:
    """The base config and the epochs of (d) and of the full run; a bad flag is a usage error before anything
    runs."""
    base = config_from_args(args)
    if not args.num_envs_list or min(args.num_envs_list) < 1:
        raise UsageError("--num-envs needs one or more sub-env counts, each >= 1 (e.g. 1,16,32)")
    for n in args.num_envs_list:
        base.replace(num_envs=n)  # validates each count as a config would
    if args.repeats < 1:
        raise UsageError(f"invalid --repeats {args.repeats}: must be >= 1")
    single_epochs = args.single_step_epochs if args.single_step_epochs is not None else base.epochs
    if single_epochs < 1:
        raise UsageError(f"invalid --single-step-epochs {single_epochs}: must be >= 1 (the other designs are "
                         f"compared with its speed)")
    full_epochs = args.full_run_epochs if args.full_run_epochs is not None else get_preset(args.config).epochs
    if args.json:
        folder = os.path.dirname(os.path.abspath(args.json))
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
            raise UsageError(f"--json {args.json}: folder {folder!r} does not exist or is not writable")
    check_env(base.env_id)  # a bad env id, or an env whose reset fails, is a usage error before anything runs
    return base, single_epochs, full_epochs


def check_agent(config) -> None:
    """Build the agent once and close it, so that a user's baseline whose factory, ``build()`` or ``start()``
    fails is refused (exit code 2) before any measurement; a failure during the measurements is exit code 3."""
    from agents.trainer import Trainer

    with Trainer(config):
        pass


# --- the report ---------------------------------------------------------------------------------------
def _row(cells, widths):
    return "  ".join(f"{c:>{w}}" for c, w in zip(cells, widths))


def _idle_percent(run: dict) -> float:
    return 100.0 * run["idle_steps"] / max(1, run["idle_steps"] + run["env_steps"])


def _report_setup(result: dict, p) -> None:
    m = result["machine"]
    p(f"machine: {m['cpus']} CPUs, {m['platform']}, python {m['python']}, tensorflow {m['tensorflow']}, "
      f"gymnasium {m['gymnasium']}")
    c = result["config"]
    p(f"config: {c['env_id']}, batch {c['batch_size']} steps, {result['epochs']} epochs, hidden {c['hidden_sizes']}, "
      f"lr {c['lr']}; every measurement the fastest of {result.get('repeats', 1)} run(s)")


def _report_throughput(result: dict, p) -> None:
    head = ["sub-envs", "(a) random", "(a') acting", "(b) collect", "(c) train", "idle %", "c/a", "c/a'",
            "s/epoch"]
    widths = [8, 11, 11, 11, 11, 6, 5, 5, 7]
    p("env steps per second (steps that entered a batch)")
    p(_row(head, widths))
    for r in result["per_num_envs"]:
        tr = r["train"]
        p(_row([r["num_envs"], f"{r['random']['steps_per_second']:,.0f}", f"{r['acting']['steps_per_second']:,.0f}",
                f"{r['collect']['steps_per_second']:,.0f}", f"{tr['steps_per_second']:,.0f}",
                f"{_idle_percent(tr):.0f}", f"{r['ratio_train_random']:.2f}", f"{r['ratio_train_acting']:.2f}",
                f"{tr['seconds_per_epoch']:.3f}"], widths))


def _report_best(result: dict, p) -> None:
    d = result["single_step"]
    best = result["best"]
    p(f"(d) one sess.run per single env step: {d['steps_per_second']:,.0f} env steps/s "
      f"({d['epochs']} epochs, {d['seconds']:.1f} s) with the agent's session options; "
      f"{result['single_step_default_session']['steps_per_second']:,.0f} with TF's default options")
    p(f"best sub-env count for (c): {best['num_envs']}: {best['train_steps_per_second']:,.0f} env steps/s = "
      f"{best['ratio_train_single_step']:.1f}x (d) ({best['ratio_train_single_step_default_session']:.1f}x with "
      f"default options), {best['ratio_train_acting']:.0%} of (a'), "
      f"{best['ratio_train_random']:.0%} of (a)")
    idle = best.get("idle_share")
    if idle is not None:
        taken = best["ratio_train_acting_steps_taken"]
        p(f"(c)/(a') = {best['ratio_train_acting']:.2f} = (1 - idle {idle:.2f}) x {taken:.2f}: the share of (c)'s "
          f"sub-env steps that entered a batch, times (c) counting every sub-env step it took over (a')")
    parts = best["breakdown_seconds"]
    total = sum(parts.values())
    p("epoch time at that count: " + ", ".join(f"{k} {v / total:.0%}" for k, v in parts.items()) +
      f" (update + logging {(parts['update'] + parts['logging']) / total:.0%})")


def _report_scaling(result: dict, p) -> None:
    p(f"scaling of (c) with the batch size ({SCALING_EPOCHS} epochs from a fresh agent; 'vs first': cost per "
      f"step over the first batch size's at the same sub-env count)")
    widths = [8, 8, 9, 11, 6, 13, 9, 15, 9]
    p(_row(["sub-envs", "batch", "s/epoch", "env steps", "idle %", "us per step", "vs first", "us per step taken",
            "vs first"], widths))
    for s in result["scaling"]:
        p(_row([s["num_envs"], s["batch_size"], f"{s['seconds_per_epoch']:.3f}", s["env_steps"],
                f"{_idle_percent(s):.0f}", f"{s['us_per_step']:.2f}", f"{s['relative_cost_per_step']:.2f}",
                f"{s['us_per_step_taken']:.2f}", f"{s['relative_cost_per_step_taken']:.2f}"], widths))


def print_report(result: dict, out=None) -> None:
    """The report on ``out`` (default: ``sys.stdout`` at the time of the call, so a redirection applies)."""
    out = sys.stdout if out is None else out
    p = lambda line="": print(line, file=out)  # noqa: E731
    _report_setup(result, p)
    p()
    _report_throughput(result, p)
    p()
    _report_best(result, p)
    if result["scaling"]:
        p()
        _report_scaling(result, p)
    if result.get("full_run"):
        f = result["full_run"]
        p()
        p(f"full run, preset settings ({f['num_envs']} sub-envs, {f['epochs']} epochs): {f['seconds']:.2f} s of "
          f"training (imports and graph building excluded), {f['steps_per_second']:,.0f} env steps/s, "
          f"final batch mean return {f['final_return_mean']:.1f}")
    p(f"peak memory (RSS): {result['peak_rss_mb']:.0f} MB")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    base, single_epochs, full_epochs = check_args(args)
    check_agent(base)
    with run_failures("the benchmark stopped"):  # a NaN/Inf or the user's code failing mid-measurement: exit 3
        result = run(base, args.num_envs_list, args.scaling, single_epochs, full_epochs, args.repeats)
    print_report(result)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=2)
        print(f"wrote {args.json}")
    return 0


def entry(argv: list[str] | None = None) -> int:
    """The command, ending in one line when a signal stops it (:mod:`experiments.cli.stopping`)."""
    return stopping.entry(main, argv, PROG, "interrupted; nothing was written")


if __name__ == "__main__":
    sys.exit(entry())
