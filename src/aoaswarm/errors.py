"""The one exception type for errors a user can act on (bad input, impossible scenario).

:class:`InputError` subclasses :class:`ValueError`, so ``except ValueError`` keeps working.
The command line maps only :class:`InputError` (and argparse / pydantic input errors) to exit
status 2 with one line naming the option or field; any other exception is a bug and prints
its traceback with exit status 1.
"""

from __future__ import annotations


class InputError(ValueError):
    """A user-facing input error: the message names the offending argument, option or field
    (and its unit where it has one)."""


__all__ = ["InputError"]
