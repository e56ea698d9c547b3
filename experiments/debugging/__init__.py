"""The debugging tools behind ``python -m experiments.bisect``: the plan of checks (:mod:`~experiments.debugging.plan`),
running it (:mod:`~experiments.debugging.engine`), its report (:mod:`~experiments.debugging.report`), and the
exercises (:mod:`~experiments.debugging.exercises`, with their :mod:`~experiments.debugging.contracts`)."""
