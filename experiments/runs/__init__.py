"""Run folders, one concept a module: :mod:`~experiments.runs.layout` (the folder and its files),
:mod:`~experiments.runs.progress` (reading and checking ``progress.csv``), :mod:`~experiments.runs.lock` (one
writer per folder), :mod:`~experiments.runs.run_checkpoints` (the folder's checkpoint store),
:mod:`~experiments.runs.training` (building a trainer and training it into a folder) and
:mod:`~experiments.runs.resume` (the one way a run continues), :mod:`~experiments.episodes.watch` (episodes
recorded as a run learns). The names every tool uses are here."""
from experiments.runs.run_checkpoints import after_numerics, of_run
from experiments.runs.layout import (CHECKPOINT_DIR, CONFIG_FILE, PROGRESS_FILE, check_writable, create_run_dir,
                                     default_run_name, read_config, write_config)
from experiments.runs.lock import RunLock
from experiments.runs.progress import check_progress, keep_progress_rows, progress_numbers, read_rows
from experiments.runs.resume import Resumed, resume_trainer
from experiments.runs.training import (Reporting, RunOutcome, announce_env_module, build_trainer, check_env,
                                       progress_columns, train_in_folder, train_rows)
from experiments.episodes.watch import Watcher, start_watcher

__all__ = ["CHECKPOINT_DIR", "CONFIG_FILE", "PROGRESS_FILE", "Reporting", "Resumed", "RunLock", "RunOutcome",
           "after_numerics", "announce_env_module", "build_trainer", "check_env", "check_progress", "check_writable",
           "create_run_dir", "default_run_name", "keep_progress_rows", "progress_columns", "progress_numbers",
           "of_run", "read_config", "read_rows", "resume_trainer", "start_watcher", "train_in_folder",
           "train_rows", "Watcher", "write_config"]
