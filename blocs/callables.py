"""Pre-built session calls: the executor is set up once, when the agent is built, not on the first epoch."""
from __future__ import annotations

from typing import Mapping, Sequence

from blocs.tf1 import config_pb2, tf1


def session_config(intra_op_threads: int) -> tf1.ConfigProto:
    """Session options for tiny graphs called thousands of times per second.

    ``inter_op_parallelism_threads=-1`` runs every op in the calling thread. With a thread pool, each call
    hands its ops to a pool thread, and waking a sleeping thread costs about 100 us on an idle 2-core VM
    (measured here: the acting call takes about 150 us that way, about 20 us in the caller's thread; the gap
    closes when the other core is busy, which makes pool timings noisy too). Running in one thread also keeps
    the op order fixed, so the numbers are the same run after run. ``intra_op_threads`` sizes the Eigen pool
    of large ops such as matmul.
    """
    return tf1.ConfigProto(intra_op_parallelism_threads=intra_op_threads, inter_op_parallelism_threads=-1)


class SessionCallable:
    """A fixed (feeds -> fetches, targets) step through the C++ ``Session::MakeCallable`` API.

    ``Session.make_callable`` with a feed list falls back to a plain ``Session.run`` and builds its executor
    on the first call. The C++ callable builds it now and skips the per-call feed/fetch bookkeeping (about
    50 us a call for the acting step here instead of about 250 us through ``Session.run``). TF has carried it
    since 1.x as ``Session._make_callable_from_options``; where it is missing, ``Session.run`` is used.
    Feed values must have the placeholders' dtypes.
    """

    def __init__(self, session: tf1.Session, feeds: Sequence, fetches: Mapping, targets: Sequence = ()):
        self.feeds = list(feeds)
        self.names = list(fetches)
        fetch_tensors = [fetches[name] for name in self.names]
        make = getattr(session, "_make_callable_from_options", None)
        if make is not None:
            options = config_pb2.CallableOptions(feed=[t.name for t in self.feeds],
                                                 fetch=[t.name for t in fetch_tensors],
                                                 target=[op.name for op in targets])
            self._call = make(options)
        else:
            count = len(fetch_tensors)
            self._call = lambda *values: session.run(fetch_tensors + list(targets),
                                                     dict(zip(self.feeds, values)))[:count]

    def __call__(self, *values) -> list:
        """Positional feed values in the order of ``feeds``; returns the fetches in order."""
        return self._call(*values)

    def run(self, feed_dict: Mapping) -> dict:
        """Feeds looked up by placeholder; returns ``{fetch name: value}``."""
        return dict(zip(self.names, self._call(*[feed_dict[t] for t in self.feeds])))
