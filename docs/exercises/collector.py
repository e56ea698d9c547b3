"""Exercise: collect a batch of complete trajectories with the current policy (Algorithm 2, step 2).

Copy this file to my_collector.py in the folder you work in (the repository's root, say),
fill in the class, and check it from there:

    python -m experiments.bisect --exercise collector=my_collector:Collector

Contract
--------
Collector(env, seed) -> an object with collect(act, batch_size) -> list of trajectories

- env: a gymnasium vector env with env.num_envs sub-envs, in gymnasium's next-step autoreset mode: after a
  sub-env ends an episode (terminated or truncated), the next env.step only resets it (its action is
  ignored, its reward is 0, its observation is the new episode's first). Record no such step.
- seed: give it to the first env.reset(seed=...) only.
- collect is called once per epoch. act(obs) takes the observations of all sub-envs [num_envs, D] and
  returns one action per sub-env [num_envs].
- It returns complete trajectories with at least batch_size steps in all, each from a reset observation to
  its end, each (obs [L, D], act [L], rew [L], terminated, truncated): obs[t] is the observation act[t] was
  chosen from (s_t, not the one after it), rew[t] the reward that followed it. No episode may carry over
  into the next call: reset the env at the start of every call.
"""
import numpy as np  # noqa: F401


class Collector:
    def __init__(self, env, seed):
        self.env = env
        self.seed = seed

    def collect(self, act, batch_size: int) -> list:
        raise NotImplementedError("step the env with act() until batch_size steps end in complete trajectories")
