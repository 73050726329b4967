"""``aoaswarm`` command line: dispatches to one module per command group.

Each module in :data:`COMMAND_MODULES` exposes ``register(subparsers)``, which adds its
sub-commands and sets ``func`` (called with the parsed namespace, returns an exit status).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

from ._common import Parser, UsageError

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
    try:
        return int(args.func(args) or 0)
    except (UsageError, ValueError) as exc:
        msg = str(exc).strip().splitlines()
        sys.stderr.write(f"aoaswarm {args.command}: error: {' '.join(m.strip() for m in msg)}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"aoaswarm {args.command}: interrupted\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
