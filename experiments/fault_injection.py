"""Fault injection: kill, interrupt and damage wingbo's jobs at random moments, then resume them.

    python experiments/fault_injection.py [--rounds 3] [--seed 0] [--out results/fault-injection]

Each round, against an uninterrupted reference run of the same command:

* ``optimize``: ``wingbo optimize`` (reference method, gradients and checkpoints) killed with
  SIGKILL after a random delay, again and again until a rerun completes;
* ``dataset``: ``wingbo dataset`` killed the same way;
* ``compare``: ``wingbo compare`` (worker processes) killed as a process group;
* ``concurrent``: two ``wingbo optimize`` started on one run directory at once (one must be
  refused with one line, the other must complete);
* ``repair``: a run killed part-way, a random one of its parts truncated, ``wingbo runs
  repair``, then resumed.

For every final run it checks the rows against the reference: lost rows (an ``eval_index``
or ``design_index`` of the reference that is missing), duplicated rows, and values that
differ. It prints and writes (``OUT/report.json``) runs tried, faults injected, faults
survived, rows lost, rows duplicated and rows that differ. The random moments make this a
script, not a test (the tests interrupt at points they control).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

FAST = ["--n-span", "4", "--n-time", "8"]
VOLATILE = ("run_id", "eval_seconds", "ask_seconds", "timestamp")


def wingbo(*args: str, **kw) -> list[str]:
    return [sys.executable, "-m", "wingbo.cli", *map(str, args)]


def run_quiet(cmd: list[str], timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def kill_after(cmd: list[str], delay: float, group: bool = False) -> int | None:
    """Start ``cmd``, SIGKILL it after ``delay`` s (its process group with ``group``); None if it
    finished first, else the signal."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=group)
    try:
        proc.wait(timeout=delay)
        return None
    except subprocess.TimeoutExpired:
        if group:
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            proc.kill()
        proc.wait()
        return signal.SIGKILL


def compare_runs(got: pd.DataFrame, want: pd.DataFrame, key: str) -> dict[str, int]:
    lost = len(set(want[key]) - set(got[key]))
    dup = int(len(got) - got[key].nunique())
    cols = [c for c in want.columns if c not in VOLATILE and c in got.columns]
    a = got.drop_duplicates(key).set_index(key).sort_index()[[c for c in cols if c != key]]
    b = want.set_index(key).sort_index()[[c for c in cols if c != key]]
    common = a.index.intersection(b.index)
    differ = 0
    for i in common:
        ra, rb = a.loc[i], b.loc[i]
        same = all((pd.isna(x) and pd.isna(y)) or x == y for x, y in zip(ra.tolist(), rb.tolist()))
        differ += not same
    return {"lost": lost, "duplicated": dup, "differ": differ}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("results/fault-injection"))
    args = ap.parse_args()
    rng = random.Random(args.seed)
    out = args.out
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    from wingbo.jobs.dataset import read_dataset
    from wingbo.records import read_run

    opt_args = ["optimize", "--method", "reference", "--budget", "40", "--no-progress", "--stop", "budget", *FAST]
    ds_args = ["dataset", "--n", "4096", "--chunk-size", "256", "--batch-size", "256", "--no-progress", *FAST]
    cfg = out / "compare.toml"
    cfg.write_text('name = "fi"\nbudget = 14\nbatch_size = 2\nseeds = [0, 1]\nreference = "none"\n'
                   'methods = ["sobol", "random"]\n[problem]\nmass_g = 10.0\nn_span = 4\nn_time = 8\n')
    cmp_args = ["compare", "--config", cfg, "--no-progress", "--workers", "2"]

    print("references (uninterrupted runs) ...", flush=True)
    for cmd in (wingbo(*opt_args, "--run-dir", out / "ref-opt"), wingbo(*ds_args, "--out", out / "ref-ds"),
                wingbo(*cmp_args, "--out", out / "ref-cmp")):
        p = run_quiet(cmd)
        if p.returncode != 0:
            raise SystemExit(f"reference run failed: {p.stderr[-2000:]}")
    ref_opt = read_run(out / "ref-opt")
    ref_ds = read_dataset(out / "ref-ds")
    ref_cmp = {d.name: read_run(d) for d in sorted((out / "ref-cmp" / "runs").iterdir())}

    tally = {"runs": 0, "faults": 0, "survived": 0, "lost": 0, "duplicated": 0, "differ": 0}
    log: list[dict] = []

    def record(kind: str, faults: int, checks: list[dict[str, int]], ok_extra: bool = True) -> None:
        bad = {k: sum(c[k] for c in checks) for k in ("lost", "duplicated", "differ")}
        ok = ok_extra and not any(bad.values())
        tally["runs"] += 1
        tally["faults"] += faults
        tally["survived"] += faults if ok else 0
        for k, v in bad.items():
            tally[k] += v
        log.append({"kind": kind, "faults": faults, "ok": ok, **bad})
        print(f"  {kind}: {faults} fault(s), {'ok' if ok else 'FAILED'} {bad}", flush=True)

    for r in range(args.rounds):
        print(f"round {r + 1}/{args.rounds}", flush=True)
        # optimize, killed repeatedly
        d, faults = out / f"opt-{r}", 0
        while kill_after(wingbo(*opt_args, "--run-dir", d), rng.uniform(1.5, 6.0)) is not None and faults < 20:
            faults += 1
        p = run_quiet(wingbo(*opt_args, "--run-dir", d))
        record("optimize", faults, [compare_runs(read_run(d), ref_opt, "eval_index")], p.returncode == 0)
        # dataset, killed repeatedly
        d, faults = out / f"ds-{r}", 0
        while kill_after(wingbo(*ds_args, "--out", d), rng.uniform(1.0, 4.0)) is not None and faults < 20:
            faults += 1
        p = run_quiet(wingbo(*ds_args, "--out", d))
        record("dataset", faults, [compare_runs(read_dataset(d), ref_ds, "design_index")], p.returncode == 0)
        # compare, the driver and its workers killed as a group
        d, faults = out / f"cmp-{r}", 0
        while kill_after(wingbo(*cmp_args, "--out", d), rng.uniform(4.0, 15.0), group=True) is not None \
                and faults < 20:
            faults += 1
        p = run_quiet(wingbo(*cmp_args, "--out", d))
        checks = [compare_runs(read_run(d / "runs" / name), ref, "eval_index") for name, ref in ref_cmp.items()]
        record("compare", faults, checks, p.returncode == 0)
        # two writers on one run directory
        d = out / f"conc-{r}"
        procs = [subprocess.Popen(wingbo(*opt_args, "--run-dir", d), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True) for _ in range(2)]
        results = [(pr.wait(timeout=900), pr.stderr.read()) for pr in procs]
        refused = [e for rc, e in results if rc == 2 and "in use by another process" in e]
        fine = [rc for rc, _ in results if rc == 0]
        p = run_quiet(wingbo(*opt_args, "--run-dir", d))  # whatever happened, a rerun completes it
        record("concurrent", 1, [compare_runs(read_run(d), ref_opt, "eval_index")],
               p.returncode == 0 and len(fine) >= 1 and len(fine) + len(refused) == 2)
        # damage a part of a killed run, repair, resume
        d = out / f"rep-{r}"
        kill_after(wingbo(*opt_args, "--run-dir", d), rng.uniform(3.0, 7.0))
        parts = sorted((d / "parts").glob("*.parquet")) if (d / "parts").is_dir() else []
        if parts:
            victim = rng.choice(parts)
            victim.write_bytes(victim.read_bytes()[: rng.randint(0, 200)])
        rep = run_quiet(wingbo("runs", "repair", d))
        p = run_quiet(wingbo(*opt_args, "--run-dir", d))
        record("repair", 1 if parts else 0, [compare_runs(read_run(d), ref_opt, "eval_index")],
               rep.returncode == 0 and p.returncode == 0)

    report = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "rounds": args.rounds, "seed": args.seed,
              **tally, "log": log}
    (out / "report.json").write_text(json.dumps(report, indent=2))
    print(f"runs tried {tally['runs']}, faults injected {tally['faults']}, survived {tally['survived']}, "
          f"rows lost {tally['lost']}, rows duplicated {tally['duplicated']}, rows that differ {tally['differ']}")
    return 0 if tally["lost"] == tally["duplicated"] == tally["differ"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
