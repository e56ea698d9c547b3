"""The gradient-variance lab, one concept a module: :mod:`~experiments.variance_lab.estimators` (the
estimators' names and what they are), :mod:`~experiments.variance_lab.statistics` (variance, bias and the rows,
numpy only), :mod:`~experiments.variance_lab.lab` (every estimator's gradient on one batch of the agent's graph)
and :mod:`~experiments.variance_lab.output` (the table, ``variance.csv``, ``variance.json``, the plot and the
TensorBoard runs). The command is :mod:`experiments.variance`."""
