"""Train REINFORCE on a gymnasium env: ``python -m experiments.train --config essay-cartpole``.

Every flag overrides the chosen preset. The run goes to ``<logdir>/<experiment>/<run>/``.
"""
from __future__ import annotations

import os
import sys

from experiments.cli import ArgumentParser, add_config_arguments, config_from_args, display_path, folder_name, \
    run_main

PROG = "python -m experiments.train"


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Train REINFORCE (basic policy gradient) as a TF1 graph.")
    add_config_arguments(p)
    p.add_argument("--logdir", default="tb_logs", metavar="DIR", help="log root (default: tb_logs)")
    p.add_argument("--run-name", type=folder_name, metavar="NAME",
                   help="run folder name (default: date-time and seed); never overwritten, a suffix is added")
    return p


def tensorboard_command(logdir: str) -> str:
    """The command that serves ``logdir``: this environment's ``tensorboard`` script, or its module."""
    exe = os.path.join(os.path.dirname(sys.executable), "tensorboard")
    exe = display_path(exe) if os.path.exists(exe) else f"{display_path(sys.executable)} -m tensorboard.main"
    return f"{exe} --logdir {logdir} --host 127.0.0.1"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    config = config_from_args(args)  # validates every field before anything is built or written

    from experiments import runs

    agent = runs.build_agent(config)  # env id and spaces checked before TF loads
    run_dir = runs.create_run_dir(args.logdir, config.name, args.run_name or runs.default_run_name(config))
    shown = display_path(run_dir)
    print(f"run folder: {shown}")
    outcome = runs.train_in_folder(agent, run_dir)
    code = 0
    if outcome.interrupted:
        print(f"\ninterrupted: {agent.epoch} completed epoch(s) are kept in {shown}", file=sys.stderr)
        code = 130
    print(f"trained {agent.epoch} epochs, {agent.env_steps} env steps in {agent.train_seconds:.1f} s "
          f"of training time")
    print(f"run folder: {shown}")
    print(f"look at it: {tensorboard_command(os.path.dirname(shown))}")
    return code


if __name__ == "__main__":
    sys.exit(run_main(main, prog=PROG))
