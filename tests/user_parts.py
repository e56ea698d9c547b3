"""Parts as a user might write them for ``experiments.bisect --part NAME=module:factory``: one honest, the
others each breaking the part's signature in one way. Importable by the bisect's worker processes."""
from agents.reference.parts import Collector


class WrongShapeCollector(Collector):
    """Drops the last observation component."""

    def collect(self, act, batch_size):
        return [(obs[:, :3], a, r, te, tr) for obs, a, r, te, tr in super().collect(act, batch_size)]


class NoCollect:
    def __init__(self, env, seed):
        pass


def vector_loss(logp, q_values, mask):
    """Forgets to reduce to a scalar."""
    return -logp * q_values * mask


def policy_without_action(obs, act, num_actions, hidden_sizes):
    return {"logp": obs}


def float64_returns(rew, mask, gamma):
    """Honest: the reward-to-go, computed in float64 with a Python loop."""
    import numpy as np
    out = np.zeros(rew.shape)
    for i in range(rew.shape[0]):
        running = 0.0
        for t in reversed(range(rew.shape[1])):
            running = rew[i, t] * mask[i, t] + gamma * running
            out[i, t] = running
    return out


def exiting_returns(rew, mask, gamma):
    """Ends the process instead of returning."""
    import sys
    sys.exit(0)


class NoneCollector(Collector):
    """Returns None instead of the trajectories."""

    def collect(self, act, batch_size):
        return None


def interrupting_returns(rew, mask, gamma):
    """Raises KeyboardInterrupt itself, as code that means to stop everything might (no Ctrl-C comes)."""
    raise KeyboardInterrupt("stop right there")


def sleeping_returns(rew, mask, gamma):
    """Never returns: waits for something that never comes."""
    import time
    while True:
        time.sleep(1)


def busy_returns(rew, mask, gamma):
    """Never returns: a loop whose condition never changes."""
    done = False
    while not done:
        pass


class InterruptingCollector(Collector):
    """Hands its trajectories over as a generator that raises KeyboardInterrupt itself half-way, so the raise
    comes while the harness reads them, outside the call of any part."""

    def collect(self, act, batch_size):
        trajectories = super().collect(act, batch_size)

        def handing_over():
            yield trajectories[0]
            raise KeyboardInterrupt

        return handing_over()
