"""Shared command-line plumbing: one-line usage errors with exit code 2, and one-line failures of a run
under way with exit code 3, never a traceback."""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import re
import sys
import textwrap
from typing import Callable

from blocs.errors import NumericsError, UsageError, UserCodeError, numerics_hint

USAGE_EXIT = 2
RUN_FAILED_EXIT = 3
"""A run under way stopped by a failure: a NaN or Inf, or the user's code (a baseline, an env); as train's."""
INTERRUPTED_EXIT = 130
"""Ctrl-C: 128 + SIGINT, as the shell reports it."""


class RunFailed(Exception):
    """A measurement or training under way stopped by a failure; its text is the whole one-line report, and
    ``exit_code`` the command's (:data:`RUN_FAILED_EXIT`; :data:`USAGE_EXIT` for a file that cannot be
    written, which the user fixes as a refusal)."""

    def __init__(self, message: str, exit_code: int = RUN_FAILED_EXIT):
        super().__init__(message)
        self.exit_code = exit_code


def failure_line(exc: BaseException, stopped: str) -> str:
    """The report of ``exc`` (a :class:`blocs.errors.NumericsError` or a :class:`blocs.errors.UserCodeError`)
    that stopped a tool which writes its results only at the end: what failed (a NaN/Inf names its epoch and
    tensor), ``stopped``, that nothing was written, and what to do (a NaN/Inf's hint, as train gives it)."""
    fix = numerics_hint(exc.tensor) if isinstance(exc, NumericsError) else "fix it, then run the command again"
    return f"{exc}; {stopped}, nothing was written; {fix}"


@contextlib.contextmanager
def run_failures(stopped: str):
    """Inside it, a NaN/Inf stop or the user's code failing becomes :class:`RunFailed` (one line, exit code
    :data:`RUN_FAILED_EXIT` through :func:`run_main`); ``stopped`` says what stopped (``the lab stopped``)."""
    try:
        yield
    except (NumericsError, UserCodeError) as exc:
        raise RunFailed(failure_line(exc, stopped)) from None


class HelpFormatter(argparse.HelpFormatter):
    """argparse's help, wrapped between words only: a name such as ``cartpole-rtg`` or a list such as
    ``placeholders,policy,loss`` is never cut, even where it runs past the width. In a description or an
    epilog, a line that starts with two spaces (an example command) is kept as it is written."""

    @staticmethod
    def _wrap(text: str, width: int, indent: str = "") -> list[str]:
        text = re.sub(r"\s+", " ", text).strip()
        return textwrap.wrap(text, max(width, 11), initial_indent=indent, subsequent_indent=indent,
                             break_long_words=False, break_on_hyphens=False) or [indent]

    def _split_lines(self, text, width):
        return self._wrap(text, width)

    def _fill_text(self, text, width, indent):
        out, paragraph = [], []
        for line in text.splitlines():
            if line.startswith("  ") or not line.strip():
                if paragraph:
                    out += self._wrap(" ".join(paragraph), width, indent)
                    paragraph = []
                out.append(indent + line if line.strip() else "")
            else:
                paragraph.append(line)
        if paragraph:
            out += self._wrap(" ".join(paragraph), width, indent)
        return "\n".join(out)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with its errors on one line (``<prog>: error: ...``) and exit code 2, help wrapped between
    words only (:class:`HelpFormatter`), and a record of its flags (:meth:`given_flags`) kept through
    argparse's public ``add_argument``."""

    def __init__(self, *args, **kwargs):
        self.flag_actions: list[argparse.Action] = []
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs) -> argparse.Action:
        action = super().add_argument(*args, **kwargs)
        self.flag_actions.append(action)
        return action

    def add_argument_group(self, *args, **kwargs):
        group = super().add_argument_group(*args, **kwargs)
        add = group.add_argument

        def add_and_record(*a, **kw):
            action = add(*a, **kw)
            self.flag_actions.append(action)
            return action

        group.add_argument = add_and_record
        return group

    def given_flags(self, args: argparse.Namespace, allowed: tuple = ()) -> list[str]:
        """The flags whose value differs from their default in ``args`` (a boolean field's flags by all their
        spellings), except ``help`` and the dests in ``allowed``."""
        given = []
        for action in self.flag_actions:
            if not action.option_strings or action.dest in ("help", *allowed):
                continue
            if getattr(args, action.dest, action.default) != action.default:
                given.append("/".join(action.option_strings) if action.nargs == 0 else action.option_strings[0])
        return given

    def error(self, message: str):
        self.exit(USAGE_EXIT, f"{self.prog}: error: {message} (see --help)\n")


def run_main(main: Callable[[list[str] | None], int], argv: list[str] | None = None, prog: str = "") -> int:
    """Call ``main``; a UsageError becomes one line on stderr and exit code 2, a :class:`RunFailed` one line
    and its exit code (3 unless it says otherwise). Every command's failures end here."""
    try:
        return main(argv)
    except UsageError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return USAGE_EXIT
    except RunFailed as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:
        # The reader of our output went away (e.g. `| head`): stop quietly, as shell tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


def int_list(text: str) -> tuple[int, ...]:
    """``"32,32"`` -> ``(32, 32)`` for argparse; ``""`` -> ``()``; an empty element (``"64,"``) is refused."""
    if not text.strip():
        return ()
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers such as 32,32, got {text!r}") from None


def display_path(path: str) -> str:
    """``path`` relative to the working directory when it lies below it, absolute otherwise."""
    rel = os.path.relpath(path)
    return rel if not rel.startswith("..") else os.path.abspath(path)


def folder_name(text: str) -> str:
    from blocs.config import has_control_characters

    if not text or "/" in text or "\\" in text or text in (".", ".."):
        raise argparse.ArgumentTypeError(f"expected a plain folder name without '/', got {text!r}")
    if has_control_characters(text):
        raise argparse.ArgumentTypeError(f"expected a folder name without control characters (newline, tab, "
                                         f"ESC...), got {text!r}")
    return text


def folder_path(text: str) -> str:
    """A folder path for argparse (``--logdir``): not empty, no control characters."""
    from blocs.config import has_control_characters

    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder such as tb_logs, got an empty path")
    if has_control_characters(text):
        raise argparse.ArgumentTypeError(f"expected a folder path without control characters, got {text!r}")
    return text


# --- the config flags, generated from the Config fields and their docstrings ---------------------------------

ALIASES = {
    "env_id": ("--env",),
    "hidden_sizes": ("--hidden",),
    "value_hidden_sizes": ("--value-hidden",),
}
"""Documented flag spellings of valued fields, shown first, beside the generated ``--field-name``."""

BOOL_ALIASES = {
    "reward_to_go": ((), ("--full-return",)),
    "baseline_leave_one_out": (("--leave-one-out",), ()),
    "check_numerics": ((), ("--no-checks",)),
}
"""Documented spellings of boolean fields: (flags that set it True, flags that set it False)."""

METAVARS = {"env_id": "ID", "seed": "S", "batch_size": "STEPS", "hidden_sizes": "32,32", "value_hidden_sizes": "64",
            "record_every": "K"}
_TYPE_METAVARS = {"int": "N", "float": "X", "str": "NAME", "tuple[int, ...]": "N,N"}

CONFIG_FIELDS = "config_fields"
"""Namespace attribute listing the Config fields a parser has flags for (set by :func:`add_config_arguments`)."""


def _bool_text(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered not in ("true", "false", "1", "0", "yes", "no"):
        raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")
    return lowered in ("true", "1", "yes")


def _int_text(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None


def _float_text(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None


VALUE_PARSERS = {"str": str, "int": _int_text, "float": _float_text, "bool": _bool_text,
                 "tuple[int, ...]": int_list}
"""Config field type -> the parser of its text: the flags' and the sweep grid's (ArgumentTypeError if bad)."""


def config_field(name: str) -> dataclasses.Field:
    from blocs.config import Config

    return {f.name: f for f in dataclasses.fields(Config)}[name]


def parse_field_value(name: str, text: str):
    """The value of config field ``name`` written as ``text``, exactly as its flag reads it."""
    return VALUE_PARSERS[config_field(name).type](text)


def flag_spellings(name: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(flags that give field ``name`` a value or set it True, flags that set it False)."""
    generated = "--" + name.replace("_", "-")
    if config_field(name).type == "bool":
        on, off = BOOL_ALIASES.get(name, ((), ()))
        return (generated, *on), ("--no-" + generated[2:], *off)
    return (*ALIASES.get(name, ()), generated), ()


def help_text(name: str) -> str:
    """The field's docstring, as argparse help (``%`` escaped, reST literals unquoted)."""
    from blocs.config import FIELD_DOCS

    return FIELD_DOCS[name].replace("``", "").replace("%", "%%")


class _BoolFlag(argparse.Action):
    """``--x`` / ``--no-x`` (and documented aliases) for a boolean field; None when neither is given."""

    def __init__(self, option_strings, dest, true_flags=(), **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=None, **kwargs)
        self.true_flags = tuple(true_flags)

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, option_string in self.true_flags)


def add_config_arguments(p: argparse.ArgumentParser, exclude: tuple[str, ...] = (),
                         only: tuple[str, ...] | None = None, preset: bool = True) -> list[str]:
    """``--config NAME`` (a preset), then one flag per Config field, generated from the field's type and
    docstring; a flag given overrides the preset's value. Returns the fields that got a flag.

    ``exclude`` names fields a command sets in its own way; ``only`` restricts the flags to some fields (for
    a command that can honour only those). Every flag's value goes through :data:`VALUE_PARSERS`.
    """
    from blocs.config import field_names
    from experiments.presets import PRESETS

    if preset:
        p.add_argument("--config", default="essay-cartpole", metavar="NAME",
                       help=f"preset to start from: {', '.join(sorted(PRESETS))} (default: essay-cartpole)")
    group = p.add_argument_group("config fields", "each flag sets one field of the --config preset (not given: "
                                                  "the preset's value)" if preset else
                                 "each flag sets one field of the run's config.json (not given: the run's value)")
    names = [n for n in field_names() if n not in exclude and (only is None or n in only)]
    for name in names:
        on, off = flag_spellings(name)
        kind = config_field(name).type
        if kind == "bool":
            doc = help_text(name)
            documented = BOOL_ALIASES.get(name, ((), ()))
            spellings = (*documented[0], *documented[1], *on, *off)  # the documented ones first, as in usage
            group.add_argument(*dict.fromkeys(spellings), dest=name, action=_BoolFlag, true_flags=on,
                               help=f"{doc} On: {', '.join(on)}; off: {', '.join(off)}.")
        else:
            group.add_argument(*on, dest=name, type=VALUE_PARSERS[kind], default=None,
                               metavar=METAVARS.get(name, _TYPE_METAVARS[kind]), help=help_text(name))
    p.set_defaults(**{CONFIG_FIELDS: tuple(names)})
    return names


def add_checks_argument(p: argparse.ArgumentParser) -> None:
    """The check_numerics flags alone (``--no-checks``...), for a command without the other config flags."""
    add_config_arguments(p, only=("check_numerics",), preset=False)


def checks_from_args(args: argparse.Namespace) -> bool:
    """Whether checks run: not turned off by ``--no-checks`` nor by the environment variable."""
    from blocs.checks import active

    requested = getattr(args, "check_numerics", None)
    return active(True if requested is None else requested)


def config_overrides(args: argparse.Namespace) -> dict:
    """The config fields given on the command line: field -> value."""
    return {name: getattr(args, name) for name in getattr(args, CONFIG_FIELDS, ())
            if getattr(args, name, None) is not None}


def config_from_args(args: argparse.Namespace):
    """The preset named by ``--config`` with every given flag applied; validated (ConfigError otherwise)."""
    from experiments.presets import get_preset

    return config_from_run(get_preset(args.config), args)


def config_from_run(config, args: argparse.Namespace):
    """``config`` (a preset, or a run's saved config) with the flags given; validated (ConfigError otherwise)."""
    overrides = config_overrides(args)
    if not checks_from_args(args):
        overrides["check_numerics"] = False
    return config.replace(**overrides)
