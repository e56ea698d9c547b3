"""The benchmark's measurements, one concept a module: :mod:`~experiments.benchmark_lab.measurements` (the ceilings,
the collector, training, and the fastest of interleaved runs), :mod:`~experiments.benchmark_lab.single_step` (the
one-``sess.run``-per-single-env-step design, written out) and :mod:`~experiments.benchmark_lab.suite` (every
measurement planned, run and gathered into the result). The command is :mod:`experiments.benchmark`."""
