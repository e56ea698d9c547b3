"""Errors a user can fix: command-line entry points print them on one line and exit with code 2."""


class UsageError(Exception):
    """A problem with what the user asked for (a flag, a config value, an env id), with the fix in its text."""


class ConfigError(UsageError, ValueError):
    """A hyperparameter outside its allowed range; the message names the field, the value and the range."""
