"""The ``egogeom`` console script: ``egogeom <command> ...``.

Commands live in their own modules and are imported only when run, so ``egogeom check`` never
pulls in the synthetic-data stack. A command module provides ``add_arguments(parser)`` and
``run(args) -> int`` (the exit code). To add one, put a line in :data:`COMMANDS`, or call
:func:`register_command` before :func:`main` (e.g. from a plugin).

User errors (a ``ValueError`` or an ``OSError``: bad arguments, a missing or unreadable file, a
dataset that fails its checks) print one line, ``egogeom: error: ...``, and exit with 2; pass
``--debug`` (anywhere on the command line) for the full traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = ["COMMANDS", "register_command", "build_parser", "main", "report_user_errors"]

#: command name -> (module path, one-line help). Modules not installed are not offered.
COMMANDS: dict[str, tuple[str, str]] = {
    "check": ("egogeom.io.check", "validate a FRAME-layout dataset folder"),
    "synth": ("egogeom.synth.cli", "generate a synthetic egocentric dataset in the FRAME layout"),
    "show": ("egogeom.viz.cli", "render a dataset window or a prediction"),
    "convert": ("egogeom.io.convert", "write another dataset (UnrealEgo) in the FRAME layout"),
    "view": ("egogeom.viz.view_cli", "interactive 3D viewer of an action in the browser"),
}


def register_command(name: str, module: str, help: str) -> None:
    """Makes ``egogeom <name>`` run ``<module>.run(args)`` after ``<module>.add_arguments``."""
    COMMANDS[name] = (module, help)


def _available(module: str) -> bool:
    """Whether ``module`` exists, without importing its packages (keeps ``--help`` fast)."""
    top, _, rest = module.partition(".")
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError):
        return False
    if spec is None:
        return False
    if not rest or not spec.submodule_search_locations:
        return not rest
    parts = rest.split(".")
    for base in spec.submodule_search_locations:
        stem = Path(base).joinpath(*parts)
        if stem.with_suffix(".py").is_file() or (stem / "__init__.py").is_file():
            return True
    return False


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the ``selected`` command's module is imported to add its arguments."""
    parser = argparse.ArgumentParser(
        prog="egogeom", description="Geometry-first egocentric motion capture tools."
    )
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for name, (module, text) in COMMANDS.items():
        if not _available(module):
            continue
        p = sub.add_parser(name, help=text, description=text)
        if name == selected:
            importlib.import_module(module).add_arguments(p)
    return parser


def report_user_errors(prog: str, argv: Sequence[str], run: Callable[[list[str]], int]) -> int:
    """``run(argv)`` with ``--debug`` removed from ``argv``; a ``ValueError`` or ``OSError`` it
    raises is printed as one line ``<prog>: error: <message>`` on stderr and gives exit code 2
    (with ``--debug``: raised, full traceback)."""
    args = list(argv)
    debug = "--debug" in args
    args = [a for a in args if a != "--debug"]
    try:
        return run(args)
    except (ValueError, OSError) as e:
        if debug:
            raise
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2


def _main(args_list: list[str]) -> int:
    selected = next((a for a in args_list if not a.startswith("-")), None)
    parser = build_parser(selected if selected in COMMANDS else None)
    args = parser.parse_args(args_list)
    if args.command is None:
        parser.print_help()
        return 2
    return int(importlib.import_module(COMMANDS[args.command][0]).run(args))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (``egogeom`` exits with it)."""
    return report_user_errors("egogeom", sys.argv[1:] if argv is None else argv, _main)


if __name__ == "__main__":
    sys.exit(main())
