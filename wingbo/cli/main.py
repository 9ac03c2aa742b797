"""The ``wingbo`` command: ``wingbo evaluate``, ``wingbo speed``, ``wingbo optimize``, ``wingbo runs``, ...

Each subcommand lives in its own module exposing ``register(subparsers)``; this file only
dispatches.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from wingbo.errors import WingboError

__all__ = ["main", "build_parser"]

#: the commands, in --help order; command NAME lives in module wingbo.cli.NAME (its ``register``)
COMMANDS = ("evaluate", "optimize", "runs", "reproduce", "compare", "benchmark", "study", "dataset", "surrogates",
            "speed")
#: other names of commands: name -> the module that registers it
ALIASES = {"bench": "speed"}


class _OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line ("wingbo CMD: error: ..."), exit status 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv`` naming a command, only that command's module is imported (start-up
    time: ``wingbo evaluate`` need not import the optimisers), otherwise every command's."""
    parser = _OneLineParser(
        prog="wingbo",
        description="Design hovering flapping wings: evaluate the UBET model, optimise, reproduce the paper.",
    )
    from wingbo import __version__

    parser.add_argument("--version", action="version", version=f"wingbo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    first = next((a for a in (argv or []) if not a.startswith("-")), None)
    first = ALIASES.get(first, first)
    for name in (first,) if first in COMMANDS else COMMANDS:
        importlib.import_module(f"wingbo.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (0, 2 for an error, 130 after Ctrl-C)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = "wingbo"
    try:  # Ctrl-C at any moment, imports included: one line and status 130, never a traceback
        from wingbo._util.malloc_tuning import tune_malloc

        tune_malloc()  # keep freed tensor memory for reuse (glibc): up to 2x faster large batches
        parser = build_parser(argv)
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return 0
        command = f"wingbo {args.command}"
        _one_line_warnings(command)
        return int(args.func(args) or 0)
    except WingboError as exc:  # every domain error (CommandError included): one line, exit 2
        print(f"{command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a write the library did not wrap: a full disk is still one line
        from wingbo.errors import storage_full

        full = storage_full(exc)
        if full is None:
            raise
        print(f"{command}: error: {full}", file=sys.stderr)
        return 2


def _one_line_warnings(command: str) -> None:
    """Library warnings as one ``wingbo CMD: warning: ...`` line each (no source line echoed)."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ARG001 - warnings API
        print(f"{command}: warning: {message}", file=file or sys.stderr)

    warnings.showwarning = show


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
