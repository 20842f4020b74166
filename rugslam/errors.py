"""Errors that reach the user as one clear line (the CLI prints them without a traceback)."""


class RugslamError(Exception):
    """A problem with the user's input or environment, stated in one line."""


class BagError(RugslamError):
    """A bag is missing, unreadable, truncated, or lacks what was asked of it."""


class ConfigError(RugslamError):
    """A configuration file is malformed or names an unknown parameter."""
