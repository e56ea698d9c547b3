"""A baseline written outside the project, loaded with ``--baseline tests.user_baselines:median``."""
import numpy as np

from blocs.baselines import Baseline
from blocs.metrics import BASELINE_VALUE, Metric

ABOVE_MEDIAN = Metric("above_median", "baseline/above_median", "share of real steps whose weight exceeds b")


class Median(Baseline):
    """Subtract the median of the raw weights over the batch's real steps."""

    name = "median"
    fed_metrics = (BASELINE_VALUE, ABOVE_MEDIAN)

    def weights(self, raw, batch):
        return raw - np.median(raw[batch.mask > 0]) * batch.mask

    def batch_metrics(self, raw, weights, batch):
        real = batch.mask > 0
        return {BASELINE_VALUE: float(np.median(raw[real])), ABOVE_MEDIAN: float(np.mean(weights[real] > 0))}


def median(config):
    return Median()


def not_a_baseline(config):
    return "median"


class Broken(Median):
    """Median with one promise broken in the hook ``hook`` (each factory below picks one); ``after`` calls of
    that hook keep the promise first."""

    def __init__(self, hook: str, result, after: int = 0):
        self.hook, self.result, self.after, self.calls = hook, result, after, 0

    def _broken(self, hook: str) -> bool:
        if hook != self.hook:
            return False
        self.calls += 1
        return self.calls > self.after

    def _give(self):
        if isinstance(self.result, BaseException):
            raise self.result
        return self.result(self) if callable(self.result) else self.result

    def weights(self, raw, batch):
        return self._give_for(raw) if self._broken("weights") else super().weights(raw, batch)

    def _give_for(self, raw):
        given = self._give()
        return given(raw) if callable(given) else given

    def batch_metrics(self, raw, weights, batch):
        return self._give() if self._broken("batch_metrics") else super().batch_metrics(raw, weights, batch)

    def after_update(self, batch):
        if self._broken("after_update"):
            self._give()

    def build(self, graph):
        if self._broken("build"):
            self._give()

    def start(self, session):
        if self._broken("start"):
            self._give()


def _short(baseline):
    return lambda raw: raw[:, :-1]


def _nan(baseline):
    return lambda raw: raw * np.nan


short_weights = lambda config: Broken("weights", _short)  # noqa: E731
none_weights = lambda config: Broken("weights", None)  # noqa: E731
list_weights = lambda config: Broken("weights", lambda b: lambda raw: raw.tolist())  # noqa: E731
scalar_weights = lambda config: Broken("weights", 1.0)  # noqa: E731
raising_weights = lambda config: Broken("weights", ValueError("median of nothing"))  # noqa: E731
exiting_weights = lambda config: Broken("weights", SystemExit(0))  # noqa: E731
interrupting_weights = lambda config: Broken("weights", KeyboardInterrupt("enough"))  # noqa: E731
interrupting_weights_at_3 = lambda config: Broken("weights", KeyboardInterrupt("enough"), after=2)  # noqa: E731
nan_weights_at_5 = lambda config: Broken("weights", _nan, after=4)  # noqa: E731
text_metric = lambda config: Broken("batch_metrics", lambda b: {BASELINE_VALUE: "high", ABOVE_MEDIAN: 0.5})  # noqa
string_key_metric = lambda config: Broken("batch_metrics", lambda b: {"baseline_value": 1.0})  # noqa: E731
missing_metric = lambda config: Broken("batch_metrics", lambda b: {BASELINE_VALUE: 1.0})  # noqa: E731
raising_after_update = lambda config: Broken("after_update", RuntimeError("fit failed"))  # noqa: E731
raising_build = lambda config: Broken("build", RuntimeError("no graph"))  # noqa: E731
interrupting_build = lambda config: Broken("build", KeyboardInterrupt())  # noqa: E731
raising_start = lambda config: Broken("start", RuntimeError("no session"))  # noqa: E731


class ShadowsLoss(Median):
    fed_metrics = (BASELINE_VALUE, Metric("loss", "baseline/loss", "a key the run already has"))


def shadows_loss(config):
    return ShadowsLoss()


def raising_factory(config):
    raise RuntimeError("factory broke")


def no_argument_factory():
    return Median()


def exiting_factory(config):
    raise SystemExit(3)


def interrupting_factory(config):
    raise KeyboardInterrupt("not now")


class SignalsItself(Median):
    """Median whose hook ``hook`` sends ``count`` SIGINTs to its own process, as a Ctrl-C arriving while the
    user's code runs: a stop by signal, not a failure of the baseline."""

    def __init__(self, hook: str, count: int, after: int = 0):
        self.hook, self.count, self.after, self.calls = hook, count, after, 0

    def _signal(self, hook: str) -> None:
        import os
        import signal
        import time

        if hook == self.hook:
            self.calls += 1
            if self.calls == self.after + 1:
                for _ in range(self.count):
                    os.kill(os.getpid(), signal.SIGINT)
                    time.sleep(0.05)  # each one handled before the next

    def build(self, graph):
        self._signal("build")

    def weights(self, raw, batch):
        self._signal("weights")
        return super().weights(raw, batch)


ctrl_c_in_build = lambda config: SignalsItself("build", 1)  # noqa: E731
two_ctrl_c_in_weights_at_3 = lambda config: SignalsItself("weights", 2, after=2)  # noqa: E731
nan_weights = lambda config: Broken("weights", _nan)  # noqa: E731


class InPlace(Median):
    """Median whose hook ``hook`` writes into what it is given (``change(raw, weights, batch)``)."""

    def __init__(self, hook: str, change):
        self.hook, self.change = hook, change

    def weights(self, raw, batch):
        if self.hook == "weights":
            return self.change(raw, None, batch)
        return super().weights(raw, batch)

    def batch_metrics(self, raw, weights, batch):
        if self.hook == "batch_metrics":
            self.change(raw, weights, batch)
        return super().batch_metrics(raw, weights, batch)

    def feed(self, batch):
        if self.hook == "feed":
            self.change(None, None, batch)
        return {}

    def after_update(self, batch):
        if self.hook == "after_update":
            self.change(None, None, batch)


def _centre_in_place(raw, weights, batch):
    raw -= raw.mean()
    return raw


def _zero_rewards(raw, weights, batch):
    batch.rew[:] = 0.0
    return raw - np.median(raw[batch.mask > 0]) * batch.mask


def _scale_obs(raw, weights, batch):
    batch.obs[..., 0] *= 2.0


def _double_weights(raw, weights, batch):
    np.multiply(weights, 2.0, out=weights)


def _clip_mask(raw, weights, batch):
    np.minimum(batch.mask, 0.5, out=batch.mask)


centres_raw_in_place = lambda config: InPlace("weights", _centre_in_place)  # noqa: E731
zeroes_batch_rewards = lambda config: InPlace("weights", _zero_rewards)  # noqa: E731
doubles_weights_in_metrics = lambda config: InPlace("batch_metrics", _double_weights)  # noqa: E731
scales_obs_in_feed = lambda config: InPlace("feed", _scale_obs)  # noqa: E731
clips_mask_after_update = lambda config: InPlace("after_update", _clip_mask)  # noqa: E731


def builtin(name):
    """A factory of the built-in baseline ``name`` loaded as a user's would be (so through the guard)."""
    def make(config):
        from blocs.baselines.registry import factory

        return factory(name)(config)
    return make


guarded_value, guarded_mean = builtin("value"), builtin("mean")


def _nan_on_padding(baseline):
    return lambda raw: np.where(raw == 0, np.nan, raw)  # the padding (and any real 0, none on CartPole)


def _centred_everywhere(baseline):
    return lambda raw: raw - raw.mean()  # not multiplied by the mask: the padding moves too


nan_on_padding = lambda config: Broken("weights", _nan_on_padding)  # noqa: E731
padding_not_zero = lambda config: Broken("weights", _centred_everywhere)  # noqa: E731
