"""Fraction of a problem's exact front hypervolume that one mobo/mobo-grad run reaches.

    python experiments/mobo_front_fraction.py METHOD PROBLEM SEED BUDGET [key=value ...]

Runs ``METHOD`` (``mobo`` or ``mobo-grad``, options as ``key=value`` with JSON values) on the
registry problem ``PROBLEM`` (one with ``max_hypervolume``, e.g. ``hover-mo``) for ``BUDGET``
evaluations, one point per ask on one torch thread, and prints one JSON line: the hypervolume of
the feasible points at the problem's ``hypervolume_reference`` over ``max_hypervolume``, the
feasible count, and the process's CPU seconds (all, and in the asks) and wall seconds.
"""

from __future__ import annotations

import json
import sys
import time


def main() -> None:
    if len(sys.argv) < 5:
        sys.exit(__doc__.strip().splitlines()[2].strip())
    import torch

    from wingbo.optim.pareto import hypervolume
    from wingbo.optim.registry import make_optimizer
    from wingbo.problems.registry import make_problem

    method, name, seed, budget = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    options = {k: json.loads(v) for k, v in (o.split("=", 1) for o in sys.argv[5:])}
    torch.set_num_threads(1)
    problem = make_problem(name)
    opt = make_optimizer(method, problem, seed=seed, **options)
    cpu0, wall0, ask_cpu = time.process_time(), time.perf_counter(), 0.0
    while opt.n_told < budget:
        c = time.process_time()
        u = opt.ask(1)
        ask_cpu += time.process_time() - c
        opt.tell(u, problem.evaluate(u, with_gradients=opt.wants_gradients))
    d = opt.data
    hv = hypervolume(d.objectives, problem.hypervolume_reference, d.feasible)
    print(json.dumps({"method": method, "problem": name, "seed": seed, "budget": budget, "options": options,
                      "hv_fraction": round(hv / problem.max_hypervolume, 4), "feasible": int(d.feasible.sum()),
                      "cpu_s": round(time.process_time() - cpu0, 1), "ask_cpu_s": round(ask_cpu, 1),
                      "wall_s": round(time.perf_counter() - wall0, 1)}))


if __name__ == "__main__":
    main()
