"""Errors that reach the user as one clear line (the CLI prints them without a traceback)."""


class RugslamError(Exception):
    """A problem with the user's input or environment, stated in one line."""


class BagError(RugslamError):
    """A bag is missing, unreadable, truncated, or lacks what was asked of it."""


class ConfigError(RugslamError):
    """A configuration file is malformed or names an unknown parameter."""


class OutputError(RugslamError):
    """An output path that cannot take the run's outputs (a file, under a file, not writable)."""


class UsageError(RugslamError):
    """A command-line value out of its range (checked before any work)."""
