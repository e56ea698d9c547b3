"""Exercise solutions that misbehave as code, not as maths, for the tests of what the exercises do with them: one
that never returns (in the contract checks, or only in the learning check), one that raises KeyboardInterrupt
itself, one that exits, collectors whose generator raises. Importable by the bisect's worker processes."""
from tests.exercise_solutions import Collector, returns


def returns_looping_when_learning(rew, mask, gamma):
    """Right on the contract's small inputs ([2, 3]), but never returns on a batch of the learning check."""
    import time

    while rew.shape[0] > 2:
        time.sleep(1)
    return returns(rew, mask, gamma)


def returns_busy_in_the_contract(rew, mask, gamma):
    """Never returns, and holds the processor while it loops."""
    done = False
    while not done:
        pass


def returns_interrupting(rew, mask, gamma):
    """Raises KeyboardInterrupt itself (no Ctrl-C comes)."""
    raise KeyboardInterrupt("stop here")


def returns_exiting(rew, mask, gamma):
    """Ends the process instead of returning."""
    import sys

    sys.exit(0)


class CollectorGenerator(Collector):
    """Hands its trajectories over as a generator that raises ``error`` half-way (RuntimeError here)."""

    error = RuntimeError

    def collect(self, act, batch_size):
        trajectories = super().collect(act, batch_size)

        def handing_over():
            yield trajectories[0]
            raise self.error("the generator broke")

        return handing_over()


class CollectorGeneratorInterrupting(CollectorGenerator):
    """The same, raising KeyboardInterrupt itself (no Ctrl-C comes)."""

    error = KeyboardInterrupt
