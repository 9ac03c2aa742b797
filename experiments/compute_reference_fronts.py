"""Compute the exact Pareto fronts of the hover problem and write ``wingbo/data/front_hover_*.json``.

    python experiments/compute_reference_fronts.py                          # (P*, R), (P*, f), (P*, wing mass)
    python experiments/compute_reference_fronts.py --objectives power,tip_radius
    python experiments/compute_reference_fronts.py --quick --out /tmp/f.json # a smoke run, seconds
    python experiments/compute_reference_fronts.py --objectives power,tip_radius --figure docs/figures/front_hover_power_tip_radius.png
                                                                            # the stored front's figure only

Method (``wingbo.optim.front.epsilon_constraint_front``): the paper's hover problem (30 g,
Table 1 box, Re <= 13000, the default resolution) with two objectives; P* is minimised
subject to the other objective <= level at ``--levels`` levels spread evenly over the
front's range, each by SLSQP on the evaluator's autograd gradients from the neighbouring
levels' solutions and from the best scan points feasible at the level; the P* anchor also
starts from the stored reference optimum. ``check_levels`` then re-solves a few levels from
the starts of another Sobol scan only (no continuation); the JSON records the relative
differences.

The JSON (``HoverProblem.hypervolume_reference`` / ``max_hypervolume`` read it): the
objectives (record columns), the HoverSpec identity, ``reference_point`` (BoTorch's
``infer_reference_point``: the front's nadir + 10 % of its range), ``hypervolume`` (the
continuous front's: the trapezoid rule between the evenly spaced levels, Richardson-extrapolated
where it converges at second order (``front_hypervolumes``); ``hypervolume_trapezoid`` without
the extrapolation) with ``hypervolume_points`` (of exactly
the stored points, a lower bound), ``hypervolume_upper`` (an upper bound) and
``best_hypervolume_of_k_points`` (the most that k designs can reach: ``best_subset_hypervolume``), ``front``
(``p x 2`` objective values), ``designs_u`` (unit cube), ``designs`` (display units), the
checks, the settings, the command, the time it took and the date.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch

from wingbo._util.data import DATA_DIR
from wingbo.optim.front import best_subset_hypervolume, check_levels, epsilon_constraint_front
from wingbo.problems.hover_spec import HoverSpec

PAIRS = ("power,tip_radius", "power,frequency", "power,wing_mass")
#: the numbers of designs whose best reachable hypervolume the file records
SUBSETS = (10, 20, 30, 50, 100)


def front_file(objectives: tuple[str, ...]) -> str:
    """The package-data file name of a hover front (``front_hover_power_tip_radius.json``)."""
    return "front_hover_" + "_".join(objectives) + ".json"


def compute(objectives: tuple[str, ...], args: argparse.Namespace) -> dict:
    spec = HoverSpec(objectives=objectives)
    problem = spec.build()
    optimum = json.loads((DATA_DIR / "reference_optimum.json").read_text())["design_unit_cube"]
    t0, cpu0 = time.perf_counter(), time.process_time()
    front = epsilon_constraint_front(problem, minimise=0, constrain=1, n_levels=args.levels, n_sobol=args.n_sobol,
                                     n_starts=args.n_starts, seed=args.seed, extra_starts=[optimum],
                                     progress=lambda s: print(s, flush=True))
    n = len(front.points)
    picks = sorted({int(round(i)) for i in np.linspace(1, n - 2, args.checks)}) if args.checks and n > 2 else []
    front.checks = check_levels(problem, front, picks, seed=args.seed + 1, n_sobol=args.n_sobol,
                                n_starts=args.check_starts)
    for c in front.checks:
        print(f"check level {c['index']}: front {c['front']:.10g}, re-solved {c['resolved']:.10g} "
              f"(rel. {c['relative_difference']:+.2e})", flush=True)
    values = front.front()
    increasing = bool(np.all(np.diff(values[:, 1]) > 0))
    monotone = bool(np.all(np.diff(values[:, 0]) <= 1e-12 * np.abs(values[:-1, 0])))
    u = torch.as_tensor([p.u for p in front.points], dtype=torch.float64)
    designs = problem.design_columns(u)
    doc = {
        "description": f"The exact Pareto front of the hover problem (30 g, Table 1 box, Re <= 13000, default "
                       f"resolution) in ({', '.join(problem.objective_names)}), all minimised: an epsilon-"
                       f"constraint sweep of SLSQP on the model's gradients.",
        "objectives": list(problem.objective_names),
        "spec": spec.identity(),
        "reference_point": front.reference_point,
        "reference_point_rule": "botorch infer_reference_point(front, scale=0.1): the front's nadir + 10 % of "
                                "its range in each objective",
        "hypervolume": front.hypervolume,
        "hypervolume_points": front.hypervolume_points,
        "hypervolume_upper": front.hypervolume_upper,
        "hypervolume_trapezoid": front.hypervolume_trapezoid,
        "best_hypervolume_of_k_points": {str(k): v for k, v in
                                         best_subset_hypervolume(values, front.reference_point, SUBSETS).items()},
        "front": values.tolist(),
        "levels": [p.level for p in front.points],
        "designs_u": u.tolist(),
        "designs": [{k: float(v[i]) for k, v in designs.items()} for i in range(n)],
        "slacks": [p.slacks for p in front.points],
        "winning_start": [p.start for p in front.points],
        "level_evaluations": [p.evaluations for p in front.points],
        "monotone": monotone and increasing,
        "checks": front.checks,
        "max_check_relative_difference": max((abs(c["relative_difference"]) for c in front.checks), default=None),
        "anchors": front.anchors,
        "settings": front.settings,
        "n_evaluations": front.n_evaluations,
        "seconds": time.perf_counter() - t0,
        "cpu_seconds": time.process_time() - cpu0,
        "command": "python experiments/compute_reference_fronts.py " + " ".join(sys.argv[1:]),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    print(f"{','.join(objectives)}: {n} points, HV {front.hypervolume:.8g} (points {front.hypervolume_points:.8g}, "
          f"upper {front.hypervolume_upper:.8g}) at {front.reference_point}; monotone {doc['monotone']}; "
          f"{front.n_evaluations} evaluations, {doc['seconds']:.0f} s", flush=True)
    return doc


def write_figure(objectives: tuple[str, ...], path: Path) -> Path:
    """The stored front of ``objectives`` as a figure: its designs coloured by their frequency."""
    from wingbo.plots import plot_pareto, save_figure
    from wingbo.problems.fronts import reference_front

    front = reference_front(HoverSpec(objectives=objectives))
    if front is None:
        raise SystemExit(f"no stored front for {','.join(objectives)}: compute it first")
    labels = {"p_star_w_per_g": "P* [W/g]", "tip_radius_mm": "tip radius R [mm]", "wing_mass_g": "wing mass [g]",
              "f_hz": "frequency f [Hz]"}
    F = front.front.numpy()
    colour = np.array([d["f_hz"] for d in front.doc["designs"]])
    fig = plot_pareto(F, np.ones(len(F), dtype=bool), [labels.get(n, n) for n in front.objective_names],
                      colour=colour, reference_front=F)
    (out,) = save_figure(fig, path, formats=(path.suffix.lstrip(".") or "png",), dpi=150)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objectives", action="append", default=None,
                    help=f"a pair such as power,tip_radius (repeatable; default {' and '.join(PAIRS)})")
    ap.add_argument("--levels", type=int, default=41)
    ap.add_argument("--n-sobol", type=int, default=1024)
    ap.add_argument("--n-starts", type=int, default=1, help="scan starts per level (besides continuation)")
    ap.add_argument("--checks", type=int, default=4, help="levels re-solved from another scan")
    ap.add_argument("--check-starts", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="tiny settings for a smoke run (writes only with --out)")
    ap.add_argument("--out", type=Path, default=None, help="output file (one pair) or folder (default wingbo/data)")
    ap.add_argument("--figure", type=Path, default=None,
                    help="write the stored front of the one --objectives pair to this figure, and compute nothing")
    args = ap.parse_args(argv)
    if args.figure is not None:
        if not args.objectives or len(args.objectives) != 1:
            ap.error("--figure takes exactly one --objectives pair")
        print(f"wrote {write_figure(tuple(args.objectives[0].split(',')), args.figure)}")
        return 0
    torch.set_num_threads(args.threads)
    if args.quick:
        args.levels, args.n_sobol, args.checks, args.check_starts = 4, 128, 1, 1
    pairs = [tuple(p.split(",")) for p in (args.objectives or PAIRS)]
    for objectives in pairs:
        doc = compute(objectives, args)
        if args.out is None and args.quick:
            continue
        out = args.out if args.out is not None else DATA_DIR
        path = out / front_file(objectives) if out.is_dir() or out.suffix != ".json" else out
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {path}", flush=True)
    print(f"max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
