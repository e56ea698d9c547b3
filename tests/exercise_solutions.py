"""Solutions of the exercises, for their tests only (the project ships none): for every part one that is
right and one with a typical mistake. Importable by the bisect's worker processes."""
import numpy as np

from agents import reference


# --- returns ----------------------------------------------------------------------------------------------
def returns(rew, mask, gamma):
    q = np.zeros(rew.shape)
    running = np.zeros(rew.shape[0])
    for t in range(rew.shape[1] - 1, -1, -1):
        running = rew[:, t] * mask[:, t] + gamma * running
        q[:, t] = running * mask[:, t]
    return q


def returns_full(rew, mask, gamma):
    """Wrong: the whole trajectory's return on every step (Algorithm 1's weight, not the reward-to-go)."""
    discounts = gamma ** np.arange(rew.shape[1])
    return (rew * mask * discounts).sum(axis=1, keepdims=True) * mask


# --- batching ---------------------------------------------------------------------------------------------
def batching(trajectories, obs_dim):
    length = max(len(tr[1]) for tr in trajectories)
    n = len(trajectories)
    obs, act = np.zeros((n, length, obs_dim), np.float32), np.zeros((n, length), np.int64)
    rew, mask = np.zeros((n, length)), np.zeros((n, length), np.float32)
    for i, tr in enumerate(trajectories):
        steps = len(tr[1])
        obs[i, :steps], act[i, :steps], rew[i, :steps], mask[i, :steps] = tr[0], tr[1], tr[2], 1
    return reference.Batch(obs, act, rew, mask)


def batching_front_padded(trajectories, obs_dim):
    """Wrong: padding before the steps, the mask still at the front (steps and mask misaligned)."""
    good = batching(trajectories, obs_dim)
    obs, act, rew = np.zeros_like(good.obs), np.zeros_like(good.act), np.zeros_like(good.rew)
    for i, tr in enumerate(trajectories):
        steps = len(tr[1])
        obs[i, -steps:], act[i, -steps:] = tr[0], tr[1]
        rew[i, :steps] = tr[2]
    return reference.Batch(obs, act, rew, good.mask)


# --- loss -------------------------------------------------------------------------------------------------
def loss(logp, q_values, mask):
    from blocs.tf1 import tf

    return tf.reduce_sum(-logp * tf.stop_gradient(q_values) * mask) / tf.reduce_sum(mask)


def loss_ascending(logp, q_values, mask):
    """Wrong: the minus sign is lost, so minimising it lowers the return."""
    from blocs.tf1 import tf

    return tf.reduce_sum(logp * q_values * mask) / tf.reduce_sum(mask)


# --- placeholders -----------------------------------------------------------------------------------------
def placeholders(observation_space, action_space):
    from blocs.tf1 import tf, tf1

    dim = observation_space.shape[0]
    return reference.Placeholders(tf1.placeholder(tf.float32, [None, None, dim]), tf1.placeholder(tf.int32, [None, None]),
                                  tf1.placeholder(tf.float32, [None, None]), tf1.placeholder(tf.float32, [None, None]))


def placeholders_float_actions(observation_space, action_space):
    """Wrong: the actions as floats."""
    from blocs.tf1 import tf, tf1

    good = placeholders(observation_space, action_space)
    return good._replace(act=tf1.placeholder(tf.float32, [None, None]))


# --- optimizer --------------------------------------------------------------------------------------------
def optimizer(loss_value, variables, lr):
    from blocs.tf1 import tf1

    return tf1.train.AdamOptimizer(lr).minimize(loss_value, var_list=variables)


def optimizer_ascending(loss_value, variables, lr):
    """Wrong: climbs the loss."""
    from blocs.tf1 import tf1

    return tf1.train.AdamOptimizer(lr).minimize(-loss_value, var_list=variables)


# --- policy -----------------------------------------------------------------------------------------------
def _logits(obs, weights):
    """The MLP: tanh hidden layers, linear output; ``weights`` is [w0, b0, w1, b1, ...]."""
    from blocs.tf1 import tf

    x = tf.reshape(obs, [-1, int(obs.shape[-1])])
    layers = list(zip(weights[::2], weights[1::2]))
    for i, (w, b) in enumerate(layers):
        x = x @ w + b
        if i < len(layers) - 1:
            x = tf.tanh(x)
    return x


def _policy(obs, act, num_actions, hidden_sizes, normalise=True, stale=False):
    from blocs.tf1 import tf, tf1

    with tf1.variable_scope("my_policy") as scope:
        sizes = [int(obs.shape[-1]), *hidden_sizes, num_actions]
        weights = []
        for i in range(len(sizes) - 1):
            weights.append(tf1.get_variable(f"w{i}", [sizes[i], sizes[i + 1]],
                                            initializer=tf1.glorot_uniform_initializer()))
            weights.append(tf1.get_variable(f"b{i}", [sizes[i + 1]], initializer=tf1.zeros_initializer()))
        logits = _logits(obs, weights)
        if stale:  # a copy of the initial parameters, never trained, samples the actions
            frozen = [tf1.Variable(w.initial_value, trainable=False, name=f"frozen{i}")
                      for i, w in enumerate(weights)]
            sampling_logits = _logits(obs, frozen)
        else:
            sampling_logits = logits
        shape = tf.shape(obs)[:2]
        scores = tf.nn.log_softmax(logits) if normalise else logits
        logp = tf.gather(tf.reshape(scores, tf.concat([shape, [num_actions]], 0)), act, axis=2, batch_dims=2)
        action = tf.reshape(tf.random.categorical(sampling_logits, 1, dtype=tf.int32), shape)
    return reference.Policy(logp, action, tf1.trainable_variables(scope.name + "/"))


def policy(obs, act, num_actions, hidden_sizes):
    return _policy(obs, act, num_actions, hidden_sizes)


def policy_logits_as_logp(obs, act, num_actions, hidden_sizes):
    """Wrong: the logit of the action taken in place of its log-probability (no log-softmax)."""
    return _policy(obs, act, num_actions, hidden_sizes, normalise=False)


def policy_stale_sampler(obs, act, num_actions, hidden_sizes):
    """Wrong, silently: actions are drawn from a frozen copy of the initial parameters, so every batch comes
    from the untrained policy. Every contract check passes (at the start both are the same policy); only
    learning shows it."""
    return _policy(obs, act, num_actions, hidden_sizes, stale=True)


# --- collector --------------------------------------------------------------------------------------------
class Collector:
    def __init__(self, env, seed):
        self.env, self.seed = env, seed

    def collect(self, act, batch_size):
        obs, _ = self.env.reset(seed=self.seed)
        self.seed = None
        n = self.env.num_envs
        open_steps = [[] for _ in range(n)]
        keep = [True] * n
        skip = [False] * n
        done, total = [], 0
        while total < batch_size or any(keep):
            actions = act(obs)
            next_obs, rew, term, trunc, _ = self.env.step(actions)
            busy = sum(len(s) for s, k in zip(open_steps, keep) if k)
            for i in range(n):
                if skip[i]:
                    skip[i], keep[i] = False, total + busy < batch_size
                    continue
                if keep[i]:
                    open_steps[i].append((self.recorded(obs, next_obs)[i], actions[i], rew[i]))
                if term[i] or trunc[i]:
                    if keep[i]:
                        o, a, r = (np.array(x) for x in zip(*open_steps[i]))
                        done.append([o.astype(np.float32), a.astype(np.int32), r, bool(term[i]), bool(trunc[i])])
                        total += len(a)
                    open_steps[i], keep[i], skip[i] = [], False, True
            obs = next_obs
        return done

    def recorded(self, obs, next_obs):
        """The observation stored with the actions just taken: s_t, the one they were chosen from."""
        return obs


class CollectorNextObs(Collector):
    """Wrong: stores the observation that came after a_t (s_(t+1)) with it."""

    def recorded(self, obs, next_obs):
        return next_obs

