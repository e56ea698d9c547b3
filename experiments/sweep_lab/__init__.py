"""A sweep, one concept a module: :mod:`~experiments.sweep_lab.grid` (the runs as pure data),
:mod:`~experiments.sweep_lab.state` (``sweep.json`` and where each run stands), :mod:`~experiments.sweep_lab.job`
(one run, trained where a backend runs it), :mod:`~experiments.sweep_lab.display` (progress on the terminal) and
:mod:`~experiments.sweep_lab.backends` (where the runs train). The command is :mod:`experiments.sweep`."""
