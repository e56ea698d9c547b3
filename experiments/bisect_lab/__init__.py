"""The debugging tools behind ``python -m experiments.bisect``: the plan of checks
(:mod:`~experiments.bisect_lab.plan`), running it (:mod:`~experiments.bisect_lab.engine`), its report
(:mod:`~experiments.bisect_lab.report`), and the exercises (:mod:`~experiments.bisect_lab.exercises`, with
their :mod:`~experiments.bisect_lab.contracts`)."""
