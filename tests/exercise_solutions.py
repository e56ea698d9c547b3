"""Solutions of the exercises, for their tests only (the project ships none): for every part one that is
right and one with a typical mistake. Importable by the bisect's worker processes; the module imports no
TensorFlow (the graph parts' solutions import it when called), as a learner's solution of a numpy part need not."""
import numpy as np

from agents.reference import numpy_parts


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
    return numpy_parts.Batch(obs, act, rew, mask)


def batching_front_padded(trajectories, obs_dim):
    """Wrong: padding before the steps, the mask still at the front (steps and mask misaligned)."""
    good = batching(trajectories, obs_dim)
    obs, act, rew = np.zeros_like(good.obs), np.zeros_like(good.act), np.zeros_like(good.rew)
    for i, tr in enumerate(trajectories):
        steps = len(tr[1])
        obs[i, -steps:], act[i, -steps:] = tr[0], tr[1]
        rew[i, :steps] = tr[2]
    return numpy_parts.Batch(obs, act, rew, good.mask)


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
    from agents.reference import parts as reference_parts
    from blocs.tf1 import tf, tf1

    dim = observation_space.shape[0]
    steps = [None, None]
    return reference_parts.Placeholders(tf1.placeholder(tf.float32, [None, None, dim]),
                                        tf1.placeholder(tf.int32, steps), tf1.placeholder(tf.float32, steps),
                                        tf1.placeholder(tf.float32, steps))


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


def _policy(obs, act, num_actions, hidden_sizes, normalise=True, stale=False, greedy=False):
    from agents.reference import parts as reference_parts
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
        if greedy:
            action = tf.reshape(tf.argmax(sampling_logits, axis=-1, output_type=tf.int32), shape)
        else:
            action = tf.reshape(tf.random.categorical(sampling_logits, 1, dtype=tf.int32), shape)
    return reference_parts.Policy(logp, action, tf1.trainable_variables(scope.name + "/"))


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



# --- more wrong parts: one for every contract check (tests/commands/test_exercises.py, WRONG) -------------------
def returns_one_column(rew, mask, gamma):
    """Wrong: one weight per trajectory, [N, 1]."""
    return returns_full(rew, mask, gamma)[:, :1]


def returns_integers(rew, mask, gamma):
    """Wrong: the weights rounded to integers."""
    return returns(rew, mask, gamma).astype(np.int64)


def returns_unmasked(rew, mask, gamma):
    """Wrong: the rewards masked, the weights not, so the padding gets the last real step's discounted sum."""
    q = np.zeros(rew.shape)
    running = np.zeros(rew.shape[0])
    for t in range(rew.shape[1] - 1, -1, -1):
        running = rew[:, t] * mask[:, t] + gamma * running
        q[:, t] = running + (1 - mask[:, t])
    return q


def returns_padding_leaks(rew, mask, gamma):
    """Wrong: the weights masked, the rewards not: the padding's rewards flow into the real steps before it."""
    q = np.zeros(rew.shape)
    running = np.zeros(rew.shape[0])
    for t in range(rew.shape[1] - 1, -1, -1):
        running = rew[:, t] + gamma * running
        q[:, t] = running * mask[:, t]
    return q


def returns_forward(rew, mask, gamma):
    """Wrong: the rewards up to t, summed from the start (the past, not the future)."""
    return np.cumsum(rew * mask, axis=1) * mask


def returns_fixed_gamma(rew, mask, gamma):
    """Wrong: gamma fixed at 0.5 whatever the argument says."""
    return returns(rew, mask, 0.5)


def batching_no_mask(trajectories, obs_dim):
    """Wrong: a mask of ones, the padding counted as real steps."""
    good = batching(trajectories, obs_dim)
    return good._replace(mask=np.ones_like(good.mask))


def batching_float_actions(trajectories, obs_dim):
    """Wrong: the actions as floats."""
    good = batching(trajectories, obs_dim)
    return good._replace(act=good.act.astype(np.float32))


def loss_numpy(logp, q_values, mask):
    """Wrong: a number, not a graph tensor."""
    return 0.0


def loss_per_step(logp, q_values, mask):
    """Wrong: the loss of every step, never summed."""
    from blocs.tf1 import tf

    return -logp * tf.stop_gradient(q_values) * mask


def loss_stop_gradient_on_logp(logp, q_values, mask):
    """Wrong: stop_gradient on logp, so nothing is learned."""
    from blocs.tf1 import tf

    return tf.reduce_sum(-tf.stop_gradient(logp) * q_values * mask) / tf.reduce_sum(mask)


def loss_unmasked(logp, q_values, mask):
    """Wrong: the padding's log pi counts."""
    from blocs.tf1 import tf

    return tf.reduce_sum(-logp * tf.stop_gradient(q_values)) / tf.reduce_sum(mask)


def loss_exp_logp(logp, q_values, mask):
    """Wrong: pi = exp(log pi) in place of log pi, masked correctly (exp overflows at a large log pi)."""
    from blocs.tf1 import tf

    return tf.reduce_sum(-tf.exp(logp) * tf.stop_gradient(q_values) * mask) / tf.reduce_sum(mask)


def loss_gradient_on_padding(logp, q_values, mask):
    """Wrong: a term whose value is 0 but whose gradient is 1 on the padding."""
    from blocs.tf1 import tf

    return loss(logp, q_values, mask) + tf.reduce_sum((1 - mask) * (logp - tf.stop_gradient(logp)))


def loss_unweighted(logp, q_values, mask):
    """Wrong: the weights forgotten, every real step's log pi raised alike."""
    from blocs.tf1 import tf

    return -tf.reduce_sum(logp * mask) / tf.reduce_sum(mask)


def loss_mean_over_all_steps(logp, q_values, mask):
    """Wrong: divided by N * T (padding included) instead of the number of real steps."""
    from blocs.tf1 import tf

    return tf.reduce_sum(-logp * tf.stop_gradient(q_values) * mask) / tf.cast(tf.size(mask), tf.float32)


def placeholders_identity(observation_space, action_space):
    """Wrong: obs is an op computed from a placeholder, not the placeholder that is fed."""
    from blocs.tf1 import tf

    good = placeholders(observation_space, action_space)
    return good._replace(obs=tf.identity(good.obs))


def placeholders_one_trajectory(observation_space, action_space):
    """Wrong: N fixed at 1."""
    from blocs.tf1 import tf, tf1

    good = placeholders(observation_space, action_space)
    return good._replace(mask=tf1.placeholder(tf.float32, [1, None]))


def optimizer_none(loss_value, variables, lr):
    """Wrong: builds the op and returns nothing."""
    optimizer(loss_value, variables, lr)


def optimizer_every_variable(loss_value, variables, lr):
    """Wrong: var_list forgotten, so every trainable variable moves."""
    from blocs.tf1 import tf1

    return tf1.train.AdamOptimizer(lr).minimize(loss_value)


def policy_no_variables(obs, act, num_actions, hidden_sizes):
    """Wrong: the variables' names in place of the variables."""
    good = policy(obs, act, num_actions, hidden_sizes)
    return good._replace(variables=[v.name for v in good.variables])


def policy_unused_variable(obs, act, num_actions, hidden_sizes):
    """Wrong: a variable in the list that logp does not use."""
    from blocs.tf1 import tf1

    good = policy(obs, act, num_actions, hidden_sizes)
    with tf1.variable_scope("my_policy_extra"):
        extra = tf1.get_variable("unused", [1])
    return good._replace(variables=[*good.variables, extra])


def policy_shifted_logp(obs, act, num_actions, hidden_sizes):
    """Wrong: log-softmax minus one: every value is <= 0, but pi no longer sums to 1."""
    good = policy(obs, act, num_actions, hidden_sizes)
    return good._replace(logp=good.logp - 1.0)


def policy_actions_out_of_range(obs, act, num_actions, hidden_sizes):
    """Wrong: the actions numbered from 1."""
    good = policy(obs, act, num_actions, hidden_sizes)
    return good._replace(action=good.action + 1)


def policy_greedy(obs, act, num_actions, hidden_sizes):
    """Wrong: always the action with the largest logit, never sampled."""
    return _policy(obs, act, num_actions, hidden_sizes, greedy=True)


class _Edited(Collector):
    """A right collector whose trajectories are edited by :meth:`edit` before they are returned."""

    def collect(self, act, batch_size):  # a larger budget, so that the edits leave enough steps
        return [self.edit(*tr) for tr in super().collect(act, 3 * batch_size)]

    def edit(self, obs, act, rew, terminated, truncated):
        return [obs, act, rew, terminated, truncated]


class CollectorOneEnvAtATime(Collector):
    """Wrong: act() is called on one sub-env's observation at a time."""

    def collect(self, act, batch_size):
        return super().collect(lambda obs: np.concatenate([act(o) for o in obs]), batch_size)


class CollectorNoCollect:
    """Wrong: the method is called run."""

    def __init__(self, env, seed):
        self.inner = Collector(env, seed)

    def run(self, act, batch_size):
        return self.inner.collect(act, batch_size)


class CollectorFloatActions(_Edited):
    """Wrong: the actions stored as floats."""

    def edit(self, obs, act, rew, terminated, truncated):
        return [obs, act.astype(np.float32), rew, terminated, truncated]


class CollectorShort(Collector):
    """Wrong: stops at half the budget."""

    def collect(self, act, batch_size):
        return super().collect(act, 1)


class CollectorLastSteps(_Edited):
    """Wrong: drops the first two steps of an episode of four steps or more."""

    def edit(self, obs, act, rew, terminated, truncated):
        if len(act) >= 4:
            obs, act, rew = obs[2:], act[2:], rew[2:]
        return [obs, act, rew, terminated, truncated]


class CollectorSwapped(_Edited):
    """Wrong: steps 1 and 2 of an episode in the wrong order."""

    def edit(self, obs, act, rew, terminated, truncated):
        if len(act) >= 3:
            order = [0, 2, 1, *range(3, len(act))]
            obs, act, rew = obs[order], act[order], rew[order]
        return [obs, act, rew, terminated, truncated]


class CollectorDropsLast(_Edited):
    """Wrong: the last step of an episode is not recorded."""

    def edit(self, obs, act, rew, terminated, truncated):
        if len(act) >= 2:
            obs, act, rew = obs[:-1], act[:-1], rew[:-1]
        return [obs, act, rew, terminated, truncated]


class CollectorOtherAction(_Edited):
    """Wrong: stores the action that was not taken."""

    def edit(self, obs, act, rew, terminated, truncated):
        return [obs, (1 - act).astype(np.int32), rew, terminated, truncated]


class CollectorNoReward(_Edited):
    """Wrong: the rewards left at 0."""

    def edit(self, obs, act, rew, terminated, truncated):
        return [obs, act, np.zeros_like(rew), terminated, truncated]


class CollectorSwappedFlags(_Edited):
    """Wrong: terminated and truncated swapped."""

    def edit(self, obs, act, rew, terminated, truncated):
        return [obs, act, rew, truncated, terminated]


def loss_per_trajectory(logp, q_values, mask):
    """Right too: the essay's normaliser, 1/|D|, the number of trajectories."""
    from blocs.tf1 import tf

    return tf.reduce_sum(-logp * tf.stop_gradient(q_values) * mask) / tf.cast(tf.shape(mask)[0], tf.float32)

