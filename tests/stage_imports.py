"""A learner's module for tests/units/test_contract_stage.py: which of the modules in WATCHED the contract stage's
worker had imported when it imported this module, and which it has now."""
import sys

WATCHED = ("tensorflow", "experiments.bisect_lab.numpy_contracts", "experiments.bisect_lab.collector_contract",
           "experiments.bisect_lab.graph_probes")
AT_IMPORT = {name: name in sys.modules for name in WATCHED}
"""What was imported of WATCHED when this module was."""


def loaded() -> tuple:
    """(what of WATCHED was imported when this module was, what is now)."""
    return AT_IMPORT, {name: name in sys.modules for name in WATCHED}
