"""Parts a part author might write, for the bisect's tests of what it accepts and how it names a fault.
Importable by the bisect's worker processes."""
from agents.reference import parts as reference_parts
from agents.reference.parts import Collector


class ListCollector(Collector):
    """Honest: the reference's trajectories, each a list instead of a tuple, handed over as a generator."""

    def collect(self, act, batch_size):
        return (list(trajectory) for trajectory in super().collect(act, batch_size))


def loss_without_gradient(logp, q_values, mask):
    """The pseudo-loss with stop_gradient on the wrong factor: nothing flows back to the policy."""
    from blocs.tf1 import tf

    return -tf.reduce_sum(mask * tf.stop_gradient(logp) * q_values) / tf.reduce_sum(mask)


def policy_without_gradient(obs, act, num_actions, hidden_sizes):
    """The reference's policy with its log-probabilities cut off from the variables."""
    from blocs.tf1 import tf

    pi = reference_parts.policy(obs, act, num_actions, hidden_sizes)
    return reference_parts.Policy(logp=tf.stop_gradient(pi.logp), action=pi.action, variables=pi.variables)


def optimizer_without_variables(loss_value, variables, lr):
    """Minimises over no variables: the optimizer's own fault."""
    from blocs.tf1 import tf1

    return tf1.train.AdamOptimizer(lr).minimize(loss_value, var_list=[])
