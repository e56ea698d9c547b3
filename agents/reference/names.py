"""The names the reference and the bisect command share, in a module that imports nothing.

``python -m experiments.bisect --help`` and its flag errors list the parts and the Config flags without
importing TensorFlow: they read them here, and so does :mod:`agents.reference`.
"""

PART_NAMES = ("placeholders", "policy", "loss", "optimizer", "collector", "returns", "batching")
"""The parts of the reference, in the order the essay's procedure inserts them by default (the fields of
``agents.reference.harness.Parts``)."""

GRAPH_PARTS = ("placeholders", "policy", "loss", "optimizer")
"""The parts built into a TensorFlow graph (``agents.reference.parts``); the others (collector, returns, batching)
are numpy, and what checks them imports no TensorFlow (``agents.reference.numpy_parts``)."""

REFERENCE_FIELDS = ("env_id", "epochs", "batch_size", "num_envs", "hidden_sizes", "lr", "gamma")
"""The Config fields the reference takes (the fields of ``agents.reference.settings.Settings`` that are Config
fields; ``check_numerics`` gives its ``checks``)."""
