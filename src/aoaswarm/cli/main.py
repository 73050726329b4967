"""``aoaswarm`` command line: dispatches to one module per command group.

Each module in :data:`COMMAND_MODULES` exposes ``register(subparsers)``, which adds its
sub-commands and sets ``func`` (called with the parsed namespace, returns an exit status).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import traceback

from .._threads import limit_blas_threads
from ..errors import InputError, caused_by_interrupt
from ._common import Parser

#: printed after the traceback of an exception that is not an input error
BUG_LINE = "this is a bug in aoaswarm, please report it (with the command and the traceback above)"

#: command modules, in the order their commands appear in ``--help``
COMMAND_MODULES = (
    "aoaswarm.cli.core_cmds",  # crlb, geometry, map
    "aoaswarm.cli.locate",  # locate
    "aoaswarm.cli.simulate",  # simulate
    "aoaswarm.cli.learning_cmds",  # dataset, train
    "aoaswarm.cli.bench",  # bench
    "aoaswarm.cli.reproduce",  # reproduce
    "aoaswarm.cli.demo",  # demo
)


def build_parser() -> Parser:
    from .. import __version__

    parser = Parser(
        prog="aoaswarm",
        description="AOA localization and optimal heading generation for UAV swarms.",
    )
    parser.add_argument("--version", action="version", version=f"aoaswarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name) is None:
            continue
        importlib.import_module(name).register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    limit_blas_threads()  # one BLAS thread unless the user chose (aoaswarm._threads)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        return _input_error(args.command, str(exc))
    except KeyboardInterrupt:
        sys.stderr.write(f"aoaswarm {args.command}: interrupted\n")
        return 130
    except Exception as exc:
        if _is_pydantic_error(exc):  # a config built from user input outside the scenario loader
            return _input_error(args.command, _pydantic_line(exc))
        if _caused_by_interrupt(exc):  # Ctrl-C inside a compiled kernel's Python callback
            sys.stderr.write(f"aoaswarm {args.command}: interrupted\n")
            return 130
        traceback.print_exc(file=sys.stderr)
        sys.stderr.write(f"aoaswarm {args.command}: internal error: {BUG_LINE}\n")
        return 1


def _input_error(command: str, message: str) -> int:
    """One line on stderr naming the option or field; exit status 2."""
    msg = " ".join(m.strip() for m in message.strip().splitlines())
    sys.stderr.write(f"aoaswarm {command}: error: {msg}\n")
    return 2


def _caused_by_interrupt(exc: BaseException) -> bool:
    return caused_by_interrupt(exc)


def _is_pydantic_error(exc: BaseException) -> bool:
    mod = sys.modules.get("pydantic")
    return mod is not None and isinstance(exc, mod.ValidationError)


def _pydantic_line(exc) -> str:
    """``field.path: message`` of a pydantic ``ValidationError``'s first error."""
    e = exc.errors()[0]
    loc = ".".join(str(p) for p in e["loc"]) or exc.title
    return f"{loc}: {e['msg'].removeprefix('Value error, ')}"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
