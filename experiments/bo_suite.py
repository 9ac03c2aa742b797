"""BO ablations on the problem suite: variants of ``bo`` / ``bo-grad`` x problems x seeds.

    .venv/bin/python experiments/bo_suite.py \
        --config my_ablation.toml --workers 2
    .venv/bin/python experiments/bo_suite.py --config ... --report-only

Config (TOML)::

    name = "bo-ablation"          # results under results/<name>/ unless --out
    problems = ["hover", "welded-beam"]
    seeds = [0, 1]
    budget = 100
    checkpoints = [25, 50, 100, 200]
    [[variants]]
    name = "bo"                   # a label
    method = "bo"                 # a registered optimiser (bo, bo-grad, ...)
    options = { n_init = 10 }     # its options
    problems = ["hover"]          # optional: only these problems

Every run goes through ``wingbo.runner.run`` on ``make_problem(problem)`` (one torch thread
per worker process), into ``OUT/runs/<problem>/<variant>-seed<k>``; a finished run is skipped,
an unfinished one resumed. ``OUT/summary.md`` holds the median (and worst) normalised regret
(best feasible objective - f*) / scale at the checkpoints, the evaluations to 0.1 % on each
seed and the median ask time of the BO proposals around 100 and 200 samples.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from wingbo.jobs.compare.config import options_from_doc  # an option "null" is None (TOML has no null)


def _task(args: tuple[str, str, str, dict, int, int, str]) -> dict[str, Any]:
    problem_name, label, method, options, seed, budget, run_dir = args
    import torch

    torch.set_num_threads(1)
    from wingbo.optim.registry import make_optimizer
    from wingbo.problems.registry import make_problem
    from wingbo.records import read_run
    from wingbo.runner import RunOptions, run

    out = Path(run_dir)
    res_file = out.parent / (out.name + ".json")
    if res_file.is_file():
        doc = json.loads(res_file.read_text())
        if doc.get("budget", 0) >= budget:
            return doc
    problem = make_problem(problem_name)
    opt = make_optimizer(method, problem, seed=seed, **options)
    t0 = time.perf_counter()
    try:
        run(problem, opt, budget, out, progress=False, fsync=False,
            options=RunOptions(method=method, config={"options": options, "problem": problem_name}))
    except Exception as exc:  # report, go on with the other runs
        return {"problem": problem_name, "variant": label, "seed": seed, "error": f"{type(exc).__name__}: {exc}"}
    df = read_run(out).sort_values("eval_index")
    obj = df["objective"].to_numpy(dtype=float)
    feas = df["feasible"].to_numpy(dtype=bool) & np.isfinite(obj)
    best = np.minimum.accumulate(np.where(feas, obj, np.inf))
    phases = [json.loads(s).get("phase", "") if isinstance(s, str) and s else "" for s in df["ask_info"]]
    doc = {"problem": problem_name, "variant": label, "method": method, "options": options, "seed": seed,
           "budget": budget, "best": [None if not math.isfinite(b) else float(b) for b in best],
           "ask_seconds": df["ask_seconds"].astype(float).tolist(), "phases": phases,
           "feasible_fraction": float(feas.mean()), "wall_seconds": time.perf_counter() - t0}
    res_file.write_text(json.dumps(doc))
    return doc


def _regret(name: str, best: list[float | None]) -> np.ndarray:
    from wingbo.problems.registry import reference_optimum

    ref = reference_optimum(name)
    b = np.array([np.inf if v is None else v for v in best], dtype=float)
    return (b - ref.value) / ref.scale


def _fmt(r: float) -> str:
    if not math.isfinite(r):
        return "inf"
    r = max(r, 0.0) * 100
    return f"{r:.2g} %" if r < 10 else f"{r:.0f} %"


def report(docs: list[dict[str, Any]], checkpoints: list[int], out: Path) -> str:
    lines: list[str] = []
    problems = list(dict.fromkeys(d["problem"] for d in docs))
    for p in problems:
        lines += [f"### {p}", "", "| variant | seeds | median regret at " + " / ".join(map(str, checkpoints))
                  + " | worst seed at the same | evals to 1 % / 0.1 % (each seed) | feasible | ask s (median, "
                  "BO asks 90-110 / 190-200) |", "|---|---|---|---|---|---|---|"]
        variants = list(dict.fromkeys(d["variant"] for d in docs if d["problem"] == p))
        for v in variants:
            ds = sorted((d for d in docs if d["problem"] == p and d["variant"] == v and "best" in d),
                        key=lambda d: d["seed"])
            if not ds:
                continue
            regs = [_regret(p, d["best"]) for d in ds]
            med, worst = [], []
            for c in checkpoints:
                vals = [r[c - 1] for r in regs if len(r) >= c]
                med.append(_fmt(float(np.median(vals))) if len(vals) == len(regs) else "-")
                worst.append(_fmt(float(np.max(vals))) if len(vals) == len(regs) else "-")
            hits = []
            for r in regs:
                h = [int(np.argmax(r <= t)) + 1 if (r <= t).any() else None for t in (1e-2, 1e-3)]
                hits.append("/".join("-" if x is None else str(x) for x in h))
            times = []
            for lo, hi in ((90, 110), (190, 200)):
                ts = [t for d in ds for i, (t, ph) in enumerate(zip(d["ask_seconds"], d["phases"]))
                      if lo <= i < hi and ph in ("tr", "bo", "feasibility")]
                times.append(f"{np.median(ts):.2f}" if ts else "-")
            feas = np.median([d["feasible_fraction"] for d in ds])
            lines.append(f"| {v} | {','.join(str(d['seed']) for d in ds)} | {' / '.join(med)} | {' / '.join(worst)} "
                         f"| {' '.join(hits)} | {feas:.0%} | {' / '.join(times)} |")
        lines.append("")
    text = "\n".join(lines)
    (out / "summary.md").write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--out")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--only", help="comma-separated variant labels to run")
    a = ap.parse_args(argv)
    cfg = tomllib.loads(Path(a.config).read_text())
    out = Path(a.out or f"results/{cfg['name']}")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    budget = int(cfg["budget"])
    checkpoints = [c for c in cfg.get("checkpoints", [25, 50, 100, 200]) if c <= budget]
    only = set(a.only.split(",")) if a.only else None
    tasks = []
    for v in cfg["variants"]:
        if only and v["name"] not in only:
            continue
        for p in v.get("problems", cfg["problems"]):
            if p not in cfg["problems"] and "problems" not in v:
                continue
            for s in v.get("seeds", cfg["seeds"]):
                rd = out / "runs" / p / f"{v['name']}-seed{s}"
                rd.parent.mkdir(parents=True, exist_ok=True)
                tasks.append((p, v["name"], v.get("method", "bo"), options_from_doc(v.get("options", {})), int(s),
                              int(v.get("budget", budget)), str(rd)))
    docs: list[dict[str, Any]] = []
    if a.report_only:
        for t in tasks:
            f = Path(t[-1]).parent / (Path(t[-1]).name + ".json")
            if f.is_file():
                docs.append(json.loads(f.read_text()))
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(a.workers, maxtasksperchild=1) as pool:
            for d in pool.imap_unordered(_task, tasks):
                docs.append(d)
                if "error" in d:
                    print(f"FAILED {d['problem']} {d['variant']} seed {d['seed']}: {d['error']}", flush=True)
                else:
                    r = _regret(d["problem"], d["best"])
                    print(f"{d['problem']:28s} {d['variant']:24s} seed {d['seed']}: regret "
                          + " ".join(f"@{c}={_fmt(r[c - 1])}" for c in checkpoints if c <= len(r))
                          + f"  ({d['wall_seconds']:.0f} s)", flush=True)
    print(report([d for d in docs if "best" in d], checkpoints, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
