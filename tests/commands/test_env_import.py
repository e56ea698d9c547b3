"""A run folder's config.json names its env; a module that is not an installed package is named before the
import that runs it (play and --resume)."""
import json
import os
import shutil

from tests.helpers import run_cli

SMALL = ("--batch-size", "200", "--num-envs", "4", "--hidden", "8")


def note_in(stdout):
    return [ln for ln in stdout.splitlines() if ln.startswith("note: ")]


def user_package(folder):
    """A user's package ``mine`` in ``folder`` (the working directory of the commands below): ``mine.envs``
    adds nothing to gymnasium's registry, so ``mine.envs:CartPole-v0`` is CartPole reached through it; it says
    on stdout when it is imported."""
    (folder / "mine").mkdir(parents=True)
    (folder / "mine" / "__init__.py").write_text("")
    (folder / "mine" / "envs.py").write_text("print('mine.envs is imported')\n")
    return folder


def test_play_names_a_module_from_the_current_directory_before_importing_it(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    data = json.loads((run / "config.json").read_text())
    data["env_id"] = "mine.envs:CartPole-v0"  # the same env, reached through a module of the current directory
    (run / "config.json").write_text(json.dumps(data))
    cwd = user_package(tmp_path / "work")
    result = run_cli("experiments.play", str(run), "--episodes", "1", cwd=cwd)
    assert result.returncode == 0, result.stderr
    (note,) = note_in(result.stdout)
    assert f"importing module 'mine.envs' from {os.path.join(cwd, 'mine')}" in note
    assert "not an installed package" in note
    assert result.stdout.index("note: ") < result.stdout.index("mine.envs is imported") < \
        result.stdout.index("playing ")


def test_resume_names_the_module_too(tmp_path):
    cwd = user_package(tmp_path / "work")
    logdir = tmp_path / "logs"
    first = run_cli("experiments.train", *SMALL, "--epochs", "1", "--env", "mine.envs:CartPole-v0",
                    "--logdir", str(logdir), "--run-name", "r", cwd=cwd)
    assert first.returncode == 0, first.stderr
    assert note_in(first.stdout) == []  # the user typed the id: nothing to tell
    resumed = run_cli("experiments.train", "--resume", str(logdir / "essay-cartpole@mine.envs-CartPole-v0" / "r"),
                      "--epochs", "2", cwd=cwd)
    assert resumed.returncode == 0, resumed.stderr
    (note,) = note_in(resumed.stdout)
    assert "config.json names env 'mine.envs:CartPole-v0': importing module 'mine.envs'" in note
    assert resumed.stdout.index("note: ") < resumed.stdout.index("mine.envs is imported")


def test_no_note_for_an_installed_package(finished_run):
    result = run_cli("experiments.play", str(finished_run), "--episodes", "1")
    assert result.returncode == 0, result.stderr
    assert note_in(result.stdout) == []


def test_finding_the_module_runs_none_of_its_code(tmp_path, monkeypatch):
    from blocs.envs import uninstalled_module

    package = tmp_path / "loud"
    package.mkdir()
    (package / "__init__.py").write_text("raise SystemExit('imported')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert uninstalled_module("loud.envs:X-v0") == ("loud.envs", str(package / "__init__.py"))
    assert uninstalled_module("CartPole-v0") is None
    assert uninstalled_module("gymnasium.envs:CartPole-v0") is None


def test_resume_names_a_baseline_module_that_is_not_an_installed_package_before_importing_it(tmp_path):
    cwd = user_package(tmp_path / "work")
    (cwd / "mine" / "baselines.py").write_text("print('mine.baselines is imported')\n"
                                               "from tests.user_baselines import median\n")
    logdir = tmp_path / "logs"
    first = run_cli("experiments.train", *SMALL, "--epochs", "1", "--baseline", "mine.baselines:median",
                    "--logdir", str(logdir), "--run-name", "r", cwd=cwd)
    assert first.returncode == 0, first.stderr
    assert note_in(first.stdout) == []  # the user typed the name: nothing to tell
    resumed = run_cli("experiments.train", "--resume", str(logdir / "essay-cartpole" / "r"), "--epochs", "2", cwd=cwd)
    assert resumed.returncode == 0, resumed.stderr
    (note,) = note_in(resumed.stdout)
    assert "config.json names baseline 'mine.baselines:median': importing module 'mine.baselines'" in note
    assert resumed.stdout.index("note: ") < resumed.stdout.index("mine.baselines is imported")
