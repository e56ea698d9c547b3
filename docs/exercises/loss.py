"""Exercise: the pseudo-loss whose gradient is the policy gradient (the essay's Algorithm 2, steps 4-5).

Copy this file to my_loss.py in the folder you work in (the repository's root, say),
fill in the function, and check it from there:

    python -m experiments.bisect --exercise loss=my_loss:loss

Contract
--------
loss(logp, q_values, mask) -> a scalar float32 graph tensor, to be minimised

- logp:     [N, T] float32 tensor, log pi(a_t|s_t) of every step of every trajectory (it depends on the
            policy's variables: the gradient flows through it).
- q_values: [N, T] float32 placeholder, the weight of each step (the reward-to-go). It is data, not a
            function of the parameters: no gradient should flow into it.
- mask:     [N, T] float32 placeholder, 1 on real steps and 0 on padding.

Minimising the loss must move the parameters along the estimate of grad J: the sum over the real steps of
grad log pi(a_t|s_t) * Q_t, divided either by the number of real steps (this project's choice: the step size
then does not grow with the length of the trajectories) or by the number of trajectories (the essay's 1/|D|);
the check accepts both, and nothing else. Padding must count for nothing, whatever logp holds there. Its value
on its own says little about learning: only its gradient matters.
"""
from blocs.tf1 import tf, tf1  # noqa: F401  (TensorFlow as the project imports it: tf.compat.v1 is tf1)


def loss(logp, q_values, mask):
    raise NotImplementedError("the pseudo-loss of the contract above is not written yet")
