"""The ``wingbo`` command: ``wingbo evaluate``, ``wingbo bench``, ``wingbo optimize``, ``wingbo runs``, ...

Each subcommand lives in its own module exposing ``register(subparsers)``; this file only
dispatches.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from wingbo.errors import WingboError

__all__ = ["main", "build_parser"]

# subcommand modules, in --help order; a module that is missing is skipped
_COMMAND_MODULES = (
    "wingbo.cli.evaluate",
    "wingbo.cli.optimize",
    "wingbo.cli.runs",
    "wingbo.cli.reproduce",
    "wingbo.cli.compare",
    "wingbo.cli.dataset",
    "wingbo.cli.bench",
)


class _OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line ("wingbo CMD: error: ..."), exit status 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="wingbo",
        description="Design hovering flapping wings: evaluate the UBET model, optimise, reproduce the paper.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from wingbo._util.malloc_tuning import tune_malloc

    tune_malloc()  # keep freed tensor memory for reuse (glibc): up to 2x faster large batches
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except WingboError as exc:  # every domain error (CommandError included): one line, exit 2
        print(f"wingbo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"wingbo {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
