"""Benchmarks of the evaluator: throughput, peak memory, gradient cost and accuracy.

Used by ``wingbo speed``. Timings are noisy on a shared machine, so every throughput is
reported with a baseline measured in the same run (the plain midpoint scheme of docs/model.md §8)
and as a ratio to it; each figure is the median of several repeats (the best is shown too).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import resource
import statistics
import sys
import time
from dataclasses import asdict, dataclass

import torch

from wingbo.errors import first_line
from wingbo.physics import Resolution, UBETEvaluator
from wingbo.sampling import sobol
from wingbo.space import TABLE1_SPACE

__all__ = ["ThroughputRow", "throughput", "accuracy", "gradient_cost", "run_benchmark"]


@dataclass(frozen=True)
class ThroughputRow:
    scheme: str
    resolution: str
    batch: int
    dtype: str
    device: str
    designs_per_s_median: float
    designs_per_s_best: float
    peak_memory_mb: float
    warmup_s: float = 0.0  # the first call (with compile=True: the compilation)


def _designs(n: int, seed: int, dtype: torch.dtype, device: str) -> torch.Tensor:
    return TABLE1_SPACE.from_unit(sobol(n, 8, seed=seed)).to(dtype=dtype, device=device)


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _time(fn, repeats: int, device: str, min_time: float = 0.2) -> list[float]:
    """Seconds per call over ``repeats`` samples (each sample runs >= min_time)."""
    fn()
    _sync(device)
    out = []
    for _ in range(repeats):
        n, t0 = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            _sync(device)
            el = time.perf_counter() - t0
            if el >= min_time:
                break
        out.append(el / n)
    return out


def _throughput_worker(args) -> dict:
    scheme_res, batch, dtype_name, device, repeats, threads, compiled = args
    from wingbo._util.malloc_tuning import tune_malloc

    tune_malloc()  # as the wingbo command does (a spawned worker does not inherit mallopt)
    if threads:
        torch.set_num_threads(threads)
    res = Resolution(**scheme_res)
    dtype = getattr(torch, dtype_name)
    ev = UBETEvaluator(res, validate=False, compile=compiled)
    x = _designs(batch, 7, dtype, device)
    t0 = time.perf_counter()
    ev.evaluate(x)  # warm up (constant tables, allocator; the compilation with compile=True)
    warmup = time.perf_counter() - t0
    before = _reset_peak_rss()
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    times = _time(lambda: ev.evaluate(x), repeats, device)
    if device.startswith("cuda"):
        peak = torch.cuda.max_memory_allocated() / 2**20
    else:
        peak = max(_peak_rss() - before, 0.0)
    return {"times": times, "peak": peak, "warmup": warmup}


def _status_mb(field: str) -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return float(line.split()[1]) / 1024.0
    return float("nan")


def _reset_peak_rss() -> float:
    """Reset the kernel's peak-RSS mark (Linux: write 5 to /proc/self/clear_refs); return RSS [MB]."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return _status_mb("VmRSS")
    except OSError:  # not Linux: fall back to the lifetime maximum
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _peak_rss() -> float:
    """Peak RSS since the last reset [MB] (VmHWM)."""
    try:
        return _status_mb("VmHWM")
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def throughput(batch_sizes=(1, 64, 1024, 16384), resolution: Resolution | None = None, dtype: str = "float64",
               device: str = "cpu", repeats: int = 5, threads: int | None = None,
               compiled: bool = False) -> list[ThroughputRow]:
    """Designs per second per batch size; each size runs in a fresh process (spawn), so the
    peak-memory figure (max RSS growth, or CUDA max allocated) belongs to that batch alone."""
    res = resolution or Resolution()
    rows = []
    ctx = mp.get_context("spawn")
    for b in batch_sizes:
        with ctx.Pool(1) as pool:
            r = pool.apply(_throughput_worker, ((asdict(res), b, dtype, device, repeats, threads, compiled),))
        per = sorted(b / t for t in r["times"])
        rows.append(ThroughputRow(res.scheme + ("+compile" if compiled else ""), f"{res.n_span}x{res.n_time}", b,
                                  dtype, device, statistics.median(per), per[-1], r["peak"], r["warmup"]))
    return rows


def gradient_cost(batch: int = 1024, resolution: Resolution | None = None, device: str = "cpu",
                  repeats: int = 5) -> dict:
    """Time of forward + backward (gradients of lift and power w.r.t. all 8 inputs, float64)
    relative to a forward pass alone."""
    ev = UBETEvaluator(resolution, validate=False)
    x = _designs(batch, 11, torch.float64, device)

    def fwd():
        with torch.no_grad():
            ev.evaluate(x)

    def fwd_bwd():
        xg = x.clone().requires_grad_(True)
        r = ev.evaluate(xg)
        torch.autograd.grad((r.lift.sum(), r.power.sum()), xg)

    tf = statistics.median(_time(fwd, repeats, device))
    tb = statistics.median(_time(fwd_bwd, repeats, device))
    return {"batch": batch, "forward_s": tf, "forward_backward_s": tb, "ratio": tb / tf}


def accuracy(resolution: Resolution | None = None, truth: Resolution | None = None, n: int = 256,
             seed: int = 2024, device: str = "cpu") -> dict:
    """Max relative error of lift and power of ``resolution`` against ``truth`` over ``n``
    fixed scrambled-Sobol designs spread over the whole Table 1 box. Relative to
    max(|F_true|, 0.1 g) and max(P_true, 1 mW) (docs/model.md §8 floors)."""
    res, tru = resolution or Resolution(), truth or Resolution.converged()
    x = _designs(n, seed, torch.float64, device)
    a = UBETEvaluator(res, validate=False).evaluate(x)
    b = UBETEvaluator(tru, validate=False).evaluate(x)
    lift_err = ((a.lift_g - b.lift_g).abs() / b.lift_g.abs().clamp(min=0.1))
    power_err = ((a.power - b.power).abs() / b.power.clamp(min=1e-3))
    return {"n": n, "seed": seed, "resolution": asdict(res), "truth": asdict(tru),
            "max_rel_err_lift": float(lift_err.max()), "max_rel_err_power": float(power_err.max()),
            "worst_lift_design": x[int(lift_err.argmax())].tolist(), "worst_power_design": x[int(power_err.argmax())].tolist(),
            "nonconverged": int(a.nonconverged.sum() + b.nonconverged.sum())}


def run_speed(device: str = "cpu", quick: bool = False, out=print, progress: bool = False) -> dict:
    """The full ``wingbo speed`` report; prints as it goes and returns the numbers. ``progress``:
    a tqdm bar on stderr over the measurements (elapsed time and an estimate of the rest)."""
    bar = None
    if progress:
        from tqdm.auto import tqdm

        n_steps = 2 + (0 if quick else 1) + 1 + 1 + 2
        bar = tqdm(total=n_steps, unit="step", desc="wingbo speed", file=sys.stderr, dynamic_ncols=True, leave=False)
    try:
        return _run_speed(device, quick, out, (lambda: bar.update(1)) if bar is not None else (lambda: None))
    finally:
        if bar is not None:
            bar.close()


def _run_speed(device: str, quick: bool, out, step) -> dict:
    repeats = 3 if quick else 5
    sizes = (1, 64, 1024) if quick else (1, 64, 1024, 16384)
    report: dict = {"device": device, "date": time.strftime("%Y-%m-%d"), "torch": torch.__version__,
                    "threads": torch.get_num_threads()}
    out(f"wingbo speed  ({time.strftime('%Y-%m-%d %H:%M')}, torch {torch.__version__}, device {device}, "
        f"{torch.get_num_threads()} threads)")
    out("\nThroughput at the default resolution (median of repeats; best in brackets; fresh process per batch)")
    out(f"  {'scheme':<15}{'resolution':<12}{'dtype':<9}{'batch':>7}{'designs/s':>14}{'(best)':>12}{'peak MB':>10}"
        "   (peak MB: resident memory added while evaluating)")
    rows = []
    for dtype in ("float64", "float32"):
        for r in throughput(sizes, Resolution(), dtype, device, repeats):
            rows.append(r)
            out(f"  {r.scheme:<15}{r.resolution:<12}{r.dtype:<9}{r.batch:>7}{r.designs_per_s_median:>14,.0f}"
                f"{r.designs_per_s_best:>12,.0f}{r.peak_memory_mb:>10.1f}")
    if not quick:  # the opt-in torch.compile path (UBETEvaluator(compile=True)), float64
        try:
            for r in throughput((1024,), Resolution(), "float64", device, repeats, compiled=True):
                rows.append(r)
                out(f"  {r.scheme:<15}{r.resolution:<12}{r.dtype:<9}{r.batch:>7}{r.designs_per_s_median:>14,.0f}"
                    f"{r.designs_per_s_best:>12,.0f}{r.peak_memory_mb:>10.1f}   (compile=True; first call "
                    f"{r.warmup_s:.0f} s)")
        except Exception as exc:  # noqa: BLE001 -- report, do not stop the benchmark
            out(f"  (compile=True not available here: {type(exc).__name__}: {first_line(exc, '')[:120]})")
        step()
    base = throughput((64,), Resolution.reference(), "float64", device, repeats)[0]
    step()
    rows.append(base)
    out(f"  {base.scheme:<15}{base.resolution:<12}{base.dtype:<9}{base.batch:>7}{base.designs_per_s_median:>14,.1f}"
        f"{base.designs_per_s_best:>12,.1f}{base.peak_memory_mb:>10.1f}   <- baseline (plain midpoint rules, docs/model.md §8)")
    fast1024 = next(r for r in rows if r.batch == 1024 and r.dtype == "float64" and r.scheme == "gauss")  # eager
    out(f"  speed-up of the fast scheme (float64, batch 1024) over the baseline: "
        f"{fast1024.designs_per_s_median / base.designs_per_s_median:,.0f}x")
    report["throughput"] = [asdict(r) for r in rows]
    g = gradient_cost(device=device, repeats=repeats)
    step()
    report["gradient"] = g
    out(f"\nGradients (autograd, lift and power w.r.t. all 8 inputs, batch {g['batch']}, float64): "
        f"forward+backward = {g['ratio']:.2f} x forward "
        f"({g['forward_backward_s'] * 1e3:.1f} ms vs {g['forward_s'] * 1e3:.1f} ms)")
    out("\nAccuracy on 256 fixed Sobol designs over the whole Table 1 box, against Resolution.converged()")
    acc = accuracy(device=device)
    step()
    acc_ref = accuracy(Resolution.reference(), device=device, n=64 if quick else 256)
    step()
    report["accuracy"] = {"default": acc, "midpoint_100x600": acc_ref}
    for label, a in (("default gauss 6x20", acc), ("midpoint 100x600", acc_ref)):
        out(f"  {label:<20} max rel. error: lift {a['max_rel_err_lift'] * 100:.4f} %, power "
            f"{a['max_rel_err_power'] * 100:.4f} %   ({a['n']} designs, non-converged points: {a['nonconverged']})")
    return report


def save_report(report: dict, path: str) -> None:
    """Write the report as JSON, atomically (a full disk: ``StorageFullError`` naming the file)."""
    from wingbo._util.atomic_files import atomic_write_text

    atomic_write_text(path, json.dumps(report, indent=1))
