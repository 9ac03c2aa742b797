"""The ``wingbo`` command line: one module per command; the only place that knows argparse,
exit statuses and ``CommandError``."""

from wingbo.cli.main import build_parser, main

__all__ = ["main", "build_parser"]
