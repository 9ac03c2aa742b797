"""Compute the Pareto fronts of the multi-objective suite and store them as package data.

    python experiments/find_mo_fronts.py                       # every MO suite problem
    python experiments/find_mo_fronts.py --problems osy,disc-brake --pop 200 --generations 400

For each problem (``wingbo.problems.mo_suites``): pymoo's NSGA-II on the unit cube (constraints
``G = -slack``, pymoo's "<= 0 feasible"), ``--pop`` x ``--generations`` evaluations, seed
``--seed``; then, for two objectives, an epsilon-constraint refinement: for ``--levels`` values
``eps`` of the second objective spread over the NSGA-II front, SLSQP (autograd gradients, the
unit cube as bounds) minimises the first objective subject to ``f2 <= eps`` and every slack >= 1e-6
(1e-4 where that ends infeasible: SLSQP stops within ~1e-6 of an active constraint),
started from the NSGA-II front point nearest below ``eps``. The union's feasible non-dominated
points are the front; its hypervolume w.r.t. BoTorch's reference point
(``wingbo.optim.pareto.hypervolume``, exact) is stored in ``wingbo/data/front_<name>.json``
(``reference_point``, ``hypervolume``, ``botorch_max_hv``, ``nsga2_hypervolume``, ``settings``,
``command``), with at most ``--store`` of its points (``front``, ``designs_u``: spread evenly along
the first objective, both ends kept; ``front_points`` counts them all) and their own hypervolume
``stored_hypervolume`` (a little below ``hypervolume``). A discrete front's hypervolume is a lower
bound of the true maximum.

Where BoTorch states ``_max_hv`` (``constrained-branin-currin``, ``vehicle-safety``) the file records
both values and the problem's ``max_hypervolume`` is the larger (``wingbo.problems.mo_suites``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wingbo.optim.pareto import hypervolume, pareto_mask  # noqa: E402
from wingbo.problems.mo_suites import MO_SUITE, build_mo_problem, front_path  # noqa: E402


def nsga2(problem, pop: int, generations: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every evaluated point of an NSGA-II run: (``n x d`` u, ``n x k`` objectives, ``n`` feasible)."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.evaluator import Evaluator
    from pymoo.core.problem import Problem as PymooProblem
    from pymoo.core.termination import NoTermination
    from pymoo.problems.static import StaticProblem

    m = problem.n_constraints
    algo = NSGA2(pop_size=pop)
    pp = PymooProblem(n_var=problem.dim, n_obj=problem.n_objectives, n_ieq_constr=m, xl=0.0, xu=1.0)
    algo.setup(pp, termination=NoTermination(), seed=seed, verbose=False)
    us, ys, feas = [], [], []
    for _ in range(generations):
        pop_ = algo.ask()
        u = torch.as_tensor(pop_.get("X"), dtype=torch.float64)
        out = problem.evaluate(u)
        F = out.objective_values.numpy()
        G = -out.slacks.numpy() if m else None
        F = np.where(np.isfinite(F), F, 1e30)
        if G is not None:
            G = np.where(np.isfinite(G), G, 1e30)
        Evaluator().eval(StaticProblem(pp, F=F, **({"G": G} if G is not None else {})), pop_)
        algo.tell(infills=pop_)
        us.append(u.numpy())
        ys.append(out.objective_values.numpy())
        feas.append(out.feasible.numpy())
    return np.concatenate(us), np.concatenate(ys), np.concatenate(feas)


def eps_refine(problem, u_front: np.ndarray, y_front: np.ndarray, levels: int) -> tuple[np.ndarray, np.ndarray]:
    """Epsilon-constraint SLSQP: min f1 s.t. f2 <= eps, slacks >= 0, for ``levels`` eps values."""
    from scipy.optimize import minimize

    lo, hi = float(y_front[:, 1].min()), min(float(y_front[:, 1].max()), problem.hypervolume_reference[1])
    order = np.argsort(y_front[:, 1])
    us, ys = [], []

    def ev(u):
        return problem.evaluate(torch.as_tensor(u, dtype=torch.float64).reshape(1, -1), with_gradients=True)

    for eps in np.linspace(lo, hi, levels):
        below = order[y_front[order, 1] <= eps]
        start = u_front[below[-1]] if below.size else u_front[order[0]]
        cache: dict[bytes, object] = {}

        def get(u):
            key = np.asarray(u, dtype=float).tobytes()
            if key not in cache:
                cache.clear()
                cache[key] = ev(u)
            return cache[key]

        def f(u):
            o = get(u)
            return float(o.objectives[0, 0])

        def fg(u):
            return get(u).objectives_grad[0, 0].numpy()

        def c(u, margin):
            o = get(u)
            return np.concatenate([[eps - float(o.objectives[0, 1])], o.slacks[0].numpy() - margin])

        def cg(u, margin):
            o = get(u)
            return np.vstack([-o.objectives_grad[0, 1].numpy()[None], o.slack_grad[0].numpy()])

        for margin in (1e-6, 1e-4):  # SLSQP ends within ~1e-6 of an active constraint: aim inside it
            try:
                r = minimize(f, start, jac=fg, method="SLSQP", bounds=[(0.0, 1.0)] * problem.dim,
                             constraints=[{"type": "ineq", "fun": c, "jac": cg, "args": (margin,)}],
                             options={"maxiter": 200, "ftol": 1e-12})
            except (ValueError, FloatingPointError):
                break
            u = np.clip(r.x, 0.0, 1.0)
            out = problem.evaluate(torch.as_tensor(u, dtype=torch.float64).reshape(1, -1))
            if bool(out.feasible[0]):
                us.append(u)
                ys.append(out.objective_values[0].numpy())
                break
    return (np.array(us).reshape(-1, problem.dim), np.array(ys).reshape(-1, problem.n_objectives))


def spread(n: int, k: int) -> np.ndarray:
    """``min(n, k)`` indices into ``0 .. n-1``, evenly spaced, both ends kept."""
    return np.unique(np.round(np.linspace(0, n - 1, min(n, k))).astype(int)) if n else np.zeros(0, dtype=int)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", default=",".join(MO_SUITE))
    ap.add_argument("--pop", type=int, default=200)
    ap.add_argument("--generations", type=int, default=400)
    ap.add_argument("--levels", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--store", type=int, default=400, help="front points stored in the file (at most)")
    ap.add_argument("--out", default=str(front_path("x").parent))
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    for name in args.problems.split(","):
        t0 = time.process_time()
        problem = build_mo_problem(name)
        ref = problem.hypervolume_reference
        u, y, feas = nsga2(problem, args.pop, args.generations, args.seed)
        hv_nsga = hypervolume(torch.as_tensor(y), ref, torch.as_tensor(feas))
        mask = pareto_mask(torch.as_tensor(y), torch.as_tensor(feas)).numpy()
        u_f, y_f = u[mask], y[mask]
        if problem.n_objectives == 2 and args.levels:
            u_e, y_e = eps_refine(problem, u_f, y_f, args.levels)
            u_all, y_all = np.concatenate([u_f, u_e]), np.concatenate([y_f, y_e])
        else:
            u_all, y_all = u_f, y_f
        Y = torch.as_tensor(y_all)
        mask = pareto_mask(Y).numpy()
        inside = (y_all < np.asarray(ref)).all(-1)
        keep = mask & inside
        order = np.argsort(y_all[keep, 0])
        order = order[spread(len(order), args.store)]
        hv = hypervolume(Y, ref)
        botorch_hv = getattr(problem.function, "_max_hv", None)
        doc = {"problem": name, "botorch_class": type(problem.function).__name__,
               "objectives": list(problem.objective_names), "reference_point": list(ref), "hypervolume": hv,
               "nsga2_hypervolume": hv_nsga, "botorch_max_hv": botorch_hv,
               "front_points": int(keep.sum()),
               "stored_hypervolume": hypervolume(torch.as_tensor(y_all[keep][order]), ref),
               "front": y_all[keep][order].tolist(), "designs_u": u_all[keep][order].tolist(),
               "settings": {"pop": args.pop, "generations": args.generations, "levels": args.levels,
                            "seed": args.seed, "store": args.store},
               "command": f"python experiments/find_mo_fronts.py --problems {name} --pop {args.pop} "
                          f"--generations {args.generations} --levels {args.levels} --seed {args.seed} "
                          f"--store {args.store}",
               "cpu_seconds": round(time.process_time() - t0, 1)}
        path = Path(args.out) / front_path(name).name
        path.write_text(json.dumps(doc) + "\n")
        print(f"{name}: hypervolume {hv:.10g} (NSGA-II alone {hv_nsga:.10g}; BoTorch's _max_hv {botorch_hv}); "
              f"{int(keep.sum())} front points; {doc['cpu_seconds']} CPU s -> {path}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
