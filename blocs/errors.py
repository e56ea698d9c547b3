"""Errors a user can fix: command-line entry points print them on one line and exit with code 2."""
import re
import signal
import threading

NUMERICS_MARK = "NaN/Inf guard on"
"""Prefix of every graph-side ``check_numerics`` message; the tensor's name follows it."""


class UsageError(Exception):
    """A problem with what the user asked for (a flag, a config value, an env id), with the fix in its text."""


class ConfigError(UsageError, ValueError):
    """A hyperparameter outside its allowed range; the message names the field, the value and the range."""


class CheckpointError(UsageError):
    """A checkpoint that is missing, unreadable, or does not fit the graph its config builds."""


class WriteError(UsageError):
    """A file could not be written (a full disk, a read-only folder...); the message names the file and why."""

    def __init__(self, path: str, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"cannot write {path}: {reason}")


class UserCodeError(UsageError):
    """Code the user handed in (a plug-in baseline, an env, a bisect part, an exercise) broke its promise: it
    raised, exited, or returned what it must not. The message names the user's object and the promise; before
    training it is a usage error (exit 2), during training a training failure with the completed epochs kept."""


class SignalInterrupt(KeyboardInterrupt):
    """The KeyboardInterrupt of a real Ctrl-C: what the project's own signal handlers raise (SIGTERM raises
    ``experiments.cli.stopping.Stopped``, a subclass). A plain KeyboardInterrupt caught around user code is that
    code's own ``raise KeyboardInterrupt`` (see :func:`stopped_by_signal`): its failure, not a stop."""

    signum = signal.SIGINT


def marks_interrupts(handler):
    """Mark a signal handler as one that raises only :class:`SignalInterrupt` (or nothing): while it is
    SIGINT's handler, a plain KeyboardInterrupt cannot have come from a signal."""
    handler.marks_interrupts = True
    return handler


def stopped_by_signal(exc: BaseException) -> bool:
    """Whether ``exc`` is a stop by signal: a KeyboardInterrupt that the code running did not raise itself.
    Marked ones (:class:`SignalInterrupt`) are; a plain one is not when no signal can have raised it: outside
    the main thread (Python runs signal handlers there only), or while SIGINT is ignored, at its default
    action, or handled by a marked handler. Under any other handler (Python's own, where no command set one
    up, as in a library call) it may be a Ctrl-C, so it is taken for one."""
    if not isinstance(exc, KeyboardInterrupt):
        return False
    if isinstance(exc, SignalInterrupt):
        return True
    if threading.current_thread() is not threading.main_thread():
        return False
    handler = signal.getsignal(signal.SIGINT)
    return not (handler in (signal.SIG_IGN, signal.SIG_DFL, None) or getattr(handler, "marks_interrupts", False))


USER_ERRORS = (Exception, SystemExit, KeyboardInterrupt)
"""What a call of user code catches to name its failure with :func:`user_failure` (which lets a stop by
signal through)."""


def user_failure(who: str, call: str, exc: BaseException) -> UserCodeError:
    """The UserCodeError for ``who``'s ``call`` that raised ``exc`` (SystemExit included: user code must not
    end the command; KeyboardInterrupt too, when the code raised it itself). A stop by signal
    (:func:`stopped_by_signal`) is not the code's failure: it is raised again, so that
    ``raise user_failure(...)`` in an ``except USER_ERRORS`` clause lets it through."""
    if stopped_by_signal(exc):
        raise exc
    if isinstance(exc, SystemExit):
        return UserCodeError(f"{who}: {call} called sys.exit({exc.code!r}); user code must raise or return, "
                             f"not exit the process")
    return UserCodeError(f"{who}: {call} raised {exception_line(exc, '(no message)')}")


class NumericsError(RuntimeError):
    """A NaN or Inf reached a guarded tensor (logits, loss or a gradient); the message names epoch and tensor."""

    def __init__(self, epoch: int, tensor: str, detail: str = ""):
        self.epoch = epoch
        self.tensor = tensor
        super().__init__(f"epoch {epoch}: NaN or Inf in {tensor}{detail}")


NUMERICS_HINTS = (
    ("gradient/policy/log_std", "the Gaussian policy's std went to 0 or past float32 (its log std): lower --lr, "
                                "or start --log-std-init nearer 0"),
    ("gradient/", "lower --lr, or scale the env's rewards down (the weights multiply every gradient)"),
    ("optimizer/grad_norm", "lower --lr, or scale the env's rewards down (the weights multiply every gradient)"),
    ("loss/", "scale the env's rewards down, or lower --lr (the loss is log pi(a|s) times the weights)"),
    ("policy/sampled actions", "the policy's outputs (the logits, or a Gaussian policy's mean and std) overflowed: "
                               "lower --lr"),
    ("policy/", "the policy's outputs overflowed: lower --lr, or pass --normalize-obs if the env's observations "
                "are large"),
    ("weights", "the weights (the reward-to-go minus the baseline) overflow float32: scale the env's rewards down"),
    ("summaries/weights", "the weights (the reward-to-go minus the baseline) overflow float32: scale the env's "
                          "rewards down"),
    ("batch.obs", "check the env's observations"),
    ("batch.", "check the env's rewards"),
)
"""(tensor name prefix, what to do) for a NaN/Inf stop, the first prefix that matches; see :func:`numerics_hint`."""


def numerics_hint(tensor: str) -> str:
    """What to do about a NaN or Inf in ``tensor`` (a :attr:`NumericsError.tensor`), chosen by where it came."""
    for prefix, hint in NUMERICS_HINTS:
        if tensor.startswith(prefix):
            return hint
    return "lower --lr or check the env's rewards"


def numerics_message(tensor_name: str) -> str:
    """The ``check_numerics`` message for a guarded tensor."""
    return f"{NUMERICS_MARK} {tensor_name}"


def numerics_tensor(error_text: str) -> str | None:
    """The guarded tensor named in a TF error raised by ``check_numerics``, or None for any other error.

    A guarded tensor's gradient is checked too (TF's gradient of ``check_numerics``); that failure is
    reported as ``gradient/<tensor>``. Without the checks, a histogram summary refusing a NaN or an Inf names
    the tensor it summarises (``summaries/weights_q_values``).
    """
    match = re.search(r"(detected in gradient\. b?')?" + re.escape(NUMERICS_MARK) +
                      r" ([^\s']+)'? : Tensor had (NaN|Inf)", error_text)
    if not match:  # without the checks, the histogram summaries are the first to refuse a NaN or an Inf
        histogram = re.search(r"(Nan|Infinity) in (?:summary histogram|Histogram) for: (\S+)", error_text)
        return None if histogram is None else \
            f"{histogram.group(2)} ({ {'Nan': 'NaN', 'Infinity': 'Inf'}[histogram.group(1)] })"
    name = ("gradient/" if match.group(1) else "") + match.group(2)
    return f"{name} ({match.group(3)})"


UNPRINTABLE = "its message could not be printed"
"""What stands for the message of an exception whose ``__str__`` itself raises."""


def message_line(exc: BaseException, empty: str | None = None) -> str:
    """The first line of an exception's message; ``empty`` (default: the exception's type name) when it has
    none, :data:`UNPRINTABLE` when its ``__str__`` raises. What a one-line error quotes of
    an exception from a library or a user's code."""
    text = _message(exc)
    if text is None:
        return UNPRINTABLE
    if text:
        return text.splitlines()[0]
    return type(exc).__name__ if empty is None else empty


def exception_line(exc: BaseException, empty: str = "") -> str:
    """``Name: first line of its message`` (``empty`` for a message that is empty; ``Name`` alone if that is
    too), or ``Name (its message could not be printed)``: what a one-line error says an exception was."""
    name, text = type(exc).__name__, _message(exc)
    if text is None:
        return f"{name} ({UNPRINTABLE})"
    line = text.splitlines()[0] if text else empty
    return f"{name}: {line}" if line else name


def _message(exc: BaseException) -> str | None:
    """``str(exc)`` stripped, or None when that raises (a user's exception with a broken ``__str__``)."""
    try:
        return str(exc).strip()
    except BaseException as error:  # noqa: B902 - whatever a user's __str__ raises, but a stop by signal
        if stopped_by_signal(error):
            raise
        return None
