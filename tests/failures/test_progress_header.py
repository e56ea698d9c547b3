"""A ``progress.csv`` whose header is of other columns than this run's (another version's built-in columns, a
built-in baseline's metrics of another version) is named as such by ``--resume``, not called damage; the
plug-in baseline whose metrics changed is in test_user_baseline.py."""
import shutil

import pytest

from tests.helpers import assert_usage_error, run_cli, snapshot


def edit_progress(run, edit):
    path = run / "progress.csv"
    path.write_text(edit(path.read_text()))


def without_column(text, name):
    """``text`` without the column ``name``, in the header and every row: a file of a version without it."""
    rows = [line.rstrip("\n").split(",") for line in text.splitlines()]
    index = rows[0].index(name)
    return "".join(",".join(r[:index] + r[index + 1:]) + "\n" for r in rows)


def renamed_column(text, old, new):
    lines = text.splitlines(keepends=True)
    return lines[0].replace(old, new) + "".join(lines[1:])


@pytest.mark.parametrize("edit, difference", [
    (lambda t: without_column(t, "idle_steps"), "idle_steps produced now but missing from the file"),
    (lambda t: renamed_column(t, "grad_norm", "gradient_norm"),
     "gradient_norm in the file but not produced now; grad_norm produced now but missing from the file"),
    (lambda t: renamed_column(t, "loss,entropy", "entropy,loss"), "the same columns in another order"),
])
def test_resume_names_a_header_of_another_versions_columns_not_damage(finished_run, tmp_path, edit, difference):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    edit_progress(run, edit)
    before = snapshot(run)
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "4")
    assert_usage_error(result, f"{run / 'progress.csv'}: its header is not the one this version of "
                               f"experiments.train writes ({difference}): the run was started by another version "
                               f"(its run.json names the commit) or the header was edited, so the run is not "
                               f"resumed; resume it with the version that started it, or start a new run")
    assert snapshot(run) == before


def test_resume_names_a_built_in_baselines_metrics_of_another_version(tmp_path):
    """A built-in baseline's metrics change only with the project's version: the message says so."""
    result = run_cli("experiments.train", "--epochs", "2", "--batch-size", "200", "--num-envs", "2", "--hidden", "8",
                     "--baseline", "mean", "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 0, result.stderr
    run = tmp_path / "essay-cartpole" / "r"
    edit_progress(run, lambda t: renamed_column(t, "baseline_value", "baseline_mean"))
    before = snapshot(run)
    assert_usage_error(run_cli("experiments.train", "--resume", str(run), "--epochs", "3"),
                       "its columns were written by a baseline with metric(s) baseline_mean; baseline 'mean' of this "
                       "version records baseline_value (baseline_mean in the file but not produced now; "
                       "baseline_value produced now but missing from the file): the run was started by another "
                       "version of the project (its run.json names the commit), so the run is not resumed; resume "
                       "it with that version, or start a new run")
    assert snapshot(run) == before
