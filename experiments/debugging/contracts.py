"""The exercises' contract checks: each part's signature and what it must compute, on small hand-made inputs
whose answers are known (:func:`check_contract`). The first failed check raises :class:`ContractFailure` with
what was expected and what came."""
from __future__ import annotations

import dataclasses
from typing import Callable

import gymnasium as gym
import numpy as np

from agents.reference import parts as reference
from blocs import checks
from blocs.errors import message_line
from blocs.tf1 import tf, tf1


class ContractFailure(Exception):
    """A solution does not do what its exercise asks; the message says what was expected and what came."""


@dataclasses.dataclass
class Report:
    part: str
    passed: list = dataclasses.field(default_factory=list)
    """Names of the contract checks passed, in order."""


def _expect(ok: bool, message: str) -> None:
    if not ok:
        raise ContractFailure(message)


def _call(report: Report, what: str, fn: Callable, *args):
    """Call the learner's code; its exceptions become a failure in the exercise's words."""
    try:
        return fn(*args)
    except ContractFailure:
        raise
    except NotImplementedError as exc:
        text = f" ({exc})" if str(exc) else ""
        raise ContractFailure(f"{what} raised NotImplementedError{text}: fill in the stub first (its docstring "
                              f"says what it must do)") from None
    except Exception as exc:
        text = message_line(exc, empty="")
        raise ContractFailure(f"{what} raised {type(exc).__name__}: {text}") from None


def _close(got, want, atol=1e-5) -> bool:
    got = np.asarray(got, dtype=np.float64)
    return got.shape == np.shape(want) and bool(np.allclose(got, want, atol=atol, rtol=1e-5))


# --- returns ------------------------------------------------------------------------------------------------

def check_returns(fn: Callable, report: Report) -> None:
    rew = np.array([[1.0, 0.0, 2.0], [3.0, 7.0, 7.0]])  # row 1 has one real step; 7s on its padding
    mask = np.array([[1, 1, 1], [1, 0, 0]], np.float32)
    got = _call(report, "returns(rew, mask, gamma=0.5)", fn, rew.copy(), mask.copy(), 0.5)
    got = np.asarray(got)
    _expect(got.shape == rew.shape, f"returns: expected weights of shape {list(rew.shape)} like rew, got shape "
                                    f"{list(got.shape)}")
    _expect(got.dtype.kind == "f", f"returns: expected float weights, got dtype {got.dtype}")
    report.passed.append("shape [N, T] and float dtype")
    _expect(bool(np.all(got[mask == 0] == 0)),
            f"returns: expected 0 on padding (where mask is 0), got row 1 = {got[1].tolist()}")
    report.passed.append("zero on padding")
    want = np.array([[1.5, 1.0, 2.0], [3.0, 0.0, 0.0]])
    if not _close(got, want):
        if np.allclose(got[0], got[0, 0]):  # one value on every step: a return of the whole trajectory
            raise ContractFailure(f"returns: step t must be weighted by the rewards from t on (the reward-to-go), "
                                  f"not the whole trajectory's return: for rew [1, 0, 2] at gamma 0.5 expected "
                                  f"[1.5, 1, 2], got {got[0].tolist()}")
        raise ContractFailure(f"returns: for rew [1, 0, 2] at gamma 0.5 expected Q = [1.5, 1, 2] "
                              f"(Q_t = r_t + gamma Q_(t+1)), got {got[0].tolist()}")
    report.passed.append("the reward-to-go of [1, 0, 2] at gamma 0.5 is [1.5, 1, 2]")
    got = np.asarray(_call(report, "returns(rew, mask, gamma=1)", fn, rew.copy(), mask.copy(), 1.0))
    _expect(_close(got, [[3.0, 2.0, 2.0], [3.0, 0.0, 0.0]]),
            f"returns: at gamma 1 expected [3, 2, 2] for rew [1, 0, 2], got {got[0].tolist()} (use the gamma "
            f"argument, do not fix it)")
    report.passed.append("gamma is the argument's: [3, 2, 2] at gamma 1")


# --- batching -----------------------------------------------------------------------------------------------

def check_batching(fn: Callable, report: Report) -> None:
    t0 = reference.Trajectory(np.array([[1, 1], [2, 2], [3, 3]], np.float32), np.array([1, 0, 1], np.int32),
                    np.array([1.0, 2.0, 3.0]), True, False)
    t1 = reference.Trajectory(np.array([[9, 9]], np.float32), np.array([1], np.int32), np.array([5.0]), False,
                              True)
    batch = _call(report, "batching(trajectories, obs_dim=2)", fn, [t0, t1], 2)
    try:
        reference.check_batch(batch, 2, 2)
    except reference.PartError as exc:
        raise ContractFailure(str(exc).replace("part 'batching': ", "batching: ")) from None
    report.passed.append("obs [N, T, D] float32, act [N, T] int, rew [N, T] float, mask [N, T] float32")
    _expect(_close(batch.mask, [[1, 1, 1], [1, 0, 0]]),
            f"batching: expected mask [[1, 1, 1], [1, 0, 0]] for trajectories of lengths 3 and 1 (real steps "
            f"first, then padding), got {np.asarray(batch.mask).tolist()}")
    report.passed.append("the mask: 1 on real steps, then 0")
    for name, want in (("obs", [[[1, 1], [2, 2], [3, 3]], [[9, 9], [0, 0], [0, 0]]]),
                       ("act", [[1, 0, 1], [1, 0, 0]]), ("rew", [[1, 2, 3], [5, 0, 0]])):
        got = np.asarray(getattr(batch, name))
        _expect(_close(got, want), f"batching: expected {name} {want} (each row's steps in order from its start, "
                                   f"zeros after its end), got {got.tolist()}")
    report.passed.append("every row's steps from its start, aligned with the mask, zero-padded")


# --- loss ---------------------------------------------------------------------------------------------------

def check_loss(fn: Callable, report: Report) -> None:
    logp0 = np.array([[-0.5, -1.0, -2.0], [-0.3, -4.0, -4.0]], np.float32)
    q = np.array([[2.0, 1.0, 7.0], [3.0, 9.0, 9.0]], np.float32)  # 7, 9 and 9 on padding
    mask = np.array([[1, 1, 0], [1, 0, 0]], np.float32)
    graph = tf.Graph()
    with graph.as_default():
        logp = tf1.Variable(logp0, name="logp")
        q_ph = tf1.placeholder(tf.float32, [None, None], name="q_values")
        mask_ph = tf1.placeholder(tf.float32, [None, None], name="mask")
        value = _call(report, "loss(logp, q_values, mask)", fn, tf.identity(logp), q_ph, mask_ph)
        _expect(hasattr(value, "shape") and hasattr(value, "graph"),
                f"loss: expected a graph tensor, got {type(value).__name__}")
        _expect(value.shape.rank == 0, f"loss: expected a scalar (rank 0), got shape {value.shape}")
        report.passed.append("a scalar tensor")
        (grad,) = tf.gradients(value, [logp])
        _expect(grad is not None, "loss: no gradient reaches logp: the loss must depend on logp (stop_gradient "
                                  "belongs on q_values)")
        with tf1.Session(graph=graph) as session:
            session.run(tf1.global_variables_initializer())
            feed = {q_ph: q, mask_ph: mask}
            got_value, got_grad = session.run([value, grad], feed)
            session.run(logp.assign(np.where(mask > 0, logp0, 123.0).astype(np.float32)))
            padded_value = session.run(value, feed)
    want_value = -float(np.sum(mask * logp0 * q) / np.sum(mask))
    want_grad = -mask * q / np.sum(mask)
    _expect(_close(padded_value, got_value),
            f"loss: changing log pi on the padding changed the loss from {got_value:.4g} to {padded_value:.4g}: "
            f"multiply by the mask so that padding counts for nothing")
    report.passed.append("padding does not count")
    _expect(np.all(got_grad[mask == 0] == 0), "loss: the gradient is not 0 on the padding")
    scale = np.sum(got_grad * want_grad) / np.sum(want_grad * want_grad)
    if scale < 0 and _close(got_grad, scale * want_grad, atol=1e-4):
        raise ContractFailure(f"loss: its gradient points the wrong way: minimising it must raise log pi of "
                              f"actions with a positive weight (expected -sum(mask * logp * q) / sum(mask) = "
                              f"{want_value:.4g}, got {got_value:.4g})")
    _expect(scale > 0 and _close(got_grad, scale * want_grad, atol=1e-4),
            f"loss: expected a gradient with respect to logp proportional to -mask * q_values "
            f"({np.round(want_grad, 4).tolist()}), got {np.round(got_grad, 4).tolist()}")
    report.passed.append("its gradient is -mask * q_values / sum(mask) (up to a positive factor)")
    _expect(_close(got_value, want_value, atol=1e-4),
            f"loss: expected -sum(mask * logp * q_values) / sum(mask) = {want_value:.4g}, got {got_value:.4g}")
    report.passed.append("its value is -sum(mask * logp * q_values) / sum(mask)")


# --- placeholders -------------------------------------------------------------------------------------------

def check_placeholders(fn: Callable, report: Report) -> None:
    obs_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
    graph = tf.Graph()
    with graph.as_default():
        ph = _call(report, "placeholders(observation_space, action_space)", fn, obs_space, gym.spaces.Discrete(2))
        try:
            reference.check_placeholders(ph, 4)
        except reference.PartError as exc:
            raise ContractFailure(str(exc).replace("part 'placeholders': ", "")) from None
        report.passed.append("obs [N, T, 4] float32, act [N, T] int32, q_values and mask [N, T] float32")
        for name in ("obs", "act", "q_values", "mask"):
            tensor = getattr(ph, name)
            _expect(tensor.op.type == "Placeholder",
                    f"placeholders.{name}: expected a tf.compat.v1.placeholder (fed each update), got a "
                    f"{tensor.op.type} op")
            dims = tensor.shape.as_list()[:2]
            _expect(dims == [None, None],
                    f"placeholders.{name}: expected unknown N and T ([None, None, ...]: every batch has its own "
                    f"number of trajectories and longest length), got {tensor.shape}")
    report.passed.append("placeholders with N and T left open")


# --- optimizer ----------------------------------------------------------------------------------------------

def check_optimizer(fn: Callable, report: Report) -> None:
    graph = tf.Graph()
    with graph.as_default():
        theta = tf1.Variable([1.0, -2.0], name="theta")
        other = tf1.Variable([0.5], name="not_in_the_list")
        objective = tf.reduce_sum(tf.square(theta)) + tf.reduce_sum(tf.square(other))
        step = _call(report, "optimizer(loss, [theta], lr=0.1)", fn, objective, [theta], 0.1)
        _expect(isinstance(step, (tf.Operation, tf.Tensor)),
                f"optimizer: expected a graph op that takes one step when run, got {type(step).__name__}")
        report.passed.append("a graph op")
        with tf1.Session(graph=graph) as session:
            session.run(tf1.global_variables_initializer())
            before = session.run(objective)
            session.run(step)
            after, other_after = session.run([objective, other])
    _expect(after < before, f"optimizer: one step must lower the loss (minimise it), but {before:.4g} became "
                            f"{after:.4g}")
    report.passed.append("one step lowers the loss")
    _expect(_close(other_after, [0.5]), "optimizer: it changed a variable that was not in the list it was given")
    report.passed.append("only the variables it is given change")


# --- policy -------------------------------------------------------------------------------------------------

def check_policy(fn: Callable, report: Report) -> None:
    num_actions, draws = 3, 6000
    graph = tf.Graph()
    with graph.as_default():
        tf1.set_random_seed(0)
        ph = reference.placeholders(gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32),
                                    gym.spaces.Discrete(num_actions))
        pi = _call(report, "policy(obs, act, num_actions=3, hidden_sizes=(8,))", fn, ph.obs, ph.act, num_actions,
                   (8,))
        try:
            reference.check_policy(pi)
        except reference.PartError as exc:
            raise ContractFailure(str(exc).replace("part 'policy': ", "")) from None
        report.passed.append("logp [N, T] float32, action [N, T] int32 and a list of variables")
        grads = tf.gradients(pi.logp, list(pi.variables))
        _expect(all(g is not None for g in grads),
                "policy: logp must depend on every variable in policy.variables (no gradient reaches "
                f"{[v.name for v, g in zip(pi.variables, grads) if g is None]})")
        report.passed.append("every variable gets a gradient from logp")
        init = tf1.global_variables_initializer()
        with tf1.Session(graph=graph) as session:
            session.run(init)
            obs = np.random.default_rng(0).uniform(-1, 1, (2, 3, 4)).astype(np.float32)
            logps = np.stack([session.run(pi.logp, {ph.obs: obs, ph.act: np.full((2, 3), a, np.int32)})
                              for a in range(num_actions)])
            state = np.repeat(obs[:1, :1], draws, axis=1)  # one state, drawn from `draws` times
            sampled = session.run(pi.action, {ph.obs: state, ph.act: np.zeros((1, draws), np.int32)})
            state_probs = np.exp(logps[:, 0, 0])
    _expect(np.all(logps <= 1e-6), f"policy: logp is log pi(a|s), a log-probability, so it must be <= 0; got "
                                   f"{logps.max():.3g}")
    total = np.exp(logps).sum(axis=0)
    _expect(np.allclose(total, 1.0, atol=1e-4),
            f"policy: pi(a|s) summed over the {num_actions} actions must be 1 in every state, got "
            f"{np.round(total.ravel()[:3], 4).tolist()}... (log_softmax of the logits, not the logits)")
    report.passed.append("pi(.|s) sums to 1 over the actions")
    _expect(sampled.min() >= 0 and sampled.max() < num_actions,
            f"policy: sampled actions must lie in 0..{num_actions - 1}, got {sampled.min()}..{sampled.max()}")
    freq = np.bincount(sampled.ravel(), minlength=num_actions) / draws
    tolerance = 5 * np.sqrt(state_probs * (1 - state_probs) / draws) + 1e-3
    _expect(np.all(np.abs(freq - state_probs) <= tolerance),
            f"policy: the sampled actions must follow pi(.|s): in one state pi gives "
            f"{np.round(state_probs, 3).tolist()}, {draws} draws gave {np.round(freq, 3).tolist()}")
    report.passed.append("actions are sampled from pi(.|s)")


# --- collector ----------------------------------------------------------------------------------------------

class CounterEnv(gym.Env):
    """A sub-env whose observation is (step in the episode, episode length) and whose reward names the step
    and the action: 100 t + a + 1. Episodes last 1 to 7 steps (drawn from its generator); those of 7 steps
    end truncated, the others terminated."""

    metadata = {"render_modes": []}
    observation_space = gym.spaces.Box(0.0, 10.0, shape=(2,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.length = 0, int(self.np_random.integers(1, 8))
        return np.array([self.t, self.length], np.float32), {}

    def step(self, action):
        reward = 100.0 * self.t + int(action) + 1.0
        self.t += 1
        end = self.t >= self.length
        return (np.array([self.t, self.length], np.float32), reward, end and self.length != 7,
                end and self.length == 7, {})


def check_collector(fn: Callable, report: Report) -> None:
    env = gym.vector.SyncVectorEnv([CounterEnv for _ in range(3)])
    calls = []

    def act(obs):
        obs = np.asarray(obs)
        _expect(obs.shape == (3, 2), f"collector: act() takes the observations of all sub-envs, [3, 2] here, got "
                                     f"shape {list(obs.shape)}")
        calls.append(len(obs))
        return (obs[:, 0].astype(np.int32) + 1) % 2  # a_t is a function of s_t, so the batch can be checked

    try:
        collector = _call(report, "the collector's constructor (env, seed=0)", fn, env, 0)
        _expect(callable(getattr(collector, "collect", None)), "collector: expected an object with a method "
                                                                "collect(act, batch_size)")
        for call in (1, 2):
            items = reference.as_trajectories(_call(report, f"collect(act, batch_size=40), call {call}",
                                                    collector.collect, act, 40))
            try:
                checks.trajectories(items, 2, where=f"collect() call {call}")
            except checks.CheckError as exc:
                raise ContractFailure(f"collector: {exc}") from None
            if call == 1:
                report.passed.append("a list of (obs [L, 2], act [L], rew [L], terminated, truncated)")
            _expect(sum(len(tr.act) for tr in items) >= 40,
                    f"collector: expected at least batch_size = 40 steps, got {sum(len(tr.act) for tr in items)}")
            for i, tr in enumerate(items):
                _check_episode(tr, f"collector: call {call}, trajectory {i}")
        report.passed.append("complete trajectories from a reset, s_t with a_t and the reward that followed")
        report.passed.append("no autoreset step recorded, no episode carried over between calls")
    finally:
        env.close()


def _check_episode(tr, where: str) -> None:
    """One trajectory of a CounterEnv: a whole episode from its reset, s_t with a_t, the reward that followed
    and the env's flags."""
    obs = np.asarray(tr.obs)
    if np.array_equal(obs[:, 0], np.arange(1, len(obs) + 1)):
        raise ContractFailure(f"{where}: obs[t] must be s_t, the observation a_t was chosen from; "
                              f"got s_(t+1), the one that came after it")
    _expect(obs[0, 0] == 0, f"{where} starts at step {obs[0, 0]:g} of an episode: every trajectory "
                            f"must start at a reset observation (no episode carried over or cut)")
    _expect(np.array_equal(obs[:, 0], np.arange(len(obs))),
            f"{where}: expected the steps 0..{len(obs) - 1} of one episode in order, got observations "
            f"of steps {obs[:, 0].astype(int).tolist()}")
    length = int(obs[0, 1])
    _expect(len(obs) == length, f"{where} has {len(obs)} steps, its episode had {length}: record every "
                                f"step from the reset to the end, and only those")
    _expect(np.array_equal(np.asarray(tr.act), (obs[:, 0].astype(int) + 1) % 2),
            f"{where}: act[t] must be the action act() returned for obs[t]")
    _expect(_close(tr.rew, 100.0 * obs[:, 0] + np.asarray(tr.act) + 1.0),
            f"{where}: rew[t] must be the reward of the step that took act[t] from obs[t]")
    _expect(bool(tr.truncated) == (length == 7) and bool(tr.terminated) == (length != 7),
            f"{where}: terminated and truncated must be the env's flags at the episode's last step")


CHECKS = {"returns": check_returns, "batching": check_batching, "loss": check_loss,
          "placeholders": check_placeholders, "optimizer": check_optimizer, "policy": check_policy,
          "collector": check_collector}


def check_contract(part: str, fn: Callable) -> Report:
    """Every contract check of ``part`` on ``fn``; ContractFailure at the first that fails."""
    report = Report(part)
    CHECKS[part](fn, report)
    return report
