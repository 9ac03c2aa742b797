"""What the ``wingbo`` subcommands share: ``CommandError``, one-line argparse errors, the model
options (a ``HoverSpec`` on the command line) and ``--device`` checks."""

from __future__ import annotations

import argparse
import sys

import torch

from wingbo._util.devices import resolve_device
from wingbo.errors import DeviceError, WingboError
from wingbo.problems.hover_spec import DTYPES, SCHEMES, SPACES, HoverSpec

__all__ = ["CommandError", "one_line_errors", "add_model_options", "spec_from_args", "problem_from_args",
           "device_from_args", "grid_exit_status", "check_output_file", "MODEL_ARGS"]

#: the model options (``HoverSpec`` fields) that ``add_model_options`` defines, device included
MODEL_ARGS = ("mass_g", "re_max", "space", "sigma", "scheme", "n_span", "n_time", "dtype", "device")


class CommandError(WingboError):
    """A command-line error that is not a library error (a bad flag combination): one line, exit 2."""


def grid_exit_status(result) -> int:
    """The exit status of a comparison or benchmark (``result.status``, ``result.failed``): 130 when
    interrupted, 0 when every run completed; raises ``CommandError`` naming the failed runs."""
    if result.status == "interrupted":
        return 130
    if result.failed:
        names = ", ".join(f"{r['label']}-seed{r['seed']}" for r in result.failed)
        raise CommandError(f"{len(result.failed)} run(s) failed ({names}): {result.failed[0].get('error')}; "
                           "rerun the same command to resume them")
    return 0


def one_line_errors(parser: argparse.ArgumentParser, command: str) -> None:
    """Make argparse report bad arguments as one line (plus the exit status 2)."""

    def error(message: str) -> None:  # argparse's error() must not return
        sys.stderr.write(f"wingbo {command}: error: {message} (see wingbo {command} --help)\n")
        sys.exit(2)

    parser.error = error  # type: ignore[method-assign]


def add_model_options(parser: argparse.ArgumentParser) -> None:
    """The hover problem's options (``HoverSpec`` fields; its defaults), display units."""
    d = HoverSpec()
    res = d.resolution()
    g = parser.add_argument_group("model and resolution")
    g.add_argument("--mass-g", type=float, default=d.mass_g, metavar="G",
                   help=f"vehicle mass in grams; sets the weight to lift and P* = power / mass (default {d.mass_g:g})")
    g.add_argument("--re-max", type=float, default=d.re_max, metavar="RE",
                   help=f"Reynolds-number limit (default {d.re_max:g})")
    g.add_argument("--space", choices=SPACES, default=d.space,
                   help="optimisation box: the paper's Table 1 as printed (default), or L and C_R from the "
                        "body-mass scaling law +- --sigma (the printed L bounds disagree with the law)")
    g.add_argument("--sigma", type=float, default=d.sigma, help=f"half-width of the scaling-law box (default {d.sigma:g})")
    g.add_argument("--scheme", choices=SCHEMES, default=d.scheme,
                   help="quadrature: 'gauss' = fast scheme (default), 'midpoint' = plain reference rules")
    g.add_argument("--n-span", type=int, default=None, metavar="N",
                   help=f"span nodes (default {res.n_span} for gauss, 100 for midpoint)")
    g.add_argument("--n-time", type=int, default=None, metavar="M",
                   help=f"time nodes: per quarter period for gauss (default {res.n_time}), "
                        "per period for midpoint (default 600)")
    h = parser.add_argument_group("hardware")
    h.add_argument("--device", default=d.device, help="torch device: cpu (default), cuda or cuda:N")
    h.add_argument("--dtype", choices=DTYPES, default=d.dtype, help=f"precision (default {d.dtype})")


def check_output_file(path: str | None, flag: str, inputs: tuple[str | None, ...] = ()) -> None:
    """Check an output file before any long work starts: ``CommandError`` when it is one of the
    ``inputs`` (it would overwrite them), a folder, or in a folder that does not exist or is not
    writable. None: nothing to check."""
    import os
    from pathlib import Path

    if path is None:
        return
    p = Path(path)
    for other in inputs:
        if other is not None and Path(other).exists() and p.exists() and os.path.samefile(p, other):
            raise CommandError(f"{flag} {path} is the input file {other}; write the results to another file")
        if other is not None and p.resolve() == Path(other).resolve():
            raise CommandError(f"{flag} {path} is the input file {other}; write the results to another file")
    if p.is_dir():
        raise CommandError(f"{flag} {path}: is a directory; give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise CommandError(f"{flag} {path}: the folder {parent} does not exist; create it first or choose another "
                           "path (checked before the work starts)")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise CommandError(f"{flag} {path}: cannot write there (no permission or a read-only file system); "
                           "choose another path (checked before the work starts)")


def device_from_args(name: str) -> torch.device:
    """``resolve_device`` with the flag's name in the message."""
    try:
        return resolve_device(name)
    except DeviceError as exc:
        raise DeviceError(f"--{exc}") from None


def spec_from_args(args: argparse.Namespace, **extra) -> HoverSpec:
    """The ``HoverSpec`` of the model options (``extra``: further spec fields, e.g. ``bounds``)."""
    device_from_args(args.device)
    return HoverSpec(**{k: getattr(args, k) for k in MODEL_ARGS}, **extra)


def problem_from_args(args: argparse.Namespace):
    """The hover problem described by the model options."""
    return spec_from_args(args).build()
