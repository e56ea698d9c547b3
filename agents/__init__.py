"""The agent and what runs it: :mod:`agents.graph` builds one REINFORCE graph, :mod:`agents.reinforce` runs it
in a Session, :mod:`agents.trainer` is the epoch loop around it, and :mod:`agents.checkpoint_store` with
:mod:`agents.checkpoint_index` keeps a run's checkpoints. :mod:`agents.reference` is the plain reference the
bisect compares the project's parts with, and everything that only the bisect uses.

The package exports nothing itself: import from the module that holds a name (``from agents.trainer import
Trainer``), so that importing a module that needs no TensorFlow, such as :mod:`agents.reference.names`, does
not load it.
"""
