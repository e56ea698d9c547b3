"""The console scripts: one per tool, declared in setup.py, each running its tool's command line."""
import ast
import importlib
import os
import sys

import pytest

from experiments import console, tools
from tests.helpers import ROOT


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
    assert scripts == {f"reinforce-{tool}": f"experiments.console:{tool}" for tool in tools.TOOLS}
    assert [tools.TOOLS[tool] for tool in console.TOOLS] == [f"experiments.{tool}" for tool in console.TOOLS]


def test_the_tool_table_imports_nothing():
    """setup.py executes experiments/tools.py before any dependency may be installed."""
    with open(os.path.join(ROOT, "experiments", "tools.py"), encoding="utf-8") as f:
        tree = ast.parse(f.read())
    assert not [node for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom))]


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
