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


def caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is, or has in its cause chain, a ``KeyboardInterrupt``.

    numba turns a Ctrl-C that lands in its own Python code during a compiled call into
    ``SystemError(... returned a result with an exception set)`` caused by the interrupt.
    """
    seen = set()
    e = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


__all__ = ["InputError", "caused_by_interrupt"]
