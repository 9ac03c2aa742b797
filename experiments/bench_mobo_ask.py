"""Time of one mobo ask with ``--told`` points told, on the hover problem (P*, tip radius).

    python experiments/bench_mobo_ask.py [--told 100] [--asks 3] [--threads 2] [--option key=value ...]

The told points are a scrambled Sobol design (``n_init = --told``) on the coarse model (4 span
stations, 8 time steps: the ask's cost depends on the number of told points, not on the
model's resolution); the first model-phase ask fits the GP cold, and the next ``--asks`` asks
(warm fits, qLogNEHVI) are timed, each in CPU seconds of this process and in wall seconds.
Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--told", type=int, default=100)
    ap.add_argument("--asks", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2, help="torch's intra-op threads")
    ap.add_argument("--method", default="mobo", choices=("mobo", "mobo-grad"))
    ap.add_argument("--option", action="append", default=[], help="an option as key=value (JSON value)")
    args = ap.parse_args()

    import torch

    from wingbo.optim.registry import make_optimizer
    from wingbo.problems.hover import HoverProblem

    torch.set_num_threads(args.threads)
    options = {k: json.loads(v) for k, v in (o.split("=", 1) for o in args.option)}
    problem = HoverProblem(objectives=("power", "tip_radius"), n_span=4, n_time=8)
    opt = make_optimizer(args.method, problem, seed=0, n_init=args.told, **options)
    u = opt.ask(args.told)
    opt.tell(u, problem.evaluate(u, with_gradients=opt.wants_gradients))
    u = opt.ask(1)  # the cold fit
    opt.tell(u, problem.evaluate(u, with_gradients=opt.wants_gradients))
    asks = []
    for _ in range(args.asks):
        c, w = time.process_time(), time.perf_counter()
        u = opt.ask(1)
        asks.append({"phase": opt.last_ask_info["phase"], "cpu_s": round(time.process_time() - c, 2),
                     "wall_s": round(time.perf_counter() - w, 2)})
        opt.tell(u, problem.evaluate(u, with_gradients=opt.wants_gradients))
    print(json.dumps({"method": args.method, "told": args.told, "threads": args.threads, "options": options,
                      "asks": asks}))


if __name__ == "__main__":
    main()
