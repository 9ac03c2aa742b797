"""``wingbo evaluate``: evaluate designs with the UBET model and the hover problem."""

from __future__ import annotations

import argparse
import sys
import warnings

import numpy as np
import pandas as pd
import torch

from wingbo.cli.common import add_model_options, problem_from_args
from wingbo.cli.common import CommandError, check_output_file
from wingbo.cli.tables import parse_design, read_designs, write_table
from wingbo.problems.hover import HoverProblem, OUTPUT_COLUMNS
from wingbo.space import COLUMNS, PAPER_OPTIMUM, DesignError

__all__ = ["register", "evaluate_table", "format_report"]

_EPILOG = f"""
input columns (display units, any order, nothing else):
  {', '.join(COLUMNS)}
  = root offset [mm], wing length [mm], root chord [mm], flapping frequency [Hz],
    flapping amplitude [deg], pitch amplitude at root and tip [deg], C_theta [-]

examples:
  wingbo evaluate                                  # the paper's Table 2 design, as a readable report
  wingbo evaluate --design 72.27,179.81,51.95,6.54,65.88,39.01,75.96,3.18
  wingbo evaluate --input designs.csv --output results.parquet
  wingbo evaluate --input designs.csv --output results.csv --n-span 12 --n-time 40

output columns: the input columns, in_bounds, and {', '.join(list(OUTPUT_COLUMNS)[:4])}, ... (see docs/cli.md).
Designs outside the optimisation box are evaluated (in_bounds = false) with a warning;
physically meaningless ones stop the command with one error line and no output file.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="evaluate designs (default: the paper's Table 2 design)",
                       description="Evaluate flapping-wing designs with the UBET model: lift, power, Re, "
                                   "constraint slacks and the objective P*.",
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", "-i", metavar="FILE", help="designs to evaluate (.csv, .parquet or .json)")
    src.add_argument("--design", metavar="V1,...,V8", help="one design as 8 comma-separated numbers in column order")
    p.add_argument("--output", "-o", metavar="FILE",
                   help="write results here (.csv, .parquet or .json by extension); default: print to the terminal")
    p.add_argument("--no-progress", action="store_true",
                   help=f"no progress bar (shown for tables of more than {PROGRESS_CHUNK} designs)")
    add_model_options(p)
    p.set_defaults(func=_run)


#: designs per call when a large table is evaluated with a progress bar
PROGRESS_CHUNK = 16384


def evaluate_table(problem: HoverProblem, designs: pd.DataFrame, progress: bool = False) -> pd.DataFrame:
    """Inputs (display-unit columns) -> inputs + ``in_bounds`` + every ``OUTPUT_COLUMNS`` column.
    ``progress``: for more than ``PROGRESS_CHUNK`` designs, evaluate them in chunks of that size
    under a tqdm bar on stderr (designs/s and an estimate of the time left); the values do not
    depend on it."""
    x = torch.tensor(designs[list(COLUMNS)].to_numpy(dtype=float), dtype=torch.float64)
    out = designs.reset_index(drop=True).copy()
    out["in_bounds"] = problem.space.in_bounds(x).numpy()
    if progress and x.shape[0] > PROGRESS_CHUNK:
        from tqdm.auto import tqdm

        cols: dict[str, list] = {}
        with tqdm(total=x.shape[0], unit="design", unit_scale=True, desc="wingbo evaluate", file=sys.stderr,
                  dynamic_ncols=True, leave=False) as bar:
            for chunk in x.split(PROGRESS_CHUNK):
                for name, values in problem.output_columns(problem.evaluate_designs(chunk)).items():
                    cols.setdefault(name, []).append(np.asarray(values))
                bar.update(chunk.shape[0])
        for name, parts in cols.items():
            out[name] = np.concatenate(parts)
        return out
    res = problem.evaluate_designs(x)
    for name, values in problem.output_columns(res).items():
        out[name] = values
    return out


def _warn_out_of_bounds(problem: HoverProblem, table: pd.DataFrame) -> None:
    outside = ~table["in_bounds"].to_numpy()
    if not outside.any():
        return
    first = int(np.flatnonzero(outside)[0])
    cols = []
    for p in problem.space.parameters:
        v = float(table.loc[first, p.column])
        if not (p.lower - 1e-9 * p.span <= v <= p.upper + 1e-9 * p.span):
            cols.append(f"{p.column} = {v:g} not in [{p.lower:g}, {p.upper:g}]")
    print(f"wingbo evaluate: warning: {int(outside.sum())} design(s) outside the optimisation box "
          f"({problem.space.label}), evaluated anyway; first: row {first + 1}: {'; '.join(cols)}", file=sys.stderr)


def _run(args: argparse.Namespace) -> int:
    check_output_file(args.output, "--output", (args.input,))
    problem = problem_from_args(args)
    if args.input:
        designs = read_designs(args.input, problem.space)
    elif args.design:
        designs = parse_design(args.design)
    else:
        designs = pd.DataFrame([list(PAPER_OPTIMUM)], columns=list(COLUMNS))
    try:
        problem.space.validate_physical(torch.tensor(designs.to_numpy(dtype=float)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            table = evaluate_table(problem, designs, progress=not args.no_progress)
    except DesignError as exc:
        msg = str(exc)
        if args.design and msg.startswith("row "):  # one design: no (0-based) row number
            msg = "--design: " + msg.partition(": ")[2]
        raise CommandError(msg) from None
    _warn_out_of_bounds(problem, table)
    nonconv = int((~table["converged"]).sum())
    if nonconv:
        print(f"wingbo evaluate: warning: {nonconv} design(s) with non-converged inflow points "
              "(column nonconverged_points)", file=sys.stderr)
    if args.output:
        write_table(table, args.output)
        print(f"wrote {len(table)} row(s) to {args.output}", file=sys.stderr)
    elif len(table) == 1:
        title = "the paper's Table 2 design" if not (args.input or args.design) else "design"
        print(format_report(problem, table.iloc[0], title))
    else:
        with pd.option_context("display.max_columns", 20, "display.width", 160):
            show = list(COLUMNS) + ["in_bounds", "lift_g", "power_w", "reynolds", "p_star_w_per_g",
                                    "slack_lift", "slack_re", "feasible"]
            print(table[show].to_string(index=False, float_format=lambda v: f"{v:.6g}"))
    return 0


def format_report(problem: HoverProblem, row: pd.Series, title: str = "design") -> str:
    """A readable report of one evaluated design (one row of ``evaluate_table``)."""
    res = problem.evaluator.resolution
    lines = [f"wingbo evaluate: {title}  (resolution: {res.scheme}, {res.n_span} x {res.n_time}; "
             f"mass {problem.mass_g:g} g; box {problem.space.label})", "", "Design"]
    for p in problem.space.parameters:
        unit = p.unit or "-"
        flag = "" if p.lower - 1e-9 <= row[p.column] <= p.upper + 1e-9 else "   (outside the box)"
        lines.append(f"  {p.column:<16}{row[p.column]:>10.4g} {unit:<4} {p.description}{flag}")
    f = lambda k: float(row[k])  # noqa: E731
    lines += [
        "",
        "Lift (mean vertical force)",
        f"  one wing          {f('lift_g'):9.4f} g   = translational {f('lift_translational_g'):.4f}"
        f" + rotational {f('lift_rotational_g'):.4f} + added mass {f('lift_added_mass_g'):.4f}"
        f" + inertial {f('lift_inertial_g'):.4f}",
        f"  two wings         {f('lift_total_g'):9.4f} g   vs weight {f('weight_g'):.4f} g"
        f"   -> slack_lift = 2F/(mg) - 1 = {f('slack_lift'):+.6f}",
        "",
        "Mechanical power of one wing (positive parts, P46-P49)",
        f"  total P_m         {f('power_w'):9.5f} W   = aero {f('power_aero_w'):.5f} + inertial {f('power_inertial_w'):.5f}",
        f"  flapping  T R A I {f('power_flap_trans_w'):.5f}  {f('power_flap_rot_w'):.5f}  "
        f"{f('power_flap_added_w'):.5f}  {f('power_flap_inertial_w'):.5f} W",
        f"  pitching  T R A I {f('power_pitch_trans_w'):.5f}  {f('power_pitch_rot_w'):.5f}  "
        f"{f('power_pitch_added_w'):.5f}  {f('power_pitch_inertial_w'):.5f} W",
        "",
        f"Reynolds number     {f('reynolds'):9.1f}       limit {problem.re_max:g}   -> slack_re = 1 - Re/Re_max = "
        f"{f('slack_re'):+.6f}",
        f"Geometry            AR {f('aspect_ratio'):.4f}, S {f('area_mm2'):.1f} mm^2, R2 {f('r2_mm'):.2f} mm, "
        f"c_bar {f('mean_chord_mm'):.3f} mm, wing mass {f('wing_mass_g'):.4f} g",
        "",
        f"Objective P*        {f('p_star_w_per_g'):.6f} W/g   (one wing's power / body mass)",
        f"Penalised F (P51)   {f('penalized_objective'):.6f} W/g",
        f"Feasible            {'yes' if bool(row['feasible']) else 'no'}"
        + ("" if bool(row["converged"]) else f"   (warning: {int(row['nonconverged_points'])} inflow points"
                                               " did not converge)"),
    ]
    return "\n".join(lines)
