"""``wingbo optimize`` (run or resume an optimisation) and ``wingbo runs`` (summarise runs)."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import re
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from wingbo.cli.common import MODEL_ARGS, CommandError, add_model_options, device_from_args, one_line_errors
from wingbo.problems.hover_spec import HoverSpec
from wingbo.termination import STOP_HELP, from_descriptions, parse_stop
from wingbo.errors import RecordsError
from wingbo.records import is_run_dir, read_metadata, read_run
from wingbo.space import PAPER_OPTIMUM

__all__ = ["register", "parse_option", "DEFAULT_METHOD", "DEFAULT_MO_METHOD", "DEFAULT_BUDGET", "DEFAULT_RUNS_ROOT",
           "format_front", "write_pareto_figure"]

#: bo-grad (BO + SLSQP polish on the model's autograd gradients) reached the model's optimum within
#: 0.1 % after 27-33 evaluations on each of 5 benchmark seeds; bo's median regret at 100 is 0.068 % (docs/results.md)
DEFAULT_METHOD = "bo-grad"
DEFAULT_BUDGET = 100
DEFAULT_SEED = 0
DEFAULT_BATCH_SIZE = 1
DEFAULT_RUNS_ROOT = "data/runs"  # the git-ignored data/ home (data/README.md)
#: the method of a multi-objective run (``--objectives`` with two or more names) when --method is left out:
#: constrained qLogNEHVI with the front polished on the model's gradients
DEFAULT_MO_METHOD = "mobo-grad"
#: front points printed at the end of a multi-objective run (evenly spread along the front when it has more)
FRONT_ROWS = 12
#: the figure of a multi-objective run's designs and front, in its run directory
PARETO_FIGURE = "pareto.png"
#: the main job stops when bo-grad declares convergence (its polish ended at a KKT point and the
#: trust region collapsed around it): the budget's remaining evaluations could not improve it
DEFAULT_STOP = ("converged",)

# model options of cli_common that identify the problem (the device does not: a run may be
# resumed on another device)
_PROBLEM_ARGS = tuple(k for k in MODEL_ARGS if k != "device")
_UNSET = object()

_OPTIMIZE_EPILOG = f"""
examples:
  wingbo optimize                                   # default bo-grad on the paper's problem, new run under data/runs/
  wingbo optimize --method sobol --budget 200 --seed 3
  wingbo optimize --method bo --batch-size 4 --budget 60 --option num_restarts=20
  wingbo optimize --objectives power,tip_radius --method sobol   # a Pareto front of P* and tip radius
  wingbo optimize --run-dir runs/bo-s0-20250101-120000   # resume (or --budget N to extend) a run
  wingbo runs runs/*                                # summary table of runs

Re-running on an existing --run-dir continues where it stopped (no duplicated or lost
samples; the finished run equals an uninterrupted one). Options left out are taken from
the stored run; options that differ from it are refused, except a larger --budget, which
extends the run. Ctrl-C stops cleanly; re-run the same command to resume.
Default budget {DEFAULT_BUDGET}; records: <run-dir>/parts/*.parquet, read with wingbo.read_run(run_dir).
With --objectives (two or more of power, tip_radius, wing_mass, frequency) the run ends by
printing its Pareto front and hypervolume and writing <run-dir>/{PARETO_FIGURE} (the designs
coloured by frequency, the front, and the stored exact front where there is one).
"""


def register(sub: argparse._SubParsersAction) -> None:
    from wingbo.optim.registry import METHODS

    p = sub.add_parser("optimize", help="run (or resume) an optimisation; default BO with a gradient polish (bo-grad) on the paper's problem",
                       description="Optimise the hover problem with one method, recording every sample to "
                                   "parquet in a run directory; resumable.",
                       epilog=_OPTIMIZE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("run")
    g.add_argument("--method", "-m", default=None, metavar="{" + ",".join(METHODS) + "}",
                   help=f"optimiser (default {DEFAULT_METHOD})")
    g.add_argument("--objectives", default=None, metavar="NAMES",
                   help="what is minimised: power (P*, the default) or two or more comma-separated names of "
                        "power, tip_radius, wing_mass, frequency (a multi-objective run; default method "
                        f"{DEFAULT_MO_METHOD})")
    g.add_argument("--budget", "-n", type=int, default=None, metavar="N",
                   help=f"total evaluations, initial design included (default {DEFAULT_BUDGET})")
    g.add_argument("--seed", "-s", type=int, default=None, metavar="S", help=f"optimiser seed (default {DEFAULT_SEED})")
    g.add_argument("--batch-size", "-q", type=int, default=None, metavar="Q",
                   help=f"points per iteration (default {DEFAULT_BATCH_SIZE}); the last batch is truncated to the budget")
    g.add_argument("--run-dir", "-d", default=None, metavar="DIR",
                   help="run directory; an existing run there is resumed (default: a new folder under "
                        "--runs-root named <method>-s<seed>-<time>)")
    g.add_argument("--runs-root", default=DEFAULT_RUNS_ROOT, metavar="DIR",
                   help=f"where new run directories go (default {DEFAULT_RUNS_ROOT}/)")
    g.add_argument("--stop", action="append", default=None, metavar="RULE",
                   help=f"stop before the budget when a rule holds (repeatable): {STOP_HELP}. Default for a new "
                        f"run: {' '.join(DEFAULT_STOP)}; a resumed run keeps its rules; --budget on an existing run "
                        "extends it to the budget (add --stop to stop early again)")
    o = p.add_argument_group("method options")
    o.add_argument("--option", "-o", action="append", default=None, metavar="KEY=VALUE",
                   help="an option of the method's from_problem (repeatable); VALUE is read as JSON "
                        "(numbers, true/false, null, lists) or else as a string")
    o.add_argument("--n-init", type=int, default=None, metavar="N",
                   help="initial-design size, for methods that have one (= --option n_init=N)")
    e = p.add_argument_group("evaluation and output")
    e.add_argument("--chunk-size", type=int, default=1, metavar="K",
                   help="points per evaluation call (default 1: every point is recorded as soon as it is "
                        "evaluated); 0 = the whole batch in one vectorised call")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.add_argument("--quiet", action="store_true", help="print only the run directory and the best objective")
    add_model_options(p)
    # model options not given on the command line come from a stored run (or their defaults)
    p.set_defaults(func=_optimize, **{k: _UNSET for k in _PROBLEM_ARGS})
    one_line_errors(p, "optimize")


# ---------------------------------------------------------------------------------------- options
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def parse_option(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` -> (key, value): VALUE as JSON if it parses (also True/False/None), else a string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise CommandError(f"--option {text!r}: expected KEY=VALUE")
    if not _KEY.match(key):
        raise CommandError(f"--option {text!r}: {key!r} is not a valid option name")
    raw = raw.strip()
    literal = {"True": True, "False": False, "None": None}
    if raw in literal:
        return key, literal[raw]
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    if isinstance(value, float) and not math.isfinite(value):
        raise CommandError(f"--option {text!r}: value must be finite")
    return key, value


def _options_from_args(args: argparse.Namespace, method: str) -> dict[str, Any] | None:
    if args.option is None and args.n_init is None:
        return None
    opts: dict[str, Any] = {}
    for text in args.option or ():
        k, v = parse_option(text)
        if k in opts:
            raise CommandError(f"--option {k} given twice")
        opts[k] = v
    if args.n_init is not None:
        key = "n_init"  # one name for the initial-design size in every method
        if key in opts and opts[key] != args.n_init:
            raise CommandError(f"--n-init and --option {key} disagree")
        if args.n_init < 1:
            raise CommandError(f"--n-init must be >= 1, got {args.n_init}")
        opts[key] = args.n_init
    return opts


# ---------------------------------------------------------------------------------------- optimize
def _resolve(name: str, given: Any, stored: dict[str, Any] | None, key: str, default: Any, run_dir: Path) -> Any:
    if stored is None or key not in stored:
        return default if given is None else given
    if given is None:
        return stored[key]
    if given != stored[key]:
        raise CommandError(f"{run_dir} was run with {name} {stored[key]!r}, not {given!r}; "
                           f"leave {name} out to resume it, or use another --run-dir")
    return given


def _new_run_dir(root: Path, method: str, seed: int) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = root / f"{method}-s{seed}-{stamp}"
    path, k = base, 2
    while path.exists():
        path, k = Path(f"{base}-{k}"), k + 1
    return path


def _stop_rules(args: argparse.Namespace, stored: dict[str, Any] | None) -> list:
    """The stop rules of this call (``wingbo.termination`` criteria): the ``--stop`` ones; else,
    resuming, none when ``--budget`` is given (an extension runs to the new budget) and the
    stored run's rules otherwise; else the default (``DEFAULT_STOP``)."""
    if args.stop is not None:
        return parse_stop(args.stop)
    if stored is not None:
        return [] if args.budget is not None else from_descriptions(stored.get("stop") or [])
    return parse_stop(DEFAULT_STOP)


def _optimize(args: argparse.Namespace) -> int:
    from wingbo.optim.registry import (METHODS, MethodUnavailableError, OptionError, UnknownMethodError,
                                       make_resumed_optimizer)
    from wingbo.evaluators import LocalEvaluator
    from wingbo.runner import RunOptions, run

    for flag, value in (("--budget", args.budget), ("--batch-size", args.batch_size)):
        if value is not None and value < 1:
            raise CommandError(f"{flag} must be >= 1, got {value}")
    if args.seed is not None and args.seed < 0:
        raise CommandError(f"--seed must be >= 0, got {args.seed}")
    if args.chunk_size < 0:
        raise CommandError(f"--chunk-size must be >= 0, got {args.chunk_size}")
    if args.method is not None and args.method not in METHODS:
        raise CommandError(f"unknown --method {args.method!r}; choose one of {', '.join(METHODS)}")

    stored: dict[str, Any] | None = None
    run_dir = Path(args.run_dir) if args.run_dir else None
    if run_dir is not None and run_dir.exists():
        if not run_dir.is_dir():
            raise CommandError(f"--run-dir {run_dir}: exists and is not a directory")
        if is_run_dir(run_dir):
            try:
                stored = read_metadata(run_dir)
            except RecordsError as exc:
                raise CommandError(str(exc)) from None
        elif any(p.name != ".lock" for p in run_dir.iterdir()):  # a run killed before run.json: only its lock
            raise CommandError(f"--run-dir {run_dir}: exists, is not empty and is not a wingbo run directory")
    where = run_dir or Path(".")
    cfg = (stored or {}).get("config") or {}
    stored_problem = cfg.get("problem_args", {}) if stored else {}
    base = HoverSpec.from_dict(stored_problem, source=f"{where}: problem") if stored_problem else HoverSpec()
    if args.objectives is not None:
        objectives = replace(base, objectives=args.objectives).objectives
        if stored is not None and objectives != base.objectives:
            raise CommandError(f"{where} was run with --objectives {','.join(base.objectives)}, not "
                               f"{','.join(objectives)}; leave --objectives out to resume it, or use another --run-dir")
        base = replace(base, objectives=objectives)
    default_method = DEFAULT_MO_METHOD if len(base.objectives) > 1 else DEFAULT_METHOD
    method = _resolve("--method", args.method, stored, "method", default_method, where)
    options = _options_from_args(args, method)
    seed = _resolve("--seed", args.seed, stored, "seed", DEFAULT_SEED, where)
    batch_size = _resolve("--batch-size", args.batch_size, stored, "batch_size", DEFAULT_BATCH_SIZE, where)
    options = _resolve("--option", options, cfg if stored else None, "options", {}, where)
    budget = args.budget if args.budget is not None else (stored or {}).get("budget", DEFAULT_BUDGET)
    stop = _stop_rules(args, stored)
    if stored is not None and budget < int(stored.get("budget", 0)):
        raise CommandError(f"{where} has budget {stored['budget']}; --budget may keep or extend it, not shrink it")
    # the problem: the stored run's spec (or the defaults), with the options given now; a given
    # option that differs from the stored run's is refused
    for k in _PROBLEM_ARGS:
        given = getattr(args, k)
        flag = "--" + k.replace("_", "-")
        if given is _UNSET:
            setattr(args, k, getattr(base, k))
        elif (k in ("n_span", "n_time") and stored_problem.get(k, 0) is None
              and given == getattr(base.resolution(), k)):
            setattr(args, k, None)  # the stored run's default resolution, given explicitly: the same problem
        elif k in stored_problem and stored_problem[k] != given:
            was = stored_problem[k]
            if was is None and k in ("n_span", "n_time"):
                was = f"the default {getattr(base.resolution(), k)}"
            else:
                was = repr(was)
            raise CommandError(f"{where} was run with {flag} {was}, not {given!r}; leave "
                               f"{flag} out to resume it, or use another --run-dir")
    device_from_args(args.device)
    spec = replace(base, **{k: getattr(args, k) for k in _PROBLEM_ARGS}, device=args.device)
    problem_args = spec.identity()
    problem = spec.build()
    try:
        # a run started under other defaults resumes with the settings it was started with
        optimizer, pinned = make_resumed_optimizer(method, problem, seed, options, (stored or {}).get("optimizer"))
    except (UnknownMethodError, MethodUnavailableError, OptionError) as exc:
        raise CommandError(str(exc)) from None
    except (TypeError, ValueError, RuntimeError) as exc:  # invalid option values
        raise CommandError(f"method {method!r}: {exc}") from None

    if run_dir is None:
        run_dir = _new_run_dir(Path(args.runs_root), method, seed)
    if pinned and not args.quiet:
        print(f"wingbo optimize: {run_dir} was started with other defaults; resuming it with its stored "
              f"settings {', '.join(f'{k}={v!r}' for k, v in sorted(pinned.items()))}", file=sys.stderr)
    if not args.quiet:
        verb = "resuming" if stored else "starting"
        print(f"wingbo optimize: {verb} {method} (seed {seed}, budget {budget}, batch size {batch_size}) "
              f"in {run_dir}", file=sys.stderr)
    evaluator = LocalEvaluator(chunk_size=args.chunk_size or None)
    summary = run(problem, optimizer, budget, run_dir, batch_size=batch_size, stop=stop,
                  progress=not (args.no_progress or args.quiet), evaluator=evaluator,
                  options=RunOptions(method=method, config={"options": options, "problem_args": problem_args},
                                     resume_hint=f"wingbo optimize --run-dir {run_dir}"))

    if problem.n_objectives > 1:
        figure = write_pareto_figure(problem, run_dir)
        if args.quiet:
            print(f"{run_dir}\t{summary.hypervolume:.6g}")
        else:
            print(format_front(problem, run_dir, summary))
            if figure is not None:
                print(f"figure: {figure}")
    elif args.quiet:
        print(f"{run_dir}\t{summary.best_objective:.6g}")
    else:
        print(format_result(problem, run_dir, summary))
    if summary.status == "interrupted":
        return 130
    return 0


def _run_header(run_dir: Path, summary) -> list[str]:
    """The first lines of a run's ending: its counts and records, and why it stopped."""
    lines = [f"run {summary.run_id}: {summary.n_evaluations} of {summary.budget} evaluations "
             f"({summary.status}), {summary.n_feasible} feasible, {summary.n_failed} failed; "
             f"records in {run_dir}"]
    if summary.stop_reason:
        lines.append(f"stopped: {summary.stop_reason}")
    return lines


def format_result(problem, run_dir: Path, summary) -> str:
    """The best design found next to the paper's Table 2 design (both under ``problem``)."""
    df = read_run(run_dir)
    lines = _run_header(run_dir, summary)
    lines.append("")
    if summary.best_eval_index is None:
        lines.append("no feasible design found")
        fin = df[np.isfinite(df["penalized_objective"].to_numpy(dtype=float))] if len(df) else df
        if not len(fin):
            return "\n".join(lines)
        best = fin.loc[fin["penalized_objective"].idxmin()]
        label = f"lowest F (eval {int(best['eval_index'])})"
    else:
        best = df[df["eval_index"] == summary.best_eval_index].iloc[0]
        label = f"best found (eval {summary.best_eval_index})"
    paper = torch.tensor([PAPER_OPTIMUM], dtype=torch.float64)
    ref = problem.evaluate(problem.space.to_unit(paper))
    ref_cols = {**problem.design_columns(problem.space.to_unit(paper)),
                **{k: v.numpy() for k, v in ref.extras.items()}}
    ref_cols["feasible"] = ref.feasible.numpy()
    rows = list(problem.space.columns) + ["p_star_w_per_g", "penalized_objective", "lift_total_g", "power_w",
                                          "reynolds", "slack_lift", "slack_re", "feasible"]
    width = max(len(label), 13)
    lines.append(f"{'':<22}{label:>{width}}  {'paper Table 2':>{width}}")
    for k in rows:
        a = best[k] if k in best.index else float("nan")
        b = ref_cols[k][0] if k in ref_cols else float("nan")
        lines.append(f"{k:<22}{_fmt(a):>{width}}  {_fmt(b):>{width}}")
    return "\n".join(lines)


def _front_rows(problem, df: pd.DataFrame) -> pd.DataFrame:
    """The feasible Pareto-optimal rows of a multi-objective run, sorted by its second objective."""
    from wingbo.optim.pareto import pareto_mask
    from wingbo.records import objective_matrix

    if not len(df):
        return df
    Y = objective_matrix(df, problem.objective_names)
    mask = pareto_mask(torch.tensor(Y), torch.tensor(df["feasible"].to_numpy(dtype=bool))).numpy()
    front = df[mask]
    return front.sort_values(f"objective_{problem.objective_names[1]}", kind="stable")


def format_front(problem, run_dir: Path, summary) -> str:
    """The end of a multi-objective run: the counts, the hypervolume (against the stored exact
    front's, where known) and a short table of the front (at most ``FRONT_ROWS`` rows, evenly
    spread along it): evaluation, every objective and the frequency."""
    df = read_run(run_dir)
    lines = _run_header(run_dir, summary)
    ref, top = problem.hypervolume_reference, problem.max_hypervolume
    if ref is not None:
        hv = f"hypervolume {summary.hypervolume:.6g} at reference point ({', '.join(f'{v:.6g}' for v in ref)})"
        if top is not None:
            hv += (f"; the exact front's {top:.6g}: {100 * summary.hypervolume / top:.2f} %, "
                   f"log10 regret {summary.log_hypervolume_regret:.3g}")
        lines.append(hv)
    front = _front_rows(problem, df)
    lines.append("")
    if not len(front):
        lines.append("no feasible design found")
        return "\n".join(lines)
    picks = front
    if len(front) > FRONT_ROWS:
        picks = front.iloc[np.unique(np.round(np.linspace(0, len(front) - 1, FRONT_ROWS)).astype(int))]
        lines.append(f"Pareto front ({len(picks)} of its {len(front)} points)")
    else:
        lines.append(f"Pareto front ({len(front)} point{'' if len(front) == 1 else 's'})")
    cols = [f"objective_{n}" for n in problem.objective_names]
    extra = [c for c in ("f_hz",) if c in front.columns and c not in problem.objective_names]
    heads = ["eval"] + [_SHORT_LABELS.get(n, n) for n in (*problem.objective_names, *extra)]
    width = max(10, *(len(h) for h in heads)) + 2
    lines.append("".join(f"{h:>{width}}" for h in heads))
    for _, row in picks.iterrows():
        vals = [str(int(row["eval_index"]))] + [_fmt(row[c]) for c in cols + extra]
        lines.append("".join(f"{v:>{width}}" for v in vals))
    return "\n".join(lines)


def write_pareto_figure(problem, run_dir: Path) -> Path | None:
    """``<run_dir>/pareto.png``: the run's designs coloured by frequency, its front and the stored
    exact front of the problem (``wingbo.plots.plot_pareto``); None for a run with no records."""
    from wingbo.plots import plot_pareto, save_figure
    from wingbo.problems.fronts import reference_front
    from wingbo.records import objective_matrix

    df = read_run(run_dir)
    if not len(df):
        return None
    spec = getattr(problem, "spec", None)
    ref = reference_front(spec) if spec is not None else None
    colour = df["f_hz"].to_numpy(dtype=float) if "f_hz" in df.columns else None
    fig = plot_pareto(objective_matrix(df, problem.objective_names), df["feasible"].to_numpy(dtype=bool),
                      [_axis_label(n) for n in problem.objective_names], colour=colour,
                      reference_front=None if ref is None else ref.front.numpy())
    (path,) = save_figure(fig, Path(run_dir) / PARETO_FIGURE, formats=("png",), dpi=150)
    return path


#: table headings of the hover problem's objective columns
_SHORT_LABELS = {"p_star_w_per_g": "P* [W/g]", "tip_radius_mm": "R [mm]", "wing_mass_g": "m_wing [g]",
                 "f_hz": "f [Hz]"}
#: axis labels of the hover problem's objective columns
_AXIS_LABELS = {"p_star_w_per_g": "P* [W/g]", "tip_radius_mm": "tip radius R [mm]", "wing_mass_g": "wing mass [g]",
                "f_hz": "frequency f [Hz]"}


def _axis_label(column: str) -> str:
    return _AXIS_LABELS.get(column, column)


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if v is None or v is pd.NA:
        return "-"
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    return "-" if math.isnan(x) else f"{x:.6g}"
