"""Find the hover model's true constrained optimum and write ``wingbo/data/reference_optimum.json``.

    python experiments/find_reference_optimum.py            # ~5-10 min on 2 busy cores
    python experiments/find_reference_optimum.py --quick    # a smoke run (seconds), writes nothing
                                                            # unless --out is given

Method (``wingbo.optim.reference.find_reference_optimum``):

1. multi-start SLSQP with the evaluator's autograd gradients (a 4096-point Sobol scan
   picks 20 distinct starts, best feasible first);
2. an independent cross-check: scipy's differential evolution on the paper's penalised
   objective (gradient-free, vectorised over the batched evaluator, no polish);
3. the winner re-evaluated at ``Resolution.converged()`` and SLSQP re-run there from it.

The JSON holds the design in display units, P*, the slacks, the active bounds and
constraints, the DE result, the converged-resolution check, the settings and the date.
The regret of every benchmark is computed against ``p_star_ref`` (the fast default
resolution, the one every optimiser sees).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path

import torch

from wingbo._util.data import DATA_DIR
from wingbo.optim.reference import find_reference_optimum
from wingbo.physics import Resolution
from wingbo.problems.hover import HoverProblem
from wingbo.space import PAPER_OPTIMUM



def _design(problem: HoverProblem, u: list[float]) -> dict[str, float]:
    x = problem.space.from_unit(torch.as_tensor(u, dtype=torch.float64).reshape(1, -1))[0]
    return {c: float(v) for c, v in zip(problem.space.columns, x.tolist())}


def _active_bounds(problem: HoverProblem, u: list[float], tol: float = 1e-6) -> dict[str, str]:
    out = {}
    for c, v in zip(problem.space.columns, u):
        if v <= tol:
            out[c] = "lower"
        elif v >= 1.0 - tol:
            out[c] = "upper"
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="tiny settings for a smoke run")
    ap.add_argument("--out", type=Path, default=None, help="output JSON (default wingbo/data/reference_optimum.json; "
                    "--quick writes nothing unless given)")
    ap.add_argument("--n-sobol", type=int, default=4096)
    ap.add_argument("--n-starts", type=int, default=20)
    ap.add_argument("--de-popsize", type=int, default=40)
    ap.add_argument("--de-maxiter", type=int, default=1500)
    ap.add_argument("--no-fine", action="store_true", help="skip the converged-resolution check")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    if args.quick:
        args.n_sobol, args.n_starts, args.de_popsize, args.de_maxiter = 512, 2, 10, 30
    out = args.out if args.out is not None else (None if args.quick else DATA_DIR / "reference_optimum.json")

    problem = HoverProblem()
    fine_res = Resolution.converged()
    fine = None if args.no_fine else HoverProblem(resolution=fine_res if not args.quick else Resolution(n_span=12,
                                                                                                    n_time=40))
    t0 = time.perf_counter()
    res = find_reference_optimum(problem, n_sobol=args.n_sobol, n_starts=args.n_starts, de_popsize=args.de_popsize,
                                 de_maxiter=args.de_maxiter, fine_problem=fine,
                                 fine_maxiter=10 if args.quick else 60,
                                 progress=lambda s: print(s, flush=True))
    paper_u = problem.space.to_unit(torch.as_tensor(PAPER_OPTIMUM, dtype=torch.float64).reshape(1, -1))
    paper = problem.evaluate(paper_u)
    u = res.u
    feas_starts = [r for r in res.starts if r["feasible"]]
    spread = (max(r["objective"] for r in feas_starts) / res.objective - 1.0) if feas_starts else None
    n_agree = sum(1 for r in feas_starts if abs(r["objective"] / res.objective - 1.0) < 1e-6)
    doc = {
        "description": "True constrained optimum of the hover model (Table 1 box, m = 30 g, Re_max = 13000), "
                       "fast default resolution; regret of the benchmarks is computed against p_star_ref.",
        "p_star_ref": res.objective,
        "units": "W/g",
        "design": _design(problem, u),
        "design_unit_cube": u,
        "slacks": dict(zip(problem.constraint_names, res.slacks)),
        "active_constraints": [n for n, s in zip(problem.constraint_names, res.slacks) if abs(s) < 1e-6],
        "active_bounds": _active_bounds(problem, u),
        "paper_table2": {"design": dict(zip(problem.space.columns, PAPER_OPTIMUM)),
                         "p_star_paper": 0.03300, "p_star_this_model": float(paper.objective[0]),
                         "slacks_this_model": paper.slacks[0].tolist(),
                         "feasible_this_model": bool(paper.feasible[0]),
                         "reference_improvement": 1.0 - res.objective / float(paper.objective[0])},
        "multistart_slsqp": {"starts": len(res.starts), "feasible_ends": len(feas_starts),
                             "ends_within_1e-6_of_best": n_agree, "worst_feasible_end_relative": spread,
                             "evaluations": res.n_evaluations, "runs": res.starts},
        "differential_evolution": res.de,
        "converged_resolution": None if res.fine is None else {**res.fine, "resolution": vars(fine_res).copy()
                                                               if not args.quick else "quick"},
        "settings": res.settings,
        "seconds": time.perf_counter() - t0,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "torch_threads": args.threads,
    }
    print(json.dumps({k: doc[k] for k in ("p_star_ref", "design", "slacks", "active_constraints", "active_bounds")},
                     indent=2))
    if res.de:
        print(f"DE: P* = {res.de['objective']:.8g} (rel. {res.de['relative_difference']:+.2e}), "
              f"max |du| = {res.de['max_abs_du']:.2e}")
    if res.fine:
        print(f"converged resolution: P* at winner {res.fine['objective_at_winner']:.8g}, "
              f"re-polished {res.fine.get('polished_objective', float('nan')):.8g}")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
