"""The console scripts: one per tool, declared in setup.py, each running its tool's command line."""
import importlib
import os
import sys

import pytest

from experiments.cli import console
from experiments.cli import tools
from tests.helpers import ROOT
from tests.scripts import MY_ENV, MY_RETURNS, run_script


def declared_scripts():
    """name -> target of the console_scripts setup.py passes to setuptools (it is run with ``setup`` caught)."""
    import runpy

    import setuptools

    declared = {}

    def setup(**kwargs):
        declared.update(line.split("=", 1) for line in kwargs["entry_points"]["console_scripts"])

    original = setuptools.setup
    setuptools.setup = setup
    try:
        runpy.run_path(os.path.join(ROOT, "setup.py"), run_name="__main__")
    finally:
        setuptools.setup = original
    return declared


def test_every_tool_has_a_script_and_every_script_a_function():
    scripts = declared_scripts()
    assert sorted(scripts) == sorted(f"reinforce-{tool}" for tool in console.TOOLS)
    for target in scripts.values():
        module, function = target.split(":")
        assert callable(getattr(importlib.import_module(module), function)), target
    assert scripts == {f"reinforce-{tool}": f"experiments.cli.console:{tool}" for tool in tools.TOOLS}
    assert [tools.TOOLS[tool] for tool in console.TOOLS] == [f"experiments.{tool}" for tool in console.TOOLS]


def test_every_module_directly_in_experiments_is_a_tool():
    """The experiments/ root holds the commands and nothing else: helpers live in its packages."""
    modules = {name[:-3] for name in os.listdir(os.path.join(ROOT, "experiments"))
               if name.endswith(".py") and name != "__init__.py"}
    assert modules == set(tools.TOOLS)


@pytest.mark.parametrize("tool", ["plot", "bisect"])
def test_a_script_runs_its_tool_under_its_own_name(tool, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", [f"reinforce-{tool}", "--help"])
    module = importlib.import_module(f"experiments.{tool}")
    monkeypatch.setattr(module, "PROG", module.PROG)  # restored after the test
    with pytest.raises(SystemExit) as exit_info:
        getattr(console, tool)()
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: reinforce-{tool} ")


def test_a_scripts_usage_error_is_one_line(monkeypatch, capsys):
    from experiments import train

    monkeypatch.setattr(train, "PROG", train.PROG)
    monkeypatch.setattr(sys, "argv", ["reinforce-train", "--epochs", "0"])
    assert console.train() == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("reinforce-train: error: invalid epochs=0"), err


# --- the installed scripts import the user's own modules from the folder they are typed in ------------------


SMALL = ("--epochs", "2", "--batch-size", "120", "--num-envs", "2")


@pytest.fixture
def user_folder(tmp_path):
    """A learner's folder, outside the repository: a solution module and an env package."""
    (tmp_path / "my_returns.py").write_text(MY_RETURNS)
    (tmp_path / "mypkg").mkdir()
    (tmp_path / "mypkg" / "__init__.py").write_text("")
    (tmp_path / "mypkg" / "myenv.py").write_text(MY_ENV)
    return tmp_path


@pytest.mark.slow
def test_the_bisect_script_checks_an_exercise_solution_from_the_current_folder(user_folder):
    result = run_script("bisect", "--seeds", "0", "--epochs", "5", "--goal", "0", "--batch-size", "200",
                        "--num-envs", "4", "--exercise", "returns=my_returns:returns", cwd=user_folder)
    assert result.returncode == 0, result.stderr
    assert "exercise returns (my_returns:returns)" in result.stdout and "contract: ok" in result.stdout
    assert "verdict: PASS" in result.stdout


@pytest.mark.slow
def test_the_train_script_trains_on_an_env_of_the_current_folder(user_folder):
    result = run_script("train", "--env", "mypkg.myenv:MyEnv-v0", *SMALL, "--logdir", "logs", "--name", "mine",
                        cwd=user_folder)
    assert result.returncode == 0, result.stderr
    runs = list((user_folder / "logs").glob("mine@mypkg.myenv-MyEnv-v0/*/progress.csv"))
    assert len(runs) == 1, list((user_folder / "logs").rglob("*"))


@pytest.mark.slow
def test_the_sweep_scripts_workers_import_an_env_of_the_current_folder(user_folder):
    """The runs train in spawned worker processes: they see the folder the command was typed in too."""
    result = run_script("sweep", "--env", "mypkg.myenv:MyEnv-v0", *SMALL, "--seeds", "0-1", "--workers", "1",
                        "--logdir", "logs", "--name", "mine", cwd=user_folder)
    assert result.returncode == 0, result.stderr
    progress = sorted((user_folder / "logs" / "mine").glob("*/seed-*/progress.csv"))
    assert len(progress) == 2, list((user_folder / "logs").rglob("*"))
