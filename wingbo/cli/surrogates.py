"""``wingbo surrogates``: fit a surrogate on a dataset, evaluate it on designs, benchmark them all.

    wingbo surrogates fit --dataset DIR --model mlp --out model.pt [--n N] [--option K=V ...] [--check N]
    wingbo surrogates evaluate --model model.pt --input designs.csv [--output results.csv]
    wingbo surrogates benchmark --train DIR --test DIR [--boundary DIR] --out DIR [--models ...]
    wingbo surrogates list
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from wingbo.cli.common import CommandError, device_from_args

__all__ = ["register", "parse_options"]

_EPILOG = """
examples:
  wingbo dataset --n 100000 --gradients --out datasets/train
  wingbo surrogates fit --dataset datasets/train --model mlp --n 10000 --out mlp.pt
  wingbo surrogates fit --dataset datasets/train --model mlp-sobolev --n 3000 --check 2000 --out sob.pt
  wingbo surrogates fit --dataset datasets/train --model mlp --n 10000 --option max_seconds=60 ensemble=2 --out mlp.pt
  wingbo surrogates evaluate --model mlp.pt --input designs.csv --output predicted.csv
  wingbo surrogates benchmark --train datasets/train --test datasets/test --boundary datasets/pool \\
      --out results/surrogates --models mlp gp rbf --sizes 100 300 1000
  wingbo surrogates list

evaluate: the input columns of `wingbo evaluate` (r0_mm, L_mm, C_R_mm, f_hz, phi_m_deg,
theta_root_deg, theta_tip_deg, c_theta; .csv, .parquet or .json); the output holds the inputs,
in_box, and the `wingbo evaluate` columns the model predicts (lift_g, lift_total_g, weight_g,
power_w, reynolds, p_star_w_per_g, slack_lift, slack_re, penalized_objective, feasible) plus
lift_std_g and power_std_w where the model has an uncertainty. reynolds and slack_re are exact
(closed form); lift and power are the model's.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("surrogates", help="fit, evaluate and benchmark surrogate models of the hover problem",
                       description="Surrogate models of lift and power trained on `wingbo dataset` folders: fit one, "
                                   "predict designs with it, or run the learning-curve benchmark.",
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    s = p.add_subparsers(dest="action", metavar="ACTION", parser_class=type(p))
    s.required = True

    f = s.add_parser("fit", help="fit a surrogate on a dataset and save it to one file")
    f.add_argument("--dataset", required=True, metavar="DIR", help="a `wingbo dataset` folder")
    f.add_argument("--model", required=True, metavar="NAME", help="registered surrogate (see `wingbo surrogates list`)")
    f.add_argument("--out", "-o", required=True, metavar="FILE", help="model file to write (e.g. model.pt)")
    f.add_argument("--n", type=int, default=None, metavar="N", help="train on the first N designs (default all)")
    f.add_argument("--seed", type=int, default=0, help="the model's seed (default 0)")
    f.add_argument("--option", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="model settings (JSON values), e.g. ensemble=2 hidden=[64,64] max_steps=5000")
    f.add_argument("--device", default="cpu", help="torch device: cpu (default), cuda or cuda:N")
    f.add_argument("--threads", type=int, default=None, metavar="T",
                   help="torch threads (default: the model's; the MLPs train on 1)")
    f.add_argument("--check", type=int, default=None, metavar="N",
                   help="after the fit, evaluate N fresh uniform designs of the box with the true model and report "
                        "the median and 95th-percentile relative errors of lift and power")
    f.add_argument("--check-seed", type=int, default=1, metavar="S", help="seed of the --check designs (default 1)")
    f.add_argument("--no-progress", action="store_true", help="no progress bar")
    f.set_defaults(func=_fit)

    e = s.add_parser("evaluate", help="predict designs with a saved surrogate")
    e.add_argument("--model", required=True, metavar="FILE", help="a file written by `wingbo surrogates fit`")
    src = e.add_mutually_exclusive_group(required=True)
    src.add_argument("--input", "-i", metavar="FILE", help="designs (.csv, .parquet or .json)")
    src.add_argument("--design", metavar="V1,...,V8", help="one design as 8 comma-separated numbers in column order")
    e.add_argument("--output", "-o", metavar="FILE", help="write results here (.csv, .parquet or .json); "
                                                          "default: print to the terminal")
    e.add_argument("--device", default="cpu", help="torch device: cpu (default), cuda or cuda:N")
    e.set_defaults(func=_evaluate)

    b = s.add_parser("benchmark", help="learning curves of surrogate models (resumable)")
    b.add_argument("--train", required=True, metavar="DIR", help="training dataset (its first n rows are size n)")
    b.add_argument("--test", required=True, metavar="DIR", help="box test dataset")
    b.add_argument("--boundary", metavar="DIR", help="dataset whose designs with |slack_lift| <= --band form the "
                                                     "near-boundary test set")
    b.add_argument("--band", type=float, default=0.05, help="near-boundary band of |slack_lift| (default 0.05)")
    b.add_argument("--out", "-o", required=True, metavar="DIR", help="results folder (cells/, report.md, figures)")
    b.add_argument("--models", nargs="+", default=None, metavar="NAME", help="models (default: all registered)")
    b.add_argument("--sizes", nargs="+", type=int, default=None, metavar="N",
                   help="training-set sizes (default 100 300 1000 3000 10000 100000 1000000)")
    b.add_argument("--seeds", nargs="+", type=int, default=[0], metavar="S", help="seeds (default 0)")
    b.add_argument("--option", nargs="+", action="extend", default=[], metavar="MODEL.KEY=VALUE",
                   help="model settings, e.g. mlp.max_steps=5000")
    b.add_argument("--max-n", nargs="+", action="extend", default=[], metavar="MODEL=N",
                   help="override a model's size limit, e.g. gp=1000")
    b.add_argument("--test-n", type=int, default=20000, help="designs of the box test set (default 20000)")
    b.add_argument("--device", default="cpu", help="torch device: cpu (default), cuda or cuda:N")
    b.add_argument("--threads", type=int, default=None, metavar="T", help="torch threads (default: torch's)")
    b.add_argument("--save-models", action="store_true", help="also write every fitted model to OUT/models/")
    b.add_argument("--report-only", action="store_true", help="only rewrite report.md and the figures")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=_benchmark)

    ls = s.add_parser("list", help="the registered surrogates and their settings")
    ls.set_defaults(func=_list)


def _value(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return text


def parse_options(items: list[str], flag: str = "--option") -> dict:
    """``["k=v", ...]`` -> ``{k: json(v)}`` (lists become tuples; a non-JSON value stays text)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise CommandError(f"{flag} {item!r}: expected KEY=VALUE")
        v = _value(value)
        out[key.strip()] = tuple(v) if isinstance(v, list) else v
    return out


def _threads(n: int | None) -> None:
    if n is not None:
        if n < 1:
            raise CommandError(f"--threads must be >= 1, got {n}")
        import torch

        torch.set_num_threads(n)


def _pct(summary: dict) -> str:
    """``lift 0.21 %, power 0.25 %`` (medians) with the 95th percentiles in brackets."""
    return ", ".join(f"{k} {100 * summary[k]['median_rel']:.3g} % (p95 {100 * summary[k]['p95_rel']:.3g} %)"
                     for k in ("lift", "power"))


def _fit(args: argparse.Namespace) -> int:
    from wingbo.jobs.surrogate_benchmark.check import check_surrogate, validation_errors
    from wingbo.surrogates import HoverSurrogate, make_surrogate
    from wingbo.surrogates.data import read_hover_data

    device_from_args(args.device)
    _threads(args.threads)
    if args.check is not None and args.check < 1:
        raise CommandError(f"--check must be >= 1, got {args.check}")
    out = Path(args.out)
    if not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise CommandError(f"{out}: the folder {out.parent} does not exist")
    options = {**parse_options(args.option), "seed": args.seed, "device": args.device}
    if args.threads is not None and any(f.name == "threads" for f in _fields(args.model)):
        options.setdefault("threads", args.threads)
    model = make_surrogate(args.model, **options)
    data = read_hover_data(args.dataset, n=args.n, gradients=model.uses_gradients)
    print(f"wingbo surrogates: fitting {model.name} on {len(data)} designs of {args.dataset}", file=sys.stderr,
          flush=True)
    with warnings.catch_warnings(record=True) as caught:  # the library's warnings, as one-line messages
        warnings.simplefilter("always", UserWarning)
        hs = HoverSurrogate(model, data.spec).fit(data, progress=not args.no_progress)
    for w in caught:
        print(f"wingbo surrogates: warning: {w.message}", file=sys.stderr)
    metrics = {}
    val = validation_errors(hs, data)
    if val is not None:
        metrics["validation"] = val
    check = None
    if args.check:
        print(f"wingbo surrogates: checking on {args.check} fresh uniform designs (true model, seed "
              f"{args.check_seed}) ...", file=sys.stderr, flush=True)
        check = check_surrogate(hs, args.check, seed=args.check_seed)
        metrics["check"] = check
    hs.save(out, metrics=metrics)
    info = model.card.get("fit_info") or {}
    budget = info.get("budget_seconds")
    extra = f" (budget {budget:.0f} s)" if budget else ""
    if "stop_reason" in info:
        extra += f", {info['stop_reason']}"
    if "range_excess" in info:
        extra += f", range excess {max(info['range_excess']):.2g}"
    print(f"{out}: {model.name} fitted on {len(data)} designs of {args.dataset} in {model.card['fit_seconds']:.1f} s"
          f"{extra}")
    if val is not None:
        print(f"validation ({val['n']} held-out designs), median relative error: {_pct(val)}")
    else:
        print("validation: none (the model fits every design); --check N measures it on fresh designs")
    if check is not None:
        print(f"check ({check['n']} fresh uniform designs, seed {check['seed']}, true model {check['true_seconds']:.1f} s),"
              f" median relative error: {_pct(check)}")
    return 0


def _fields(model: str) -> list:
    import dataclasses

    from wingbo.surrogates import SURROGATES

    cls = SURROGATES.get(model)
    return list(dataclasses.fields(cls.config_class)) if cls is not None else []


def _evaluate(args: argparse.Namespace) -> int:
    import numpy as np
    import pandas as pd
    import torch

    from wingbo.cli.tables import parse_design, read_designs, write_table
    from wingbo.space import COLUMNS, DesignError
    from wingbo.surrogates import HoverSurrogate

    device_from_args(args.device)
    hs = HoverSurrogate.load(args.model, device=args.device)
    space = hs.space
    if args.input:
        designs = read_designs(args.input, space)
    else:
        designs = parse_design(args.design)
    x = torch.tensor(designs[list(COLUMNS)].to_numpy(dtype=float), dtype=torch.float64)
    try:
        space.validate_physical(x)
    except DesignError as exc:
        msg = str(exc)
        if args.design and msg.startswith("row "):
            msg = "--design: " + msg.partition(": ")[2]
        raise CommandError(msg) from None
    table = designs.reset_index(drop=True).copy()
    inside = space.in_bounds(x).numpy()
    table["in_box"] = inside
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, values in hs.columns(space.to_unit(x)).items():
            table[name] = values
    if not inside.all():
        first = int(np.flatnonzero(~inside)[0])
        print(f"wingbo surrogates: warning: {int((~inside).sum())} design(s) outside the model's training box "
              f"({space.label}): extrapolated, expect larger errors; first: row {first + 1}", file=sys.stderr)
    if args.output:
        write_table(table, args.output)
        print(f"wrote {len(table)} row(s) to {args.output}", file=sys.stderr)
    else:
        with pd.option_context("display.max_columns", 30, "display.width", 180):
            print(table.to_string(index=False, float_format=lambda v: f"{v:.6g}"))
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    from wingbo.jobs.surrogate_benchmark import (DEFAULT_MODELS, SIZES, SurrogateBenchmarkConfig, planned_cells,
                                                 run_benchmark, write_report)

    device_from_args(args.device)
    options: dict[str, dict] = {}
    for key, value in parse_options(args.option).items():
        model, dot, name = key.partition(".")
        if not dot:
            raise CommandError(f"--option {key}=...: expected MODEL.KEY=VALUE, e.g. mlp.max_steps=5000")
        options.setdefault(model, {})[name] = value
    max_n = {}
    for k, v in parse_options(args.max_n, "--max-n").items():
        if isinstance(v, bool) or not isinstance(v, int):
            raise CommandError(f"--max-n {k}={v}: N must be an integer")
        max_n[k] = v
    cfg = SurrogateBenchmarkConfig(train=args.train, test=args.test, boundary=args.boundary, band=args.band,
                                   test_n=args.test_n, models=tuple(args.models or DEFAULT_MODELS),
                                   sizes=tuple(args.sizes or SIZES), seeds=tuple(args.seeds), max_n=max_n,
                                   options=options, threads=args.threads, device=args.device,
                                   save_models=args.save_models)
    out = Path(args.out)
    done = []
    if not args.report_only:
        done = run_benchmark(cfg, out, progress=not args.no_progress)
    skipped = [(c.model, c.n, c.skip) for c in planned_cells(cfg) if c.skip]
    report = write_report(out, skipped, title="Surrogate benchmark")
    print(f"{out}: {len(done)} cell(s) run now; report {report}")
    return 0


def _list(args: argparse.Namespace) -> int:
    import dataclasses

    from wingbo.surrogates import SURROGATES, unavailable_reason

    for name, cls in SURROGATES.items():
        why = unavailable_reason(name)
        flags = [f for f, on in (("std", cls.has_std), ("gradients", cls.uses_gradients),
                                 ("autograd", cls.differentiable)) if on]
        limit = f"max_n {cls.max_n:,}" if cls.max_n else "no size limit"
        print(f"{name:12s} {cls.__name__} ({', '.join(flags) or '-'}; {limit})" + (f"  [unavailable: {why}]" if why else ""))
        fields = ", ".join(f"{f.name}={f.default!r}" for f in dataclasses.fields(cls.config_class)
                           if f.name not in ("seed", "device"))
        print(f"{'':12s} options: {fields or '(none)'}")
    return 0
