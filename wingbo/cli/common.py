"""Options shared by the ``wingbo`` subcommands that build the hover problem."""

from __future__ import annotations

import argparse

import torch

from wingbo.errors import CommandError
from wingbo.physics import Resolution
from wingbo.problems.hover import HoverProblem
from wingbo.space import TABLE1_SPACE, ParameterSpace

__all__ = ["add_model_options", "problem_from_args", "resolve_device", "resolve_dtype"]


def add_model_options(parser: argparse.ArgumentParser, defaults: Resolution | None = None) -> None:
    """Model, resolution and hardware options (display units at the edge)."""
    d = defaults or Resolution()
    g = parser.add_argument_group("model and resolution")
    g.add_argument("--mass-g", type=float, default=30.0, metavar="G",
                   help="vehicle mass in grams; sets the weight to lift and P* = power / mass (default 30)")
    g.add_argument("--re-max", type=float, default=13000.0, metavar="RE", help="Reynolds-number limit (default 13000)")
    g.add_argument("--space", choices=("table1", "scaling-law"), default="table1",
                   help="optimisation box: the paper's Table 1 as printed (default), or L and C_R from the "
                        "body-mass scaling law +- --sigma (the printed L bounds disagree with the law)")
    g.add_argument("--sigma", type=float, default=0.2, help="half-width of the scaling-law box (default 0.2)")
    g.add_argument("--scheme", choices=("gauss", "midpoint"), default=d.scheme,
                   help="quadrature: 'gauss' = fast scheme (default), 'midpoint' = plain reference rules")
    g.add_argument("--n-span", type=int, default=None, metavar="N",
                   help=f"span nodes (default {d.n_span} for gauss, 100 for midpoint)")
    g.add_argument("--n-time", type=int, default=None, metavar="M",
                   help=f"time nodes: per quarter period for gauss (default {d.n_time}), "
                        "per period for midpoint (default 600)")
    h = parser.add_argument_group("hardware")
    h.add_argument("--device", default="cpu", help="torch device: cpu (default), cuda or cuda:N")
    h.add_argument("--dtype", choices=("float64", "float32"), default="float64", help="precision (default float64)")


def resolve_device(name: str) -> torch.device:
    try:
        device = torch.device(name)
    except RuntimeError:
        raise CommandError(f"--device {name!r} is not a torch device (use cpu, cuda or cuda:N)") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise CommandError("--device cuda: CUDA is not available on this machine "
                               "(torch.cuda.is_available() is False; install a CUDA build of torch, or use --device cpu)")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise CommandError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) present")
    elif device.type != "cpu":
        raise CommandError(f"--device {name!r}: only cpu and cuda are supported")
    return device


def resolve_dtype(name: str) -> torch.dtype:
    return {"float64": torch.float64, "float32": torch.float32}[name]


def resolution_from_args(args: argparse.Namespace) -> Resolution:
    default = Resolution.reference() if args.scheme == "midpoint" else Resolution()
    n_span = default.n_span if args.n_span is None else args.n_span
    n_time = default.n_time if args.n_time is None else args.n_time
    try:
        return Resolution(n_span=n_span, n_time=n_time, scheme=args.scheme)
    except ValueError as exc:
        raise CommandError(str(exc)) from None


def space_from_args(args: argparse.Namespace) -> ParameterSpace:
    if args.space == "table1":
        return TABLE1_SPACE
    try:
        return ParameterSpace.from_body_mass(args.mass_g, args.sigma)
    except ValueError as exc:
        raise CommandError(str(exc)) from None


def problem_from_args(args: argparse.Namespace) -> HoverProblem:
    """The hover problem described by the shared options."""
    try:
        return HoverProblem(space=space_from_args(args), mass_g=args.mass_g, re_max=args.re_max,
                            resolution=resolution_from_args(args), device=resolve_device(args.device),
                            dtype=resolve_dtype(args.dtype))
    except ValueError as exc:
        raise CommandError(str(exc)) from None
