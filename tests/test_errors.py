"""aoaswarm.errors: the interrupt test used by the CLI and the resumable scale-out jobs."""

from aoaswarm.errors import caused_by_interrupt


def _numba_style_interrupt():
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as k:  # what numba raises when Ctrl-C lands in a compiled call
        raise SystemError("returned a result with an exception set") from k


def test_caused_by_interrupt_walks_the_cause_chain():
    try:
        _numba_style_interrupt()
    except SystemError as exc:
        assert caused_by_interrupt(exc)
        wrapped = RuntimeError("outer")
        wrapped.__context__ = exc
        assert caused_by_interrupt(wrapped)
    assert caused_by_interrupt(KeyboardInterrupt())
    assert not caused_by_interrupt(SystemError("a real bug"))
    loop = ValueError("cycle")
    loop.__context__ = loop
    assert not caused_by_interrupt(loop)
