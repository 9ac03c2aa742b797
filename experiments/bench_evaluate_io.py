"""``wingbo evaluate`` end to end: CSV vs Parquet on many designs, and start-up for one design.

    python experiments/bench_evaluate_io.py [--n 65536] [--repeats 3] [--json FILE]

Whole-process wall times (median of ``--repeats`` runs, the commands interleaved so that a
drifting machine affects each alike), in one run of this script:

* ``csv``: ``wingbo evaluate --input designs.csv --output results.csv`` on ``n`` Sobol designs;
* ``parquet``: the same with ``.parquet`` input and output;
* ``one design``: ``wingbo evaluate`` (the paper's design, printed report);
* ``import torch``: ``python -c "import torch"``, the floor of any command that runs the model.

It prints the ratios csv / parquet and one design / import torch (the figures the README
quotes) and checks that the CSV and Parquet results hold the same values.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {p.stderr[-2000:]}")
    return dt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=65536, help="designs in the batch files (default 65536)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each command (default 3)")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()

    from wingbo.sampling import sobol
    from wingbo.space import TABLE1_SPACE

    work = Path(tempfile.mkdtemp(prefix="wingbo-io-"))
    x = TABLE1_SPACE.from_unit(sobol(args.n, 8, seed=11)).numpy()
    designs = pd.DataFrame(x, columns=list(TABLE1_SPACE.columns))
    designs.to_csv(work / "designs.csv", index=False)
    designs.to_parquet(work / "designs.parquet", index=False)
    wingbo = [sys.executable, "-m", "wingbo.cli", "evaluate"]
    commands = {
        "csv": wingbo + ["--input", str(work / "designs.csv"), "--output", str(work / "out.csv")],
        "parquet": wingbo + ["--input", str(work / "designs.parquet"), "--output", str(work / "out.parquet")],
        "one design": wingbo,
        "import torch": [sys.executable, "-c", "import torch"],
    }
    times: dict[str, list[float]] = {k: [] for k in commands}
    for name, cmd in commands.items():  # warm-up (file caches, bytecode)
        timed(cmd)
    for _ in range(args.repeats):
        for name, cmd in commands.items():
            times[name].append(timed(cmd))
    med = {k: statistics.median(v) for k, v in times.items()}
    a, b = pd.read_csv(work / "out.csv"), pd.read_parquet(work / "out.parquet")
    num = [c for c in b.columns if b[c].dtype.kind == "f"]
    same = bool(np.array_equal(a[num].to_numpy(), b[num].to_numpy(), equal_nan=True))
    report = {"n": args.n, "repeats": args.repeats, "median_seconds": med, "all_seconds": times,
              "csv_over_parquet": med["csv"] / med["parquet"],
              "one_design_over_import_torch": med["one design"] / med["import torch"],
              "csv_values_equal_parquet": same}
    for k, v in med.items():
        print(f"{k:>14}: {v:6.2f} s (runs: {', '.join(f'{t:.2f}' for t in times[k])})")
    print(f"csv / parquet: {report['csv_over_parquet']:.2f}x; one design / import torch: "
          f"{report['one_design_over_import_torch']:.2f}x; CSV values equal Parquet's: {same}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
