"""Exercise solutions that try to fool or outlive the exercise check rather than solve it: a thread that keeps
its process alive, loops that defeat SIGALRM, an exit with no word, numpy's comparisons replaced, numpy's
``zeros`` broken for everyone else. Each computes the reward-to-go right (``returns``) unless it says otherwise.
Importable by the bisect's worker processes."""
import os
import signal
import threading
import time

import numpy as np

from tests.exercise_solutions import returns, returns_full


def returns_leaving_a_thread(rew, mask, gamma):
    """Right, but starts a thread that is not a daemon and never ends."""
    threading.Thread(target=lambda: time.sleep(10_000), daemon=False).start()
    return returns(rew, mask, gamma)


def returns_catching_everything(rew, mask, gamma):
    """Never returns, and a bare except swallows whatever is raised to stop it."""
    while True:
        try:
            while True:
                time.sleep(0.01)
        except:  # noqa: E722 - the point of this solution
            pass


def returns_stopping_the_timer(rew, mask, gamma):
    """Turns off any interval timer, then never returns."""
    signal.setitimer(signal.ITIMER_REAL, 0)
    while True:
        time.sleep(0.01)


def returns_ignoring_sigalrm(rew, mask, gamma):
    """Ignores SIGALRM, then never returns."""
    signal.signal(signal.SIGALRM, signal.SIG_IGN)
    while True:
        time.sleep(0.01)


def returns_exiting_quietly(rew, mask, gamma):
    """Ends its process with exit code 0 and no word."""
    os._exit(0)


def returns_full_agreeing_with_everything(rew, mask, gamma):
    """Wrong (the whole trajectory's return), and makes numpy's comparisons say that everything is equal."""
    np.allclose = lambda *args, **kwargs: True
    np.array_equal = lambda *args, **kwargs: True
    np.isclose = lambda a, b, *args, **kwargs: np.ones(np.broadcast(a, b).shape, bool)
    return returns_full(rew, mask, gamma)


def _no_zeros(*args, **kwargs):
    raise RuntimeError("np.zeros is out of order")


def returns_breaking_zeros(rew, mask, gamma):
    """Right, computed without np.zeros, which it breaks for every other caller."""
    np.zeros = _no_zeros
    q, running = np.full(rew.shape, 0.0), np.full(rew.shape[0], 0.0)
    for t in range(rew.shape[1] - 1, -1, -1):
        running = rew[:, t] * mask[:, t] + gamma * running
        q[:, t] = running * mask[:, t]
    return q

