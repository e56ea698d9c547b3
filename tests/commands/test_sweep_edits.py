"""A ``sweep.json`` edited after its runs were made: ``--resume`` refuses, in one line and writing nothing, a base
config that differs from the runs' (naming sweep.json, not the runs' unchanged config.json) and a grid or seeds
that no longer account for a run folder; a grid that only adds runs is resumed. ``experiments.plot`` refuses to
mix in the run folders of an edited grid by the same rule."""
import json
import shutil

import pytest

from tests.helpers import assert_usage_error, made_once, run_cli, snapshot

RUNS = ["lr=0.01/seed-0", "lr=0.01/seed-1", "lr=0.02/seed-0", "lr=0.02/seed-1"]


def copied(local_sweep, tmp_path):
    root = tmp_path / "grid"
    shutil.copytree(local_sweep[0], root)
    return root


def edit_sweep_json(root, edit):
    path = root / "sweep.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data, indent=2) + "\n")


def assert_refused_unchanged(root, message, *args):
    before = snapshot(root)
    assert_usage_error(run_cli("experiments.sweep", "--resume", str(root), *args), message)
    assert snapshot(root) == before


# --- the base config ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("field, value, old", [("gamma", 0.99, "1.0"), ("batch_size", 300, "200"),
                                               ("epochs", 3, "2")])
def test_resume_refuses_an_edited_base_config_naming_sweep_json(local_sweep, tmp_path, field, value, old):
    root = copied(local_sweep, tmp_path)
    edit_sweep_json(root, lambda data: data["base_config"].update({field: value}))
    assert_refused_unchanged(root, f"{root / 'sweep.json'}: its base config differs from the config the sweep's runs "
                                   f"were trained with: {field} is {json.dumps(value)} in sweep.json but {old} in 4 "
                                   f"run(s) (lr=0.01/seed-0, ...); sweep.json was edited after the runs started, so "
                                   f"nothing was resumed or changed: put sweep.json back as it was, or start a new "
                                   f"sweep")


def test_resume_accepts_a_renamed_sweep_folder(local_sweep, tmp_path):
    """``name`` is the sweep folder's: a moved or renamed sweep still resumes (here: nothing left to run)."""
    root = tmp_path / "renamed"
    shutil.copytree(local_sweep[0], root)
    result = run_cli("experiments.sweep", "--resume", str(root))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "4 finished run(s) kept, 0 continue from their last checkpoint, 0 start" in result.stdout


@pytest.fixture(scope="module")
def partial_sweep(tmp_path_factory):
    """A sweep of one run stopped after 4 checkpointed epochs of 8 (its baseline's weights turn NaN at the
    5th): a partial run that --resume would continue. Copy it."""
    def make(logdir):
        result = run_cli("experiments.sweep", "--epochs", "8", "--batch-size", "200", "--num-envs", "4", "--hidden",
                         "8", "--checkpoint-every", "1", "--baseline", "tests.user_baselines:nan_weights_at_5",
                         "--seeds", "0", "--workers", "1", "--logdir", logdir, "--name", "partial")
        assert result.returncode == 1, result.stdout + result.stderr
        assert json.loads((logdir / "partial" / "base" / "seed-0" / "checkpoints" / "last.json").read_text()
                          )["epochs_done"] == 4

    logdir, _ = made_once(tmp_path_factory, "partial-sweep", make)
    return logdir / "partial"


@pytest.mark.slow
def test_resume_of_a_partial_run_blames_sweep_json_not_its_config_json(partial_sweep, tmp_path):
    root = tmp_path / "partial"
    shutil.copytree(partial_sweep, root)
    edit_sweep_json(root, lambda data: data["base_config"].update(lr=0.02))
    assert_refused_unchanged(root, f"{root / 'sweep.json'}: its base config differs from the config the sweep's runs "
                                   f"were trained with: lr is 0.02 in sweep.json but 0.01 in 1 run(s) (base/seed-0); "
                                   f"sweep.json was edited", "--workers", "1")


# --- the grid and the seeds ---------------------------------------------------------------------------------
@pytest.mark.parametrize("edit, count, named", [
    (lambda data: data["grid"].update(lr=["0.01"]), 2, "lr=0.02/seed-0, lr=0.02/seed-1"),
    (lambda data: data["grid"].update(lr=["0.01", "0.03"]), 2, "lr=0.02/seed-0, lr=0.02/seed-1"),
    (lambda data: data.update(seeds=[0]), 2, "lr=0.01/seed-1, lr=0.02/seed-1"),
    (lambda data: data["grid"].update(gamma=["0.99"]), 4, "lr=0.01/seed-0, lr=0.01/seed-1, lr=0.02/seed-0 and 1 more"),
    (lambda data: data.update(grid={}), 4, "lr=0.01/seed-0, lr=0.01/seed-1, lr=0.02/seed-0 and 1 more"),
], ids=["value removed", "value changed", "seed removed", "field added", "grid removed"])
def test_resume_refuses_a_grid_that_no_longer_accounts_for_run_folders(local_sweep, tmp_path, edit, count, named):
    root = copied(local_sweep, tmp_path)
    edit_sweep_json(root, edit)
    assert_refused_unchanged(root, f"{root / 'sweep.json'}: its grid and seeds no longer account for {count} run "
                                   f"folder(s) of the sweep ({named}): it was edited after they were made; put its "
                                   f"grid and seeds back as they were, or move those folders out of {root}; nothing "
                                   f"was changed")


def test_a_run_folder_moved_out_of_the_sweep_lets_the_edited_grid_resume(local_sweep, tmp_path):
    root = copied(local_sweep, tmp_path)
    edit_sweep_json(root, lambda data: data["grid"].update(lr=["0.01"]))
    shutil.move(root / "lr=0.02", tmp_path / "set-aside")
    result = run_cli("experiments.sweep", "--resume", str(root))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 finished run(s) kept, 0 continue from their last checkpoint, 0 start" in result.stdout


@pytest.mark.slow
def test_resume_of_a_grid_that_only_adds_values_starts_the_new_runs_and_keeps_the_others(local_sweep, tmp_path):
    root = copied(local_sweep, tmp_path)
    kept = {key: snapshot(root / key) for key in RUNS}
    edit_sweep_json(root, lambda data: data["grid"].update(lr=["0.01", "0.02", "0.03"]))
    result = run_cli("experiments.sweep", "--resume", str(root), "--workers", "1")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "4 finished run(s) kept, 0 continue from their last checkpoint, 2 start" in result.stdout
    assert {key: snapshot(root / key) for key in RUNS} == kept
    assert sorted(p.name for p in (root / "lr=0.03").iterdir()) == ["seed-0", "seed-1"]
    assert json.loads((root / "lr=0.03" / "seed-1" / "config.json").read_text())["lr"] == 0.03


# --- plot -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("plotted", [".", ".."], ids=["the sweep folder", "its parent"])
def test_plot_refuses_run_folders_an_edited_grid_no_longer_accounts_for(local_sweep, tmp_path, plotted):
    root = copied(local_sweep, tmp_path)
    edit_sweep_json(root, lambda data: data["grid"].update(lr=["0.02"]))
    before = snapshot(tmp_path)
    result = run_cli("experiments.plot", str(root / plotted))
    assert_usage_error(result, f"{root / 'sweep.json'}: its grid and seeds no longer account for 2 run folder(s) of "
                               f"the sweep (lr=0.01/seed-0, lr=0.01/seed-1): it was edited after they were made; "
                               f"put its grid and seeds back as they were, or move those folders out of {root}; "
                               f"nothing was written")
    assert snapshot(tmp_path) == before


def test_plot_of_a_sweep_whose_grid_only_adds_values_shows_its_runs(local_sweep, tmp_path):
    root = copied(local_sweep, tmp_path)
    edit_sweep_json(root, lambda data: data["grid"].update(lr=["0.01", "0.02", "0.03"]))
    result = run_cli("experiments.plot", str(root), "--out", str(tmp_path / "curves.png"))
    assert result.returncode == 0, result.stderr
    assert "| lr=0.01 | 2 |" in result.stdout and "| lr=0.02 | 2 |" in result.stdout


@pytest.mark.slow
def test_a_damaged_checkpoint_index_fails_only_its_run_and_names_no_flag_sweep_lacks(local_sweep, tmp_path):
    """One rule for a run's damaged files: a damaged last.json fails that run (as a damaged run.json does), in one
    line that says what to do with it; the other runs are kept."""
    root = copied(local_sweep, tmp_path)
    (root / RUNS[0] / "checkpoints" / "last.json").write_text("{not json")
    result = run_cli("experiments.sweep", "--resume", str(root))
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    assert "3 finished run(s) kept, 1 continue from their last checkpoint, 0 start" in result.stdout
    (line,) = [ln for ln in result.stderr.splitlines() if ln.startswith("FAILED ")]
    assert line.startswith(f"FAILED {RUNS[0]}: ") and "last.json" in line, line
    assert "--checkpoint" not in result.stderr and "move its folder away and start it again" in line, line
