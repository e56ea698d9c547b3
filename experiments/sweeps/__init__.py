"""A sweep, one concept a module: :mod:`~experiments.sweeps.grid` (the runs as pure data),
:mod:`~experiments.sweeps.state` (``sweep.json`` and where each run stands), :mod:`~experiments.sweeps.job`
(one run, trained where a backend runs it), :mod:`~experiments.sweeps.display` (progress on the terminal) and
:mod:`~experiments.sweeps.backends` (where the runs train). The command is :mod:`experiments.sweep`."""
