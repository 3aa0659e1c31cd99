"""The ``stanceplan`` command line.

Each package contributes its subcommands through a ``register(subparsers)`` function in its own
``cli`` module (``forcedist.cli``: ``example``, ``solve``; ``robots.cli``: ``robots``;
``scenarios.cli``: ``scenarios``); the planner's own commands (``plan``, ``score``, ``explain``,
``view``) are registered below by the ``_register_*`` functions of this module.
Every subcommand sets ``func(args) -> int``, the exit status. Bad input exits with status 2 and
one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from forcedist.errors import StanceplanError

__all__ = ["main"]

_SUBCOMMAND_MODULES = ("forcedist.cli", "robots.cli", "scenarios.cli")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own convention)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="stanceplan",
        description="Plan how a multi-limbed robot stands, climbs and walks quasistatically.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress at INFO level")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in _SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:
                continue
            raise
        module.register(subparsers)
    for register in _PLANNER_COMMANDS:
        register(subparsers)
    return parser


# -- planner commands ---------------------------------------------------------------------------
# Each planner command adds a ``_register_<name>(subparsers)`` function here and appends it to
# _PLANNER_COMMANDS (stance evaluation: score, explain; search: plan, view).

_PLANNER_COMMANDS: list = []


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except StanceplanError as e:
        print(f"stanceplan {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("stanceplan: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
