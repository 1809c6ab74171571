"""Errors a user can cause.

A `UserError` carries one clear message naming what is wrong and where (key path,
line, file, value). The CLI prints it on stderr without a traceback and exits 2.
"""


class UserError(Exception):
    """Bad input from the user: a scenario key, a file, a URL, a value out of range."""

    exit_code = 2
