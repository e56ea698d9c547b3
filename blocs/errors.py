"""Errors a user can fix: command-line entry points print them on one line and exit with code 2."""
import re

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


def user_failure(who: str, call: str, exc: BaseException) -> UserCodeError:
    """The UserCodeError for ``who``'s ``call`` that raised ``exc`` (SystemExit included: user code must not
    end the command)."""
    if isinstance(exc, SystemExit):
        return UserCodeError(f"{who}: {call} called sys.exit({exc.code!r}); user code must raise or return, "
                             f"not exit the process")
    return UserCodeError(f"{who}: {call} raised {type(exc).__name__}: {message_line(exc, '(no message)')}")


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


def message_line(exc: BaseException, empty: str | None = None) -> str:
    """The first line of an exception's message; ``empty`` (default: the exception's type name) when it has
    none. What a one-line error quotes of an exception from a library or a user's code."""
    text = str(exc).strip()
    if text:
        return text.splitlines()[0]
    return type(exc).__name__ if empty is None else empty
