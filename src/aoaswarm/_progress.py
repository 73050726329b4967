"""Progress bars on stderr: live on a terminal, a few lines a minute in a log file.

tqdm redraws its bar up to ten times a second; on a terminal that is one line, in a file (a
``make demo`` log, CI) every redraw is a new line. :func:`progress_bar` keeps tqdm's
behaviour on a terminal and, when stderr is not one, redraws at most every
:data:`FILE_INTERVAL_S` seconds (plus the final line). Callers pass ``disable=True`` for
``--quiet``.
"""

from __future__ import annotations

import sys

#: seconds between progress lines when stderr is a file or a pipe
FILE_INTERVAL_S = 10.0


def stderr_is_terminal() -> bool:
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):  # replaced or closed stderr
        return False


def progress_bar(iterable=None, **kwargs):
    """A ``tqdm`` bar with the rate policy above (same arguments as ``tqdm.tqdm``)."""
    from tqdm import tqdm

    kwargs.setdefault("file", sys.stderr)
    if not stderr_is_terminal():
        kwargs.setdefault("mininterval", FILE_INTERVAL_S)
        kwargs.setdefault("maxinterval", max(FILE_INTERVAL_S, kwargs["mininterval"]))
        kwargs.setdefault("ncols", 80)
    return tqdm(iterable, **kwargs)


__all__ = ["FILE_INTERVAL_S", "progress_bar", "stderr_is_terminal"]
