"""Errors that the CLI reports as one line and a non-zero exit."""


class LmdError(Exception):
    """A user-facing error: bad input file, bad parameter, degenerate data.

    The message must name the offending file or parameter; the CLI prints it
    on one line as ``error: <message>`` and exits with status 2.
    """


class InputError(LmdError):
    """An input file is missing, empty, garbled or holds unusable data."""


class ParameterError(LmdError):
    """A parameter is out of range or contradicts another one."""
