"""Speed, kept apart from the collector's rules: the env steps of one half of the sub-envs while the policy acts
for the other half (double-buffered sampling).

:class:`blocs.collector.Collector` calls the policy, then steps every sub-env, then calls the policy again:
the env and TensorFlow take turns. TensorFlow releases the GIL while a session call runs, so a second thread
can run the policy while this one steps the env in Python. :class:`OverlappedCollector` splits the sub-envs
into two groups A and B, each a ``SyncVectorEnv`` over the same sub-env objects, and at every vector step:

1. the policy thread draws A's actions while this thread steps group B;
2. the policy thread draws B's actions for the next step (if there is one) while this thread steps group A.

The draws are the plain collector's: each policy call is fed all ``n`` rows (the group's current
observations, the other group's rows whatever they held) with the seed of vector step ``t``, and only the
group's rows are kept. A row's action depends only on its own observation, the seed and its row index
(stateless sampling, the same shapes into every matmul), so every sub-env gets the action the plain
collector gives it, and each sub-env's env steps are the same in the same order: the batch is the same,
array for array. The recording and its rules are the plain collector's (:class:`blocs.collector.Trajectories`).

It needs an ``act_fn`` that can draw out of order (``draw``, ``advance`` and ``poll``, as
:class:`agents.trainer.Trainer` gives it) and a ``SyncVectorEnv`` of at least two sub-envs with next-step
autoreset; otherwise it is the plain collector. CartPole's own vector env (``CartPoleVectorEnv``) is not
one: it steps every sub-env in one numpy call and draws every reset from one generator, so splitting it
would change the numbers and pay the call's fixed cost twice; it always gets the plain loop.

Whether the overlap pays depends on the machine: it needs a free core, and it makes two policy calls per
vector step instead of one. With a slow env (MuJoCo's InvertedPendulum: about 1 ms a vector step against
35 us for the policy) there is little to gain, and on a loaded machine the hand-offs (two thread wake-ups
per vector step, and the policy thread waiting for the GIL to hand its result back) cost more than they
win: measured on a shared 2-core VM, the overlapped loop ran at 0.77x the plain one on Acrobot-v1 and
0.81x on InvertedPendulum-v5 (16 sub-envs), see ``docs/performance.md``. Since both loops give the same
batch, the collector times them: the first batch runs the plain loop, the second the overlapped one, then
each batch the one with fewer seconds per vector step so far, with the other re-timed every
:data:`RETIME_EVERY` batches.
"""
from __future__ import annotations

import _thread
import threading
import time

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from blocs.batch import PaddedBatch
from blocs.collector import Collector, Trajectories, check_episode_lengths, nan_observations_named
from blocs.envs import reset_envs

RETIME_EVERY = 32
"""Every this many batches the loop not in use runs once, so a change of load is noticed (at most 1 batch in
32 on the slower loop)."""


class OverlappedCollector(Collector):
    """:class:`blocs.collector.Collector` with the policy calls of one half overlapping the other half's env steps."""

    def __init__(self, env: gym.vector.VectorEnv, seed: int | None = None):
        super().__init__(env, seed)
        self._groups = _split(env)
        self.half = self.num_envs // 2
        """Group A is sub-envs [0, half), group B [half, num_envs)."""
        self.seconds_per_step = {False: None, True: None}
        """The last batch's seconds per vector step of the plain (False) and the overlapped (True) loop."""
        self._batches = 0
        self.timed = True
        """Choose the loop by timing (False: overlap every batch)."""

    def collect(self, act_fn, batch_size: int) -> PaddedBatch:
        if self._groups is None or not hasattr(act_fn, "draw"):
            return super().collect(act_fn, batch_size)
        overlap = self._choose()
        start = time.perf_counter()
        batch = self._collect_overlapped(act_fn, batch_size) if overlap else super().collect(act_fn, batch_size)
        self.seconds_per_step[overlap] = (time.perf_counter() - start) / max(1, batch.vector_steps)
        self._batches += 1
        return batch

    def _choose(self) -> bool:
        """Overlap this batch? The untimed loop first, then the faster, the slower again every RETIME_EVERY."""
        timed = self.seconds_per_step
        if not self.timed:
            return True
        if timed[False] is None or timed[True] is None:
            return timed[False] is not None
        faster = timed[True] < timed[False]
        return faster != (self._batches % RETIME_EVERY == 0)

    def _collect_overlapped(self, act_fn, batch_size: int) -> PaddedBatch:
        worker = _PolicyThread()
        try:
            book, v = self._collect(act_fn, batch_size, worker)
        finally:
            worker.close()
        act_fn.advance(v)
        self.total_vector_steps += v
        return self._gather(book.ends, vector_steps=v, idle_steps=v * self.num_envs - book.recorded)

    def _collect(self, acting, batch_size: int, worker: "_PolicyThread") -> tuple:
        """The double-buffered loop; returns the bookkeeping and the vector steps taken."""
        (env_a, env_b), h, n = self._groups, self.half, self.num_envs
        policy_in = self._first_inputs()
        book = Trajectories(n, batch_size)
        fed = lambda: np.concatenate([policy_in["a"][:h], policy_in["b"][h:]])  # noqa: E731 - what the policy saw
        with nan_observations_named(self.env, book, fed):
            act_b = acting.draw(policy_in["b"], 0)[h:]
            v = 0
            while True:
                acting.poll()
                if v == self._obs.shape[0]:
                    check_episode_lengths(self.env, v, book.first, book.recording, batch_size)
                    self._grow()
                worker.submit(acting.draw, policy_in["a"], v)  # A's a_t while B steps
                term_b, trunc_b = self._record_step(env_b, v, slice(h, n), policy_in["b"], act_b)
                act_a = worker.result()[:h]
                worker.submit(acting.draw, policy_in["b"], v + 1)  # B's next a_t while A steps (unused at the end)
                term_a, trunc_a = self._record_step(env_a, v, slice(0, h), policy_in["a"], act_a)
                v += 1
                book.stepped(v, np.concatenate([term_a, term_b]), np.concatenate([trunc_a, trunc_b]))
                act_b = worker.result()[h:]
                if not book.more():
                    return book, v

    def _first_inputs(self) -> dict:
        """{group: [n, obs_dim] policy input} after the batch's reset, each group's own rows current."""
        (env_a, env_b), h, n = self._groups, self.half, self.num_envs
        policy_in = {g: np.zeros((n, self.obs_dim), self.env.single_observation_space.dtype) for g in "ab"}
        first, self._first = self._first, None
        if first is not None:  # first_reset() reset every sub-env, with the same calls in the same order
            policy_in["a"][:h], policy_in["b"][h:] = first[0][:h], first[0][h:]
        else:
            seeds = [None] * n if self._seed is None else [self._seed + i for i in range(n)]
            policy_in["a"][:h] = reset_envs(env_a, seeds[:h], self.env)
            policy_in["b"][h:] = reset_envs(env_b, seeds[h:], self.env)
        self._seed = None  # seed once, as the plain collector does
        return policy_in

    def _record_step(self, env: gym.vector.VectorEnv, v: int, rows: slice, obs: np.ndarray,
                     actions: np.ndarray) -> tuple:
        """One step of a group: s_t (``obs[rows]``) and a_t stored, the env stepped, r_{t+1} stored and s_{t+1}
        written into ``obs[rows]`` for the group's next policy call; returns (terminated, truncated)."""
        self._obs[v, rows] = obs[rows]
        self._act[v, rows] = actions
        next_obs, rew, terminated, truncated = self.step(env, actions)
        self._rew[v, rows] = rew
        obs[rows] = next_obs
        return terminated, truncated


def _split(env: gym.vector.VectorEnv) -> tuple | None:
    """Two ``SyncVectorEnv`` over the halves of a ``SyncVectorEnv``'s sub-envs (the same objects), or None."""
    if not isinstance(env, gym.vector.SyncVectorEnv) or env.num_envs < 2:
        return None
    if env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP) != AutoresetMode.NEXT_STEP:
        return None
    h = env.num_envs // 2
    return tuple(gym.vector.SyncVectorEnv([lambda sub=sub: sub for sub in subs], copy=env.copy,
                                          autoreset_mode=AutoresetMode.NEXT_STEP)
                 for subs in (env.envs[:h], env.envs[h:]))


class _PolicyThread:
    """A thread that runs one call at a time for the collecting thread, handed over through two plain locks
    (the cheapest wake-up Python has); an exception in the call is raised again by :meth:`result`."""

    def __init__(self):
        self._request, self._done = _thread.allocate_lock(), _thread.allocate_lock()
        self._request.acquire()
        self._done.acquire()
        self._job = self._outcome = None
        self._thread = threading.Thread(target=self._run, name="policy", daemon=True)
        self._thread.start()

    def submit(self, fn, *args) -> None:
        self._job = (fn, args)
        self._request.release()

    def result(self):
        self._done.acquire()
        value, error = self._outcome
        self._outcome = None
        if error is not None:
            raise error
        return value

    def close(self) -> None:
        """Wait for a call still running (its result is dropped), then end the thread."""
        if self._outcome is None and self._job is not None:
            self._done.acquire()
        self._job = None
        self._request.release()
        self._thread.join()

    def _run(self) -> None:
        while True:
            self._request.acquire()
            if self._job is None:
                return
            fn, args = self._job
            try:
                self._outcome = (fn(*args), None)
            except BaseException as exc:  # noqa: BLE001 - handed to the collecting thread
                self._outcome = (None, exc)
            self._job = None
            self._done.release()
