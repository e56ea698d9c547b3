"""The built-in baselines by name, and how a baseline name (built-in or ``package.module:factory``) is loaded.

Importing this module imports no TensorFlow: the config validates a baseline name against it, and a
baseline's own module is imported only when an agent is built.
"""
from __future__ import annotations

import importlib
from typing import Callable, NamedTuple

from blocs.errors import USER_ERRORS, UsageError


class Entry(NamedTuple):
    factory: str
    """``module:function`` of the factory ``function(config) -> Baseline``."""
    leave_one_out: bool = False
    """It has a leave-one-out variant (``baseline_leave_one_out``)."""
    acts_on_gradient: bool = False
    """It acts on the gradient, so the weights must not be normalised (``normalize_advantages``)."""


REGISTRY = {
    "none": Entry("blocs.baselines.none:make"),
    "mean": Entry("blocs.baselines.mean:make", leave_one_out=True),
    "optimal": Entry("blocs.baselines.optimal:make", leave_one_out=True, acts_on_gradient=True),
    "value": Entry("blocs.baselines.value:make"),
}
"""Adding a baseline to the project: its own module in blocs/baselines/ with a ``make(config)``, and one line here."""


def is_reference(name: str) -> bool:
    """True for a ``package.module:factory`` reference to a user's baseline."""
    module_name, sep, attr = name.partition(":")
    return bool(sep and module_name.strip() and attr.strip())


def factory(name: str) -> Callable:
    """The factory a built-in name or a ``package.module:factory`` reference names; UsageError naming the fix."""
    reference = REGISTRY[name].factory if name in REGISTRY else name
    if not is_reference(reference):
        raise UsageError(f"unknown baseline {name!r}: use one of {', '.join(REGISTRY)} or package.module:factory")
    module_name, _, attr = reference.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise UsageError(f"baseline {name!r}: cannot import {module_name!r} ({exc}); "
                         f"check the module name and that it is on the Python path") from None
    except USER_ERRORS as exc:  # noqa: BLE001 - any failure of the user's module at import
        from blocs.errors import user_failure

        raise user_failure(f"baseline {name!r}", f"importing module {module_name!r}", exc) from None
    made = getattr(module, attr, None)
    if not callable(made):
        raise UsageError(f"baseline {name!r}: module {module_name!r} has no callable {attr!r}")
    return made
