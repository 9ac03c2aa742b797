"""Compute the reference optima of the benchmark suite and write ``wingbo/data/optimum_<name>.json``.

    python experiments/find_suite_optima.py            # every problem but hover
    python experiments/find_suite_optima.py --problems welded-beam,speed-reducer    # some of them
    python experiments/find_suite_optima.py --quick --problems welded-beam          # a smoke run, writes nothing

(``hover`` has its own script and file: ``experiments/find_reference_optimum.py`` ->
``wingbo/data/reference_optimum.json``.)

Method, for every problem (``wingbo.optim.reference.find_reference_optimum``):

1. multi-start SLSQP on the problem's autograd gradients: a Sobol scan (4096 points) picks
   ``--n-starts`` distinct starts (best feasible first, then least penalised), each chain
   ``slack >= 1e-9``;
2. independent cross-checks, gradient-free: scipy's differential evolution (vectorised, no
   polish) with its own constraint handling (``NonlinearConstraint(slacks, 0, inf)``:
   Lampinen's feasibility rules, no penalty weight), and on the exterior penalty
   (``Outcome.penalized``, or ``f + 1000 sum min(s, 0)^2``: weak where slacks are large
   numbers, e.g. the pressure vessel's volume, and reported as such);
3. the points BoTorch lists as the function's optimisers (``_optimizers``), where it lists
   any (Ackley: the origin), evaluated;
4. ``pressure-vessel`` only: its objective is piecewise constant in x1, x2 (BoTorch rounds them
   to multiples of 0.0625), so gradients cannot move them; the script also scans every
   rounding cell (k1, k2) of the box (``_pressure_vessel_cells``: in a cell the problem reduces to
   one smooth variable, scanned on a fine grid) and solves the best cell with SLSQP;
5. ``styblinski-tang-8d`` only: at a KKT point on the sphere ``||x|| = 5`` every coordinate solves
   one cubic (at most three distinct values); the script scans every two-value configuration
   (``_styblinski_tang_two_values``) and solves the best with SLSQP;
6. hover problems: the winner re-evaluated and re-polished at the converged resolution.

The reference is the best feasible point of all of these. The file records the value, the
design (unit cube and box), the slacks, the active constraints (|slack| <= 1e-6 of the
constraint's median |slack| over the scan) and bounds, every check's result, the command,
the date and the package versions.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from wingbo._util.data import DATA_DIR
from wingbo._util.provenance import package_versions
from wingbo.optim.reference import find_reference_optimum
from wingbo.problems.registry import make_problem, suite_problem
from wingbo.problems.suites import SUITE, BoTorchProblem
from wingbo.sampling import sobol

DEFAULT = [n for n in SUITE if n != "hover"]
#: regret is divided by |f*|; where f* = 0 the file states the scale instead
REGRET_SCALE = {"ackley-10d": 1.0}
#: BoTorch's own figures and why they differ from this project's
BOTORCH_NOTES = {
    "pressure-vessel": "BoTorch's _optimal_value 6059.946341 (Coello Coello 2002) is for x1, x2 restricted to "
                       "multiples of 0.0625 (and bounds x3, x4 in [10, 200]); BoTorch's function rounds x1, x2 in "
                       "the objective only, its constraints see them unrounded, so in BoTorch's own bounds the "
                       "optimum is lower: x1, x2 sit just below the next rounding step.",
    "welded-beam": "BoTorch's _optimal_value 1.728226 (Coello Coello 2002) is for the classic buckling load "
                   "P_c = 4.013 E sqrt(x3^2 x4^6 / 36) / L^2 (1 - x3 sqrt(E / 4G) / (2L)); BoTorch's P_c has "
                   "x3 x4^3 * 6 where the classic one has x3 x4^3 / 6 (36 times larger: the buckling constraint "
                   "is weaker), so its optimum in its own bounds is lower.",
    "tension-compression-string": "BoTorch's _optimal_value 0.012681 (Coello Coello 2002); the best known value "
                                  "of this problem is 0.0126652.",
    "speed-reducer": "BoTorch's _optimal_value 2996.3482 (Lemonge et al. 2010) agrees with this project's value "
                     "(x3, the number of teeth, is continuous in BoTorch and sits on its lower bound 17).",
    "ackley-10d": "Ackley's minimum, 0 at the origin, is feasible (sum x = 0 <= 0, ||x|| = 0 <= 5): the optimum "
                  "is known analytically; the numerical checks confirm it.",
    "levy-10d": "BoTorch's _optimal_value 0 (at x = 1) is Levy's unconstrained minimum; it is infeasible here "
                "(sum x = 10 > 0), so the constrained optimum is higher.",
    "michalewicz-5d": "BoTorch's _optimal_value -4.687658 is Michalewicz's unconstrained 5-D minimum; its minimiser "
                      "has mean x = 1.43 > pi/3 and is infeasible here, so the constrained optimum is higher.",
    "styblinski-tang-8d": "BoTorch's _optimal_value -39.166166 d (at x = -2.903534) is the unconstrained minimum; "
                          "there ||x|| = 8.21 > 5, infeasible here, so the constrained optimum is higher.",
}


def _active_bounds(problem, u: list[float], tol: float = 1e-6) -> dict[str, str]:
    out = {}
    for c, v in zip(problem.variable_names, u):
        if v <= tol:
            out[c] = "lower"
        elif v >= 1.0 - tol:
            out[c] = "upper"
    return out


def _pressure_vessel_cells(problem: BoTorchProblem) -> dict:
    """Global check of ``pressure-vessel``, over every rounding cell of the box.

    BoTorch's objective sees x1, x2 rounded to multiples k1, k2 of 0.0625, its constraints the
    unrounded values. In cell (k1, k2) the best x1, x2 are the largest that still round to k1,
    k2 (the constraints x1 >= 0.0193 x3, x2 >= 0.00954 x3 only get looser), the objective
    increases with x4, so x4 is the smallest the volume constraint allows (and >= its lower
    bound), and what is left is one smooth variable, x3, scanned on a fine grid. The best
    cell is then solved with SLSQP in (x3, x4) from 20 starts, with the slacks >= 1e-9, so the
    reported point is feasible under ``problem.evaluate``."""
    from scipy.optimize import minimize

    step = 0.0625
    lo, hi = problem.lower.numpy(), problem.upper.numpy()

    def largest_rounding_to(k: int, upper: float) -> float:
        # torch.round rounds half to even: (k + 0.5) step rounds to k when k is even
        x = (k + 0.5) * step
        x = x if k % 2 == 0 else np.nextafter(x, -np.inf)
        return min(x, upper)

    scan = []
    k_max = int(hi[0] / step)
    for k1 in range(1, k_max + 1):
        for k2 in range(1, int(hi[1] / step) + 1):
            x1, x2 = largest_rounding_to(k1, hi[0]), largest_rounding_to(k2, hi[1])
            r_max = min(x1 / 0.0193, x2 / 0.00954, hi[2])
            if r_max < lo[2]:
                continue
            R = np.linspace(lo[2], r_max, 20001)
            L = np.maximum(lo[3], (1296000.0 - 4.0 / 3.0 * np.pi * R ** 3) / (np.pi * R ** 2))
            x1r, x2r = k1 * step, k2 * step
            f = 0.6224 * x1r * R * L + 1.7781 * x2r * R ** 2 + 3.1661 * x1r ** 2 * L + 19.84 * x1r ** 2 * R
            f = np.where(L <= hi[3], f, np.inf)
            i = int(np.argmin(f))
            if np.isfinite(f[i]):
                scan.append((float(f[i]), k1, k2, x1, x2))
    scan.sort()
    f_scan, k1, k2, x1, x2 = scan[0]

    def evaluate(x: np.ndarray):
        u = ((torch.as_tensor(x) - problem.lower) / (problem.upper - problem.lower)).clamp(0, 1).reshape(1, -1)
        o = problem.evaluate(u)
        return float(o.objective[0]), o.slacks[0].numpy(), bool(o.feasible[0]), u[0]

    rng = np.random.default_rng(0)
    best = None
    for _ in range(20):
        z0 = lo[2:] + (hi[2:] - lo[2:]) * rng.random(2)

        def full(z):
            return np.array([x1, x2, *np.clip(z, lo[2:], hi[2:])])

        cons = {"type": "ineq", "fun": lambda z: evaluate(full(z))[1] - 1e-9}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = minimize(lambda z: evaluate(full(z))[0], z0, method="SLSQP", bounds=list(zip(lo[2:], hi[2:])),
                         constraints=[cons], options={"maxiter": 500, "ftol": 1e-14})
        val, s, feas, u = evaluate(full(r.x))
        if feas and (best is None or val < best[0]):
            best = (val, full(r.x), s, u)
    return {"cells_scanned": len(scan), "best_cells": [{"objective": f, "k1": a, "k2": b} for f, a, b, _, _ in scan[:5]],
            "scan_best": f_scan, "best": None if best is None else {
                "objective": best[0], "x": best[1].tolist(), "u": best[3].tolist(), "slacks": best[2].tolist()}}


def _styblinski_tang_two_values(problem: BoTorchProblem) -> dict:
    """Check of ``styblinski-tang-8d``: its optimum lies on the sphere ``||x||_2 = 5`` (the
    unconstrained minimiser is outside it), where a KKT point has ``g'(x_i) = 2 lambda x_i`` for
    the one-variable term ``g``: every coordinate solves one cubic, so it takes at most three
    values. For k = 1 .. d - 1 coordinates at ``a`` and the others at ``b`` on the sphere
    (``a = 5 cos t / sqrt(k)``, ``b = 5 sin t / sqrt(d - k)``), ``t`` is scanned on a fine grid
    with ``sum x <= 0``; the best configuration is evaluated through the problem."""
    d = problem.dim
    t = np.linspace(0.0, 2.0 * np.pi, 200001)

    def g(v):
        return 0.5 * (v ** 4 - 16.0 * v ** 2 + 5.0 * v)

    rows = []
    for k in range(1, d):
        a, b = 5.0 * np.cos(t) / np.sqrt(k), 5.0 * np.sin(t) / np.sqrt(d - k)
        f = np.where(k * a + (d - k) * b <= 0.0, k * g(a) + (d - k) * g(b), np.inf)
        i = int(np.argmin(f))
        rows.append({"k": k, "objective": float(f[i]), "a": float(a[i]), "b": float(b[i])})
    best = min(rows, key=lambda r: r["objective"])
    x = torch.tensor([best["a"]] * best["k"] + [best["b"]] * (d - best["k"]), dtype=torch.float64)
    # onto the sphere's feasible side (the grid point can sit a rounding error outside)
    x = x * (5.0 * (1.0 - 1e-12) / float(x.norm()))
    u = ((x - problem.lower) / (problem.upper - problem.lower)).reshape(1, -1)
    o = problem.evaluate(u)
    return {"configurations": rows, "best": {"objective": float(o.objective[0]), "u": u[0].tolist(),
                                             "feasible": bool(o.feasible[0])}}


def _de_constrained(problem, popsize: int, maxiter: int, seed: int) -> dict:
    """scipy's differential evolution with ``NonlinearConstraint(slacks, 0, inf)`` (vectorised)."""
    from scipy.optimize import NonlinearConstraint, differential_evolution

    cache: dict[bytes, tuple[float, np.ndarray]] = {}
    n_calls = [0]

    def values(X: np.ndarray):
        pts = np.atleast_2d(X.T)
        miss = [p for p in pts if p.tobytes() not in cache]
        if miss:
            u = torch.as_tensor(np.stack(miss), dtype=torch.float64).clamp(0, 1)
            o = problem.evaluate(u)
            n_calls[0] += len(miss)
            f = torch.where(o.failed, torch.full_like(o.objective, np.inf), o.objective).numpy()
            s = torch.where(o.failed.unsqueeze(-1), torch.full_like(o.slacks, -np.inf), o.slacks).numpy()
            for p, fi, si in zip(miss, f, s):
                cache[p.tobytes()] = (float(fi), si.copy())
        return pts

    def fun(X):
        return np.array([cache[p.tobytes()][0] for p in values(X)])

    def cons(X):
        out = np.array([cache[p.tobytes()][1] for p in values(X)]).T
        return out if np.ndim(X) > 1 else out[:, 0]

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = differential_evolution(fun, [(0.0, 1.0)] * problem.dim, constraints=NonlinearConstraint(cons, 0, np.inf),
                                   popsize=popsize, maxiter=maxiter, tol=1e-12, atol=0.0, seed=seed, polish=False,
                                   vectorized=True, updating="deferred", init="sobol", mutation=(0.5, 1.0),
                                   recombination=0.9)
    o = problem.evaluate(torch.as_tensor(r.x).reshape(1, -1))
    return {"u": r.x.tolist(), "objective": float(o.objective[0]), "feasible": bool(o.feasible[0]),
            "slacks": o.slacks[0].tolist(), "generations": int(r.nit), "evaluations": n_calls[0],
            "message": str(r.message), "seconds": time.perf_counter() - t0, "popsize": popsize, "maxiter": maxiter,
            "seed": seed}


def compute(name: str, quick: bool, n_starts: int, seed: int) -> dict:
    problem = make_problem(name)
    t0 = time.perf_counter()
    hover = suite_problem(name).hover_spec is not None
    fine = None
    if hover and not quick:
        from wingbo.physics import Resolution
        from wingbo.problems.hover import HoverProblem

        fine = HoverProblem(problem.spec, resolution=Resolution.converged())
    settings = dict(n_sobol=512 if quick else 4096, n_starts=2 if quick else n_starts, seed=seed,
                    de_popsize=10 if quick else 40, de_maxiter=30 if quick else 2000)
    res = find_reference_optimum(problem, **settings, fine_problem=fine, fine_maxiter=60,
                                 progress=lambda s: print(f"  {name}: {s}", flush=True))
    candidates = [("multistart_slsqp", np.asarray(res.u), res.objective)]
    doc: dict = {}
    if res.de and res.de["feasible"]:
        candidates.append(("differential_evolution_penalty", np.asarray(res.de["u"]), res.de["objective"]))
    de_c = _de_constrained(problem, popsize=5 if quick else (15 if hover else 40), maxiter=30 if quick else
                           (600 if hover else 3000), seed=seed)
    print(f"  {name}: differential evolution (constrained): f={de_c['objective']:.10g} feasible={de_c['feasible']} "
          f"({de_c['evaluations']} evaluations, {de_c['seconds']:.0f} s)", flush=True)
    doc["differential_evolution_constrained"] = de_c
    if de_c["feasible"]:
        candidates.append(("differential_evolution_constrained", np.asarray(de_c["u"]), de_c["objective"]))
    listed = []
    fn = getattr(problem, "function", None)
    for xo in getattr(fn, "_optimizers", None) or []:
        x = torch.as_tensor(xo, dtype=torch.float64)
        u = ((x - problem.lower) / (problem.upper - problem.lower)).clamp(0, 1).reshape(1, -1)
        o = problem.evaluate(u)
        listed.append({"x": list(map(float, xo)), "objective": float(o.objective[0]),
                       "feasible": bool(o.feasible[0])})
        if bool(o.feasible[0]):
            candidates.append(("botorch_optimizers", u[0].numpy(), float(o.objective[0])))
    if name == "pressure-vessel":
        cells = _pressure_vessel_cells(problem)
        doc["exact_check_rounding_cells"] = cells
        if cells["best"] is not None:
            candidates.append(("rounding_cells", np.asarray(cells["best"]["u"]), cells["best"]["objective"]))
    if name == "styblinski-tang-8d":
        two = _styblinski_tang_two_values(problem)
        doc["exact_check_two_value_configurations"] = two
        if two["best"]["feasible"]:
            candidates.append(("two_value_configurations", np.asarray(two["best"]["u"]), two["best"]["objective"]))
    how, u_best, _ = min(candidates, key=lambda c: c[2])
    o = problem.evaluate(torch.as_tensor(u_best).reshape(1, -1))
    assert bool(o.feasible[0]), f"{name}: the chosen reference point is not feasible"
    value = float(o.objective[0])
    slacks = o.slacks[0].tolist()
    scan = problem.evaluate(sobol(1024, problem.dim, seed=seed))
    ok = ~scan.failed
    scale = scan.slacks[ok].abs().median(0).values.clamp(min=1e-300) if bool(ok.any()) else torch.ones(len(slacks))
    active = [c for c, s, sc in zip(problem.constraint_names, slacks, scale.tolist()) if abs(s) <= 1e-6 * sc]
    box = dict(zip(problem.variable_names, problem.design_columns(torch.as_tensor(u_best).reshape(1, -1)).values()))
    x = {k: float(v[0]) for k, v in box.items()}
    others = {c[0]: {"objective": c[2], "relative_difference": c[2] / value - 1.0 if value else c[2] - value}
              for c in candidates}
    doc.update({
        "name": name, "description": suite_problem(name).description, "source": suite_problem(name).source,
        "value": value, "regret_scale": REGRET_SCALE.get(name, abs(value)),
        "u": [float(v) for v in u_best], "x": x, "slacks": dict(zip(problem.constraint_names, slacks)),
        "active_constraints": active, "active_bounds": _active_bounds(problem, list(map(float, u_best))),
        "found_by": how, "candidates": others,
        "botorch_optimal_value": getattr(fn, "_optimal_value", None) if fn is not None else None,
        "botorch_note": BOTORCH_NOTES.get(name),
        "botorch_listed_optimizers": listed,
        "multistart_slsqp": {"objective": res.objective, "starts": len(res.starts),
                             "feasible_ends": sum(r["feasible"] for r in res.starts),
                             "ends_within_1e-6_of_best": sum(1 for r in res.starts if r["feasible"] and
                                                             abs(r["objective"] - res.objective)
                                                             <= 1e-6 * max(abs(res.objective), 1e-12)),
                             "evaluations": res.n_evaluations,
                             "runs": [{k: r[k] for k in ("objective", "feasible", "evaluations", "message")}
                                      for r in res.starts]},
        "differential_evolution_penalty": res.de, "converged_resolution": res.fine, "settings": res.settings,
        "command": f"python experiments/find_suite_optima.py --problems {name}"
                   + (f" --n-starts {n_starts}" if n_starts != 50 else ""),
        "seconds": time.perf_counter() - t0,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "versions": package_versions(),
    })
    return doc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problems", default=",".join(DEFAULT), help="comma-separated suite names (default: all "
                    "but hover)")
    ap.add_argument("--n-starts", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="tiny settings; writes nothing unless --out is given")
    ap.add_argument("--out", type=Path, default=None, help="folder for the files (default wingbo/data)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    names = [n.strip() for n in args.problems.split(",") if n.strip()]
    if "hover" in names:
        ap.error("hover's reference optimum comes from experiments/find_reference_optimum.py")
    out = args.out if args.out is not None else (None if args.quick else DATA_DIR)
    for name in names:
        print(f"{name}: computing", flush=True)
        doc = compute(name, args.quick, args.n_starts, args.seed)
        print(f"{name}: f* = {doc['value']:.10g} ({doc['found_by']}), active constraints {doc['active_constraints']}, "
              f"active bounds {doc['active_bounds']}, {doc['seconds']:.0f} s", flush=True)
        if out is not None:
            path = Path(out) / suite_problem(name).reference
            path.write_text(json.dumps(doc, indent=2, allow_nan=False, default=float) + "\n")
            print(f"wrote {path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
