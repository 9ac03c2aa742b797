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
  repair``, then resumed;
* ``foreign-part``: a run killed part-way, a part of another run (another seed) copied into its
  ``parts/`` (under the name of one of its own parts, or a new one): the resume must be refused
  with one line, ``wingbo runs repair`` must quarantine it, and the next resume must complete;
* ``stray-copy``: a copy of one of the run's own parts (``... (copy).parquet``) left in
  ``parts/``: the resume completes and the copy ends in the quarantine, not deleted;
* ``foreign-checkpoint``: another run's ``checkpoint.pt`` (same method) copied over the run's:
  refused with one line, repaired, resumed;
* ``concurrent-dataset``: two ``wingbo dataset`` with different seeds started at once into one
  folder: one completes, the other is refused with one line, and the folder holds exactly the
  winner's rows;
* ``file-size``: ``wingbo optimize`` and ``wingbo dataset`` under a random file-size limit
  (``RLIMIT_FSIZE``, SIGXFSZ ignored): exit 0 or one line and exit 2, then the rerun completes.

For every final run it checks the rows against the reference: lost rows (an ``eval_index``
or ``design_index`` of the reference that is missing), duplicated rows, values that differ
(a row replaced), rows of another run (mixed), and counts the tracebacks in every captured
stderr. It prints and writes (``OUT/report.json``) runs tried, faults injected, faults
survived, rows lost, duplicated, that differ and mixed, and tracebacks. ``--only KIND,...``
runs only some kinds. The random moments make this a
script, not a test (the tests interrupt at points they control).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import resource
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


TRACEBACKS = {"n": 0}


def run_quiet(cmd: list[str], timeout: float = 900, limit: int | None = None) -> subprocess.CompletedProcess:
    """Run ``cmd`` capturing its output (under a file-size limit of ``limit`` bytes, SIGXFSZ
    ignored so that a write past it fails with EFBIG); counts the tracebacks in its stderr."""
    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))

    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, preexec_fn=None if limit is None else pre)
    TRACEBACKS["n"] += p.stderr.count("Traceback")
    return p


def one_line_exit_2(p: subprocess.CompletedProcess, *words: str) -> bool:
    lines = [ln for ln in p.stderr.splitlines() if "error:" in ln]
    return p.returncode == 2 and len(lines) == 1 and all(w in lines[0] for w in words)


def mixed_rows(run_dir: Path) -> int:
    """Rows of a run whose run id is not the run's own."""
    from wingbo.records import read_metadata, read_run

    df = read_run(run_dir)
    return int((df["run_id"] != read_metadata(run_dir)["run_id"]).sum()) if len(df) else 0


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
    ap.add_argument("--only", default=None, metavar="KIND,...",
                    help="run only these kinds (optimize, dataset, compare, concurrent, repair, foreign-part, "
                         "stray-copy, foreign-checkpoint, concurrent-dataset, file-size)")
    args = ap.parse_args()
    only = set(args.only.split(",")) if args.only else None
    want = lambda kind: only is None or kind in only  # noqa: E731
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
    refs = [wingbo(*opt_args, "--run-dir", out / "ref-opt"), wingbo(*ds_args, "--out", out / "ref-ds")]
    if want("compare"):
        refs.append(wingbo(*cmp_args, "--out", out / "ref-cmp"))
    if want("foreign-part") or want("foreign-checkpoint"):
        refs.append(wingbo(*opt_args, "--seed", "1", "--run-dir", out / "ref-opt-s1"))
    if want("concurrent-dataset"):
        refs.append(wingbo(*ds_args, "--seed", "1", "--out", out / "ref-ds-s1"))
    for cmd in refs:
        p = run_quiet(cmd)
        if p.returncode != 0:
            raise SystemExit(f"reference run failed: {p.stderr[-2000:]}")
    ref_opt = read_run(out / "ref-opt")
    ref_ds = read_dataset(out / "ref-ds")
    ref_cmp = {d.name: read_run(d) for d in sorted((out / "ref-cmp" / "runs").iterdir())} if want("compare") else {}
    sizes_opt = sorted(p.stat().st_size for p in (out / "ref-opt").rglob("*") if p.is_file() and p.stat().st_size)
    sizes_ds = sorted(p.stat().st_size for p in (out / "ref-ds").rglob("*") if p.is_file() and p.stat().st_size)

    tally = {"runs": 0, "faults": 0, "survived": 0, "lost": 0, "duplicated": 0, "differ": 0, "mixed": 0}
    log: list[dict] = []

    def record(kind: str, faults: int, checks: list[dict[str, int]], ok_extra: bool = True, note: str = "") -> None:
        bad = {k: sum(c.get(k, 0) for c in checks) for k in ("lost", "duplicated", "differ", "mixed")}
        ok = ok_extra and not any(bad.values())
        tally["runs"] += 1
        tally["faults"] += faults
        tally["survived"] += faults if ok else 0
        for k, v in bad.items():
            tally[k] += v
        log.append({"kind": kind, "faults": faults, "ok": ok, **bad, "note": note})
        print(f"  {kind}: {faults} fault(s), {'ok' if ok else 'FAILED'} {bad}{' ' + note if note else ''}", flush=True)

    def concurrent(r: int) -> None:
        """Two writers on one run directory."""
        d = out / f"conc-{r}"
        procs = [subprocess.Popen(wingbo(*opt_args, "--run-dir", d), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True) for _ in range(2)]
        results = [(pr.wait(timeout=900), pr.stderr.read()) for pr in procs]
        TRACEBACKS["n"] += sum(e.count("Traceback") for _, e in results)
        refused = [e for rc, e in results if rc == 2 and "in use by another process" in e]
        fine = [rc for rc, _ in results if rc == 0]
        p = run_quiet(wingbo(*opt_args, "--run-dir", d))  # whatever happened, a rerun completes it
        record("concurrent", 1, [compare_runs(read_run(d), ref_opt, "eval_index")],
               p.returncode == 0 and len(fine) >= 1 and len(fine) + len(refused) == 2)

    def repair(r: int) -> None:
        """Damage a part of a killed run, repair, resume."""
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

    def interrupted(name: str) -> Path:
        """A run stopped part-way (killed until it has a few parts)."""
        d = out / name
        for attempt in range(100):  # later attempts wait longer (a busy machine starts slowly)
            kill_after(wingbo(*opt_args, "--run-dir", d), rng.uniform(3.0, 8.0) + 3.0 * attempt)
            parts = list((d / "parts").glob("*.parquet")) if (d / "parts").is_dir() else []
            if len(parts) >= 2 or (d / "run.json").is_file() and json.loads((d / "run.json").read_text()).get(
                    "status") == "completed":
                return d
        return d

    def refused_repaired_resumed(kind: str, d: Path, words: tuple[str, ...], faults: int = 1) -> None:
        first = run_quiet(wingbo(*opt_args, "--run-dir", d))
        rep = run_quiet(wingbo("runs", "repair", d))
        p = run_quiet(wingbo(*opt_args, "--run-dir", d))
        check = {**compare_runs(read_run(d), ref_opt, "eval_index"), "mixed": mixed_rows(d)}
        kept = (d / "quarantine").is_dir() and any(q.is_file() for q in (d / "quarantine").rglob("*"))
        record(kind, faults, [check], one_line_exit_2(first, *words) and rep.returncode == 0 and p.returncode == 0
               and kept)

    def foreign_part(r: int) -> None:
        d = interrupted(f"foreign-part-{r}")
        other = sorted((out / "ref-opt-s1" / "parts").glob("*.parquet"))[0]
        own = sorted((d / "parts").glob("*.parquet"))
        name = rng.choice(own).name if own and rng.random() < 0.5 else other.name
        (d / "parts").mkdir(parents=True, exist_ok=True)
        shutil.copy(other, d / "parts" / name)
        refused_repaired_resumed("foreign-part", d, ("rows of another run", "wingbo runs repair"))

    def stray_copy(r: int) -> None:
        d = interrupted(f"stray-{r}")
        src = rng.choice(sorted((d / "parts").glob("*.parquet")))
        copy = src.with_name(src.stem + " (copy).parquet")
        shutil.copy(src, copy)
        p = run_quiet(wingbo(*opt_args, "--run-dir", d))
        kept = any(q.name == copy.name for q in (d / "quarantine").rglob("*")) if (d / "quarantine").is_dir() else False
        check = {**compare_runs(read_run(d), ref_opt, "eval_index"), "mixed": mixed_rows(d)}
        record("stray-copy", 1, [check], p.returncode == 0 and kept and not copy.exists())

    def foreign_checkpoint(r: int) -> None:
        d = interrupted(f"foreign-ckpt-{r}")
        shutil.copy(out / "ref-opt-s1" / "checkpoint.pt", d / "checkpoint.pt")
        refused_repaired_resumed("foreign-checkpoint", d, ("the optimiser checkpoint belongs to another run",))

    def concurrent_dataset(r: int) -> None:
        d = out / f"conc-ds-{r}"
        procs = [subprocess.Popen(wingbo(*ds_args, "--seed", str(s), "--out", d), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True) for s in (0, 1)]
        results = [(pr.wait(timeout=900), pr.stderr.read()) for pr in procs]
        TRACEBACKS["n"] += sum(e.count("Traceback") for _, e in results)
        winners = [s for s, (rc, _) in zip((0, 1), results) if rc == 0]
        refused = [e for rc, e in results if rc == 2 and len([ln for ln in e.splitlines() if "error:" in ln]) == 1]
        ok = len(winners) == 1 and len(refused) == 1
        checks = []
        if len(winners) == 1:
            ref = ref_ds if winners[0] == 0 else read_dataset(out / "ref-ds-s1")
            checks.append(compare_runs(read_dataset(d), ref, "design_index"))
            ok = ok and json.loads((d / "dataset_card.json").read_text())["settings"]["seed"] == winners[0]
        record("concurrent-dataset", 1, checks, ok,
               f"(seed {winners[0] if winners else '-'} won; the other: "
               f"{next((ln for e in refused for ln in e.splitlines() if 'error:' in ln), '-')[:120]})")

    def file_size(r: int) -> None:
        for kind, args_, sizes, ref, key, flag in (("optimize", opt_args, sizes_opt, ref_opt, "eval_index", "--run-dir"),
                                                   ("dataset", ds_args, sizes_ds, ref_ds, "design_index", "--out")):
            d = out / f"fsize-{kind}-{r}"
            limit = rng.randint(sizes[0], sizes[-1])  # somewhere between the smallest and the largest file
            first = run_quiet(wingbo(*args_, flag, d), limit=limit)
            p = run_quiet(wingbo(*args_, flag, d))
            got = read_run(d) if kind == "optimize" else read_dataset(d)
            ok = (first.returncode == 0 or one_line_exit_2(first, "cannot write")) and p.returncode == 0
            errs = [ln for ln in first.stderr.splitlines() if "error:" in ln]
            record(f"file-size-{kind}", 1, [compare_runs(got, ref, key)], ok,
                   f"(limit {limit} B: exit {first.returncode}{'; ' + errs[0][:160] if errs else ''})")

    for r in range(args.rounds):
        print(f"round {r + 1}/{args.rounds}", flush=True)
        # optimize, killed repeatedly
        d, faults = out / f"opt-{r}", 0
        while want("optimize") and kill_after(wingbo(*opt_args, "--run-dir", d), rng.uniform(1.5, 6.0)) is not None and faults < 20:
            faults += 1
        if want("optimize"):
            p = run_quiet(wingbo(*opt_args, "--run-dir", d))
            record("optimize", faults, [compare_runs(read_run(d), ref_opt, "eval_index")], p.returncode == 0)
        # dataset, killed repeatedly
        d, faults = out / f"ds-{r}", 0
        while want("dataset") and kill_after(wingbo(*ds_args, "--out", d), rng.uniform(1.0, 4.0)) is not None and faults < 20:
            faults += 1
        if want("dataset"):
            p = run_quiet(wingbo(*ds_args, "--out", d))
            record("dataset", faults, [compare_runs(read_dataset(d), ref_ds, "design_index")], p.returncode == 0)
        # compare, the driver and its workers killed as a group
        d, faults = out / f"cmp-{r}", 0
        while want("compare") and kill_after(wingbo(*cmp_args, "--out", d), rng.uniform(4.0, 15.0), group=True) is not None \
                and faults < 20:
            faults += 1
        if want("compare"):
            p = run_quiet(wingbo(*cmp_args, "--out", d))
            checks = [compare_runs(read_run(d / "runs" / name), ref, "eval_index") for name, ref in ref_cmp.items()]
            record("compare", faults, checks, p.returncode == 0)
        if want("concurrent"):
            concurrent(r)
        if want("repair"):
            repair(r)
        for kind, fn in (("foreign-part", foreign_part), ("stray-copy", stray_copy),
                         ("foreign-checkpoint", foreign_checkpoint), ("concurrent-dataset", concurrent_dataset),
                         ("file-size", file_size)):
            if want(kind):
                fn(r)

    report = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "rounds": args.rounds, "seed": args.seed,
              **tally, "tracebacks": TRACEBACKS["n"], "log": log}
    (out / "report.json").write_text(json.dumps(report, indent=2))
    print(f"runs tried {tally['runs']}, faults injected {tally['faults']}, survived {tally['survived']}, "
          f"rows lost {tally['lost']}, rows duplicated {tally['duplicated']}, rows that differ (replaced) "
          f"{tally['differ']}, rows of another run (mixed) {tally['mixed']}, tracebacks {TRACEBACKS['n']}")
    bad = tally["lost"] + tally["duplicated"] + tally["differ"] + tally["mixed"] + TRACEBACKS["n"]
    return 0 if bad == 0 and tally["survived"] == tally["faults"] else 1



if __name__ == "__main__":
    sys.exit(main())
