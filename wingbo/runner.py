"""The runner: the only optimisation loop (ask -> evaluate -> tell -> record), resumable.

    >>> from wingbo.problems.hover import HoverProblem
    >>> from wingbo.optim.registry import make_optimizer
    >>> from wingbo.runner import run
    >>> problem = HoverProblem()
    >>> opt = make_optimizer("sobol", problem, seed=0)
    >>> summary = run(problem, opt, budget=16, run_dir="runs/demo", progress=False)  # doctest: +SKIP

Each iteration

1. asks the optimiser for ``q = min(batch_size, budget - evaluated)`` points and writes a
   checkpoint (optimiser state after the ask + the pending points) atomically;
2. evaluates the points through an ``Evaluator`` (default ``LocalEvaluator``: one point at a
   time in this process) and records every point as soon as it completes (one parquet part);
3. tells the whole batch (rebuilt from its records, see ``records.outcome_from_frame``) and
   writes a checkpoint (optimiser state after the tell, nothing pending).

Resume. Running again on an existing run directory loads the checkpoint, re-uses the
recorded rows of a pending batch, evaluates only the missing points and continues. The
state after the ask is on disk before any of its points is evaluated, and the state after
the tell is on disk before the next ask, so whatever the moment a process dies, the resumed
run makes exactly the asks and tells of an uninterrupted run: the same samples, bit for bit
(given a deterministic problem and an optimiser whose ``state_dict`` round trip is exact).
Without a checkpoint (deleted, or unreadable by this version of the optimiser) the runner
replays the records into a fresh optimiser: for every recorded iteration it asks again
(checking that the same points come back) and tells the recorded outcomes; with
``replay_asks=False`` it only tells them (faster, but the generator state then differs from
the uninterrupted run's).

Stopping. The budget always applies; ``stop=[...]`` adds termination criteria
(``wingbo.termination``: target value, stall, optimiser-declared convergence, wall time),
asked after every tell and once at the start of a call (so a run that already met one stops
at once). The reason is ``RunSummary.stop_reason`` and ``run.json``'s ``stop_reason``.

Ctrl-C (KeyboardInterrupt) stops between samples: files are written with the interrupt
deferred, the metadata says ``interrupted`` and ``run`` returns a summary with
``status="interrupted"``; re-running resumes.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import os
import sys
import time
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import torch

from wingbo._util.atomic_files import make_writable_dir
from wingbo._util.interrupts import deferred_interrupt
from wingbo._util.jsonio import jsonable, write_json_atomic
from wingbo._util.pause import PausePoint
from wingbo._util.provenance import package_versions, utc_now_iso
from wingbo.errors import EvaluationError, RecordsError, RunConfigError, storage_full
from wingbo.evaluators import Evaluator, as_evaluator
from wingbo.optim.base import Optimizer
from wingbo.optim.pareto import hypervolume, log_hypervolume_regret
from wingbo.problems.base import Problem
from wingbo.records import (CHECKPOINT_FILE, RUN_FILE, RecordSchema, RunRecorder, best_feasible_row, best_so_far,
                            front_hypervolume, is_run_dir, objective_matrix, outcome_from_frame, read_metadata,
                            read_run, repair_hint)
from wingbo.records.checkpoint import CHECKPOINT_VERSION, ToldDigest, check_checkpoint, load_checkpoint, save_checkpoint
from wingbo.records.lock import run_dir_lock
from wingbo.termination import Budget, RunState, Termination, describe_all

__all__ = ["run", "RunOptions", "RunSummary", "new_run_id", "CHECKPOINT_VERSION", "ALL_FAILED_LIMIT"]

#: a run stops with ``EvaluationError`` when its first evaluations all failed, this many of them
#: (or the whole budget, if smaller)
ALL_FAILED_LIMIT = 10



# ---------------------------------------------------------------------------------------- summary
@dataclass(frozen=True)
class RunSummary:
    """What a call of ``run`` did.

    status: ``completed`` or ``interrupted``; stop_reason: why a completed run stopped (the
    budget or another criterion); n_evaluations: rows in the run now; n_new: points evaluated
    by this call; best_*: the best feasible row (None/NaN if none): best_u is the ``d``
    unit-cube point, best_design its display-unit columns (of the first objective, for a
    multi-objective problem); hypervolume: of the feasible front w.r.t. the problem's
    ``hypervolume_reference`` and log_hypervolume_regret: log10 of its gap to the problem's
    ``max_hypervolume`` (``records.front_hypervolume``; NaN for one objective, or where the
    problem does not know the reference or the maximum).
    """

    run_dir: Path
    run_id: str
    method: str
    seed: int
    budget: int
    status: str
    n_evaluations: int
    n_new: int
    n_feasible: int
    n_failed: int
    resumed: bool
    elapsed_seconds: float
    best_eval_index: int | None = None
    best_objective: float = math.nan
    best_u: tuple[float, ...] | None = None
    best_design: dict[str, float] = field(default_factory=dict)
    stop_reason: str | None = None
    hypervolume: float = math.nan
    log_hypervolume_regret: float = math.nan

    @property
    def completed(self) -> bool:
        return self.status == "completed"


def _hypervolume_metadata(problem: Problem) -> dict[str, Any]:
    """What ``run.json`` stores of a multi-objective problem's hypervolume measure (``{}`` for one
    objective): the reference point and, where known, the maximum."""
    if problem.n_objectives < 2:
        return {}
    ref, top = problem.hypervolume_reference, problem.max_hypervolume
    return {"hypervolume_reference": None if ref is None else [float(v) for v in ref],
            "max_hypervolume": None if top is None else float(top)}


def _summary_from_rows(df: pd.DataFrame, schema: RecordSchema, problem: Problem | None = None,
                       **kw: Any) -> RunSummary:
    n = len(df)
    best: dict[str, Any] = {}
    if schema.objective_names and problem is not None:
        best["hypervolume"], best["log_hypervolume_regret"] = front_hypervolume(
            df, schema.objective_names, problem.hypervolume_reference, problem.max_hypervolume)
    row = best_feasible_row(df) if n else None
    if row is not None:
        best |= {"best_eval_index": int(row["eval_index"]), "best_objective": float(row["objective"]),
                "best_u": tuple(float(row[f"u{j}"]) for j in range(schema.dim)),
                "best_design": {c: float(row[c]) for c in schema.design_names}}
    return RunSummary(n_evaluations=n, n_feasible=int(df["feasible"].sum()) if n else 0,
                      n_failed=int(df["failed"].sum()) if n else 0, **kw, **best)


@dataclass(frozen=True)
class RunOptions:
    """The less common settings of ``run``.

    method: the ``method`` column and metadata (default ``optimizer.name``); config: extra
    JSON-serialisable settings to store (e.g. the CLI's options; a resume must pass the same);
    run_id: identifier of a new run (default ``new_run_id``); resume: allow continuing an
    existing run (False: refuse a non-empty ``run_dir``); replay_asks: without a checkpoint,
    replay the asks too (exact; see the module docs); compact: merge the parts into one when
    the run completes; resume_hint: how to resume, printed after Ctrl-C (default: call
    ``run`` again with the same ``run_dir``).
    """

    method: str | None = None
    config: Mapping[str, Any] | None = None
    run_id: str | None = None
    resume: bool = True
    replay_asks: bool = True
    compact: bool = True
    resume_hint: str | None = None


# ---------------------------------------------------------------------------------------- helpers
def new_run_id(method: str, seed: int) -> str:
    """``<method>-s<seed>-<UTC time>-<6 hex>`` (an identifier, not a sample: uses os entropy)."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    return f"{method}-s{seed}-{stamp}-{uuid.uuid4().hex[:6]}"



def _save_checkpoint(path: Path, optimizer: Optimizer, n_told: int, iteration: int,
                     pending: dict[str, Any] | None, fsync: bool, run_id: str, digest: ToldDigest) -> None:
    state = {"optimizer_name": optimizer.name, "n_told": int(n_told), "iteration": int(iteration),
             "pending": pending, "optimizer": optimizer.state_dict()}
    with deferred_interrupt():
        save_checkpoint(path, state, run_id=run_id, digest=digest, fsync=fsync)


def _check_resume(meta: Mapping[str, Any], expected: Mapping[str, Any], budget: int, run_dir: Path,
                  before_added: Mapping[str, Any] | None = None) -> None:
    """Refuse to resume ``run_dir`` unless ``expected`` matches the stored ``meta``. An
    ``optimizer`` entry the stored settings lack (added since the run started) is no difference
    when its value now is the optimiser's ``options_before_added`` value for it."""
    diffs = []
    for key, value in expected.items():
        stored, now = jsonable(meta.get(key)), jsonable(value)
        same = stored == now
        if not same and key == "optimizer" and before_added and isinstance(stored, dict) and isinstance(now, dict):
            same = stored == {k: v for k, v in now.items()
                              if k in stored or k not in before_added or v != jsonable(before_added[k])}
        if not same:
            diffs.append(f"{key}: stored {_short(stored)}, now {_short(now)}")
    if diffs:
        raise RunConfigError(f"{run_dir} holds a different run ({'; '.join(diffs)}); use another run directory")
    if budget < int(meta.get("budget", 0)):
        raise RunConfigError(f"{run_dir} has budget {meta['budget']}; a resumed run may keep or extend the "
                             f"budget, not shrink it (asked for {budget})")


def _short(v: Any, limit: int = 120) -> str:
    s = repr(v)
    return s if len(s) <= limit else s[:limit] + "..."


def _rows_for(df: pd.DataFrame, start: int, q: int) -> pd.DataFrame:
    return df[(df["eval_index"] >= start) & (df["eval_index"] < start + q)]


# ---------------------------------------------------------------------------------------- run
def run(problem: Problem, optimizer: Optimizer, budget: int, run_dir: str | os.PathLike, *, batch_size: int = 1,
        stop: Sequence[Termination] = (), evaluator: Evaluator | Callable | None = None, progress: bool = True,
        fsync: bool = True, callback: Callable[[pd.DataFrame], None] | None = None,
        options: RunOptions | None = None) -> RunSummary:
    """Optimise ``problem`` with ``optimizer`` for at most ``budget`` evaluations, recording every sample.

    Args:
        problem: the problem (only the runner evaluates it).
        optimizer: a fresh optimiser (on resume its state is loaded from the checkpoint).
        budget: total number of evaluations of the run (initial design included).
        run_dir: the run directory; an existing run there is resumed (or extended to a
            larger budget), an empty or missing one starts a new run.
        batch_size: points per ask (q); the last batch is truncated to the budget.
        stop: termination criteria besides the budget (``wingbo.termination``).
        evaluator: an ``Evaluator`` or a callable ``(problem, u, with_gradients) -> Outcome``;
            default ``LocalEvaluator()`` (one point per call).
        progress: show a tqdm bar (evaluations and best feasible objective; the hypervolume and its
            log10 regret for several objectives) on stderr.
        fsync: flush every write to disk (False only for tests).
        callback: called with the DataFrame of each newly recorded chunk of rows.
        options: ``RunOptions`` (method name, stored config, run id, resume, replay, compaction).

    Returns:
        ``RunSummary`` (``status`` is ``interrupted`` after Ctrl-C; ``stop_reason`` says why a
        completed run stopped).

    Raises:
        RunConfigError: ``run_dir`` holds another run (method, seed, batch size, problem,
            optimiser settings or config differ, or the budget would shrink), or is in use.
    """
    opts = options or RunOptions()
    if int(budget) != budget or budget < 1:
        raise ValueError(f"budget must be a positive integer, got {budget!r}")
    if int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    if optimizer.dim != problem.dim:
        raise ValueError(f"optimiser has dim {optimizer.dim}, problem {problem.name!r} has dim {problem.dim}")
    budget, batch_size = int(budget), int(batch_size)
    stop = list(stop)
    if not all(isinstance(t, Termination) for t in stop):
        raise TypeError("stop must hold wingbo.termination.Termination objects (see wingbo.termination.parse_stop)")
    evaluator = as_evaluator(evaluator)
    method = opts.method or optimizer.name
    run_dir = Path(run_dir)
    t_start = time.perf_counter()
    with_gradients = bool(getattr(optimizer, "wants_gradients", False))

    existing = run_dir.is_dir() and any(p.name != ".lock" for p in run_dir.iterdir())
    if existing and not is_run_dir(run_dir):
        raise RunConfigError(f"{run_dir} exists and is not a wingbo run directory (no {RUN_FILE})")
    if existing and not opts.resume:
        raise RunConfigError(f"{run_dir} already holds a run (resume=False)")
    make_writable_dir(run_dir, RecordsError, "run directory")

    expected = {"method": method, "seed": optimizer.seed, "batch_size": batch_size,
                "problem": problem.describe(), "optimizer": optimizer.config(),
                "problem_box": {"variables": list(problem.variable_names), "raw_bounds": problem.raw_bounds.tolist()},
                "config": dict(opts.config or {}), "with_gradients": with_gradients}
    with run_dir_lock(run_dir):
        if existing:
            meta = read_metadata(run_dir)
            _check_resume(meta, expected, budget, run_dir,
                          getattr(optimizer, "options_before_added", None) or {})
            run_id = meta["run_id"]
        else:
            run_id = opts.run_id or new_run_id(method, optimizer.seed)
            meta = {"format": "wingbo-run", "format_version": 1, "run_id": run_id, **expected, "budget": budget,
                    "evaluator": evaluator.describe(), "versions": package_versions(), "created": utc_now_iso(),
                    "updated": utc_now_iso(), "status": "running", "n_evaluations": 0,
                    "command": sys.argv if sys.argv and sys.argv[0] else None, **_hypervolume_metadata(problem)}
            # run.json first: from now on the folder is a run (a kill before the first part is harmless)
            write_json_atomic(run_dir / RUN_FILE, meta, fsync=fsync)
        schema = RecordSchema.for_problem(problem, gradients=with_gradients)
        recorder = RunRecorder(run_dir, schema, run_id=run_id, method=method, seed=optimizer.seed, fsync=fsync)
        if existing:
            meta = recorder.update_metadata(budget=max(budget, int(meta.get("budget", 0))), status="running",
                                            error=None, stop_reason=None, **_hypervolume_metadata(problem))
        return _Loop(problem, optimizer, budget, batch_size, stop, evaluator, recorder, run_dir, method, progress,
                     opts, fsync, callback, with_gradients, existing, t_start).go()


class _Loop:
    """The state of one ``run`` call (kept out of ``run`` for readability)."""

    def __init__(self, problem: Problem, optimizer: Optimizer, budget: int, batch_size: int,
                 stop: list[Termination], evaluator: Evaluator, recorder: RunRecorder, run_dir: Path, method: str,
                 progress: bool, opts: RunOptions, fsync: bool, callback: Callable | None, with_gradients: bool,
                 resumed: bool, t_start: float) -> None:
        self.problem, self.opt, self.budget, self.q = problem, optimizer, budget, batch_size
        self.criteria: list[Termination] = [Budget(budget), *stop]
        self.evaluator, self.rec, self.run_dir, self.method = evaluator, recorder, run_dir, method
        self.progress, self.replay_asks, self.compact, self.fsync = progress, opts.replay_asks, opts.compact, fsync
        self.callback, self.with_gradients, self.resumed, self.t_start = callback, with_gradients, resumed, t_start
        self.ckpt_path = run_dir / CHECKPOINT_FILE
        self.resume_hint = opts.resume_hint or f"call run() again with run_dir={str(run_dir)!r}"
        self.best_curve: list[float] = []  # best feasible objective after each told evaluation
        self.n_told = 0
        self.digest = ToldDigest()  # of the told evaluations, stored in every checkpoint
        self.n_failed_told = 0
        self.first_failure: str | None = None
        self.iteration = 0
        self.pending: dict[str, Any] | None = None
        # the pending batch's recorded rows: positions, arrow tables written now, frames read on resume
        self.pending_done: set[int] = set()
        self.pending_tables: list[pa.Table] = []
        self.pending_frames: list[pd.DataFrame] = []
        self.n_new = 0
        self.best = math.inf
        # a multi-objective run's progress: its feasible objective rows and their hypervolume
        self.mo_names = tuple(recorder.schema.objective_names)
        self.mo_rows: list[list[float]] = []
        self.hv = math.nan
        self.bar = None
        self.pause = PausePoint(run_dir.name)  # the documented test hook (wingbo._util.pause)

    # ------------------------------------------------------------------ restore
    def restore(self) -> pd.DataFrame:
        """Bring the optimiser to the recorded state; returns the recorded rows."""
        df = read_run(self.run_dir)
        if not self.resumed:
            return df
        ckpt = None
        fresh = self.opt.state_dict()
        try:
            ckpt = load_checkpoint(self.ckpt_path)
        except Exception as exc:  # unreadable: rebuild from the records
            warnings.warn(f"{self.ckpt_path}: cannot read the optimiser checkpoint ({type(exc).__name__}: {exc}); "
                          "replaying the records instead", RuntimeWarning, stacklevel=3)
        if ckpt is not None:  # a checkpoint of another run, or of other records, is never used
            n = int(ckpt.get("n_told", 0))
            check_checkpoint(self.ckpt_path, ckpt, self.rec.run_id, df[df["eval_index"] < n] if len(df) else df,
                             self.problem.dim, self.rec.schema.constraint_names, self.run_dir)
        try:
            if ckpt is not None:
                if ckpt.get("optimizer_name") != self.opt.name:
                    raise ValueError(f"checkpoint is for optimiser {ckpt.get('optimizer_name')!r}")
                self.opt.load_state_dict(ckpt["optimizer"])
        except Exception as exc:  # an old or foreign checkpoint: rebuild from the records
            warnings.warn(f"{self.ckpt_path}: cannot restore the optimiser ({type(exc).__name__}: {exc}); "
                          "replaying the records instead", RuntimeWarning, stacklevel=3)
            ckpt = None
            self.opt.load_state_dict(fresh)  # undo a partial load
        if ckpt is None:
            self._replay(df)
            self.digest = ToldDigest.of_frame(df[df["eval_index"] < self.n_told] if len(df) else df,
                                              self.problem.dim, self.rec.schema.constraint_names)
        else:
            self.n_told, self.iteration, self.pending = int(ckpt["n_told"]), int(ckpt["iteration"]), ckpt["pending"]
            told = df[df["eval_index"] < self.n_told]
            if len(told) != self.n_told:
                raise RecordsError(f"{self.run_dir}: the checkpoint has {self.n_told} told evaluations but the "
                                   f"records hold {len(told)} of them; {repair_hint(self.run_dir)}")
            self.digest = ToldDigest.of_frame(told, self.problem.dim, self.rec.schema.constraint_names)
            hi = self.n_told + (self.pending["u"].shape[0] if self.pending else 0)
            if (df["eval_index"] >= hi).any():
                raise RecordsError(f"{self.run_dir}: records beyond the checkpoint's pending batch "
                                   f"(eval_index >= {hi}); {repair_hint(self.run_dir)}")
        if self.pending is not None:
            start, q = int(self.pending["start"]), self.pending["u"].shape[0]
            logged = _rows_for(df, start, q)
            if len(logged):
                pos = torch.tensor([int(i) - start for i in logged["eval_index"]])
                logged_u = torch.from_numpy(np.array(logged[[f"u{j}" for j in range(self.problem.dim)]]
                                                     .to_numpy(np.float64), copy=True))
                if not torch.equal(self.pending["u"][pos], logged_u):
                    raise RecordsError(f"{self.run_dir}: the recorded points of iteration "
                                       f"{self.pending['iteration']} differ from the checkpoint's pending points; "
                                       f"{repair_hint(self.run_dir)}")
                self.pending_frames.append(logged)
                self.pending_done.update(int(i) - start for i in logged["eval_index"])
        return df

    def _replay(self, df: pd.DataFrame) -> None:
        """Rebuild the optimiser from the records (no checkpoint)."""
        if self.opt.n_asked or self.opt.n_told:
            raise ValueError("run needs a fresh optimiser to replay a run without a checkpoint")
        if not len(df):
            return
        iters = sorted(df["iteration"].unique().tolist())
        if iters != list(range(len(iters))):
            raise RecordsError(f"{self.run_dir}: recorded iterations {_span(iters)} are not contiguous; "
                               f"{repair_hint(self.run_dir)}")
        start, mismatch = 0, False
        for it in iters:
            rows = df[df["iteration"] == it].sort_values("batch_position")
            q = int(rows["batch_size"].iloc[0])
            if not (rows["eval_index"] - rows["batch_position"] == start).all():
                raise RecordsError(f"{self.run_dir}: iteration {it} has inconsistent eval_index values; "
                                   f"{repair_hint(self.run_dir)}")
            logged_u = torch.from_numpy(np.array(rows[[f"u{j}" for j in range(self.problem.dim)]]
                                                 .to_numpy(np.float64), copy=True))
            pos = [int(i) for i in rows["batch_position"].tolist()]
            if self.replay_asks:
                u = self.opt.ask(q)
                if not mismatch and not torch.equal(u[torch.as_tensor(pos)], logged_u):
                    mismatch = True
                    warnings.warn(f"replaying {self.run_dir}: iteration {it} asked different points than "
                                  "recorded; continuing with the recorded ones (the run is no longer "
                                  "identical to an uninterrupted one)", RuntimeWarning, stacklevel=4)
            else:
                u = torch.full((q, self.problem.dim), float("nan"), dtype=torch.float64)
            u = u.clone()
            u[torch.as_tensor(pos)] = logged_u
            info = _loads(rows["ask_info"].iloc[0])
            pending = {"iteration": it, "start": start, "u": u, "ask_seconds": float(rows["ask_seconds"].iloc[0]),
                       "ask_info": info}
            if len(rows) == q:
                self.opt.tell(u, outcome_from_frame(rows, self.rec.schema))
                start += q
            else:  # the last, unfinished batch
                if not self.replay_asks:
                    raise RecordsError(f"{self.run_dir}: cannot finish the partly recorded batch {it} without "
                                       "a checkpoint unless replay_asks=True")
                self.pending = pending
            self.iteration = it + 1 if len(rows) == q else it
        self.n_told = start

    # ------------------------------------------------------------------ the loop
    def go(self) -> RunSummary:
        status, reason = "interrupted", None
        try:
            df = self.restore()
            told = df[df["eval_index"] < self.n_told] if len(df) else df
            self.best_curve = best_so_far(told).tolist()
            if len(told):
                failed = told["failed"].to_numpy(dtype=bool)
                self.n_failed_told = int(failed.sum())
                self.first_failure = str(told["message"].to_numpy()[failed][0]) if failed.any() else None
            feas = df[df["feasible"].to_numpy(dtype=bool)] if len(df) else df
            if len(feas):
                self.best = float(np.nanmin(feas["objective"].to_numpy(dtype=float)))
            if self.mo_names and len(feas):
                self._add_front_rows(objective_matrix(feas, self.mo_names))
            self._open_bar(len(df))
            while True:
                if self.pending is None:  # a pending batch is finished first, as an uninterrupted run would
                    reason = self._stop_reason()
                    if reason is not None:
                        break
                    self._ask()
                self._evaluate_pending()
                self._tell_pending()
            status = "completed"
        except KeyboardInterrupt:
            status = "interrupted"
        except OSError as exc:  # the disk: full, gone read-only, ...
            self._record_failure(exc)
            full = storage_full(exc)
            if full is not None:
                raise full from None
            raise RecordsError(f"{self.run_dir}: cannot write the records ({exc.strerror or exc}); what is on "
                               f"disk is intact; to resume: {self.resume_hint}") from None
        except BaseException as exc:
            self._record_failure(exc)
            raise
        finally:
            if self.bar is not None:
                self.bar.close()
        with deferred_interrupt():
            if status == "completed" and self.compact:
                self.rec.compact()
            df = read_run(self.run_dir)
            self.rec.update_metadata(status=status, n_evaluations=len(df), stop_reason=reason,
                                     stop=describe_all(self.criteria))
        if status == "interrupted":
            print(f"wingbo: interrupted; stopped cleanly after {len(df)} of {self.budget} evaluations "
                  f"(records in {self.run_dir}); to resume: {self.resume_hint}", file=sys.stderr)
        return _summary_from_rows(df, self.rec.schema, self.problem, run_dir=self.run_dir, run_id=self.rec.run_id,
                                  method=self.method, seed=self.opt.seed, budget=self.budget, status=status,
                                  n_new=self.n_new, resumed=self.resumed,
                                  elapsed_seconds=time.perf_counter() - self.t_start, stop_reason=reason)

    def _record_failure(self, exc: BaseException) -> None:
        """Mark the run failed in its metadata, with the rows actually on disk (best effort)."""
        with contextlib.suppress(Exception):
            self.rec.update_metadata(status="failed", error=f"{type(exc).__name__}: {exc}",
                                     n_evaluations=len(read_run(self.run_dir)))

    def _stop_reason(self) -> str | None:
        """The first criterion that says stop (the budget first), or None."""
        state = RunState(self.n_told, self.best_curve, self.opt.convergence, time.perf_counter() - self.t_start)
        for criterion in self.criteria:
            reason = criterion.reason(state)
            if reason is not None:
                return reason
        return None

    def _open_bar(self, initial: int) -> None:
        if not self.progress:
            return
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.budget, initial=min(initial, self.budget), unit="eval", desc=self.method,
                        file=sys.stderr, dynamic_ncols=True, leave=True)
        self._set_postfix()

    def _add_front_rows(self, Y: np.ndarray) -> None:
        """Take feasible objective rows ``n x k`` into the progress bar's hypervolume."""
        rows = [r for r in np.asarray(Y, dtype=float).tolist() if all(math.isfinite(v) for v in r)]
        if not rows:
            return
        self.mo_rows += rows
        if self.problem.hypervolume_reference is not None:
            self.hv = hypervolume(torch.tensor(self.mo_rows, dtype=torch.float64), self.problem.hypervolume_reference)

    def _set_postfix(self) -> None:
        if self.bar is None:
            return
        if self.mo_names and math.isfinite(self.hv):
            top = self.problem.max_hypervolume
            gap = "" if top is None else f", log10 regret {log_hypervolume_regret(self.hv, top):.3g}"
            self.bar.set_postfix_str(f"HV {self.hv:.5g}{gap}")
        elif self.mo_names and self.mo_rows:
            self.bar.set_postfix_str(f"{len(self.mo_rows)} feasible")
        else:
            self.bar.set_postfix_str(f"best feasible {self.best:.5g}" if math.isfinite(self.best)
                                     else "no feasible point yet")

    def _ask(self) -> None:
        q = min(self.q, self.budget - self.n_told)
        t0 = time.perf_counter()
        u = self.opt.ask(q)
        ask_seconds = time.perf_counter() - t0
        u = torch.as_tensor(u, dtype=torch.float64).reshape(q, self.problem.dim).clone()
        self.pending = {"iteration": self.iteration, "start": self.n_told, "u": u, "ask_seconds": ask_seconds,
                        "ask_info": jsonable(dict(self.opt.last_ask_info or {}))}
        _save_checkpoint(self.ckpt_path, self.opt, self.n_told, self.iteration, self.pending, self.fsync,
                         self.rec.run_id, self.digest)

    def _evaluate_pending(self) -> None:
        p = self.pending
        assert p is not None
        u, start, q = p["u"], int(p["start"]), p["u"].shape[0]
        missing = [i for i in range(q) if i not in self.pending_done]
        if not missing:
            return
        sub = u[torch.as_tensor(missing)]
        for comp in self.evaluator.completions(self.problem, sub, self.with_gradients):
            pos = [missing[i] for i in comp.index]
            k = len(pos)
            if k == 0:
                continue
            if any(i in self.pending_done for i in pos):
                raise RecordsError(f"the evaluator returned point(s) {pos} of iteration {p['iteration']} twice")
            with deferred_interrupt():
                table = self.rec.record(u[torch.as_tensor(pos)], comp.outcome, self.problem,
                                        eval_index=[start + i for i in pos], iteration=int(p["iteration"]),
                                        batch_position=pos, batch_size=q, ask_seconds=float(p["ask_seconds"]),
                                        eval_seconds=comp.seconds / k, ask_info=p["ask_info"])
            self.pending_done.update(pos)
            self.pending_tables.append(table)
            self.n_new += k
            for ok, obj in zip(table.column("feasible").to_pylist(), table.column("objective").to_pylist()):
                if ok and obj is not None and math.isfinite(obj):
                    self.best = min(self.best, obj)
            if self.mo_names:
                ok = np.asarray(table.column("feasible").to_pylist(), dtype=bool)
                Y = np.array([[math.nan if v is None else v for v in table.column(f"objective_{n}").to_pylist()]
                              for n in self.mo_names], dtype=float).T
                self._add_front_rows(Y[ok])
            if self.bar is not None:
                self.bar.update(k)
                self._set_postfix()
            if self.callback is not None:
                self.callback(self.rec.schema.to_pandas(table))
            self.pause.step(k)
        if len(self.pending_done) != q:
            raise RecordsError(f"the evaluator returned {len(self.pending_done)} of {q} points of iteration "
                               f"{p['iteration']}")

    def _tell_pending(self) -> None:
        p = self.pending
        assert p is not None
        start, q = int(p["start"]), p["u"].shape[0]
        schema = self.rec.schema
        cols = schema.outcome_columns
        frames = [f[[c for c in cols if c in f.columns]] for f in self.pending_frames]
        if self.pending_tables:
            table = pa.concat_tables(self.pending_tables, promote_options="default")
            frames.append(table.select([c for c in cols if c in table.column_names]).to_pandas())
        rows = frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)
        rows = schema.conform(rows, cols).sort_values("batch_position", kind="stable")
        if rows["batch_position"].tolist() != list(range(q)):
            raise RecordsError(f"iteration {p['iteration']}: recorded positions {rows['batch_position'].tolist()}")
        outcome = outcome_from_frame(rows, schema)
        self.opt.tell(p["u"], outcome)
        self.digest.update(np.arange(start, start + q), p["u"].numpy(), outcome.objective.numpy(),
                           outcome.slacks.numpy(), outcome.failed.numpy())
        best = self.best_curve[-1] if self.best_curve else math.inf
        for ok, obj in zip(outcome.feasible.tolist(), outcome.objective.tolist()):
            if ok:
                best = min(best, obj)
            self.best_curve.append(best)
        self.n_told = start + q
        self.n_failed_told += int(outcome.failed.sum())
        if self.first_failure is None and bool(outcome.failed.any()):
            self.first_failure = outcome.message(int(torch.nonzero(outcome.failed)[0]))
        self.iteration = int(p["iteration"]) + 1
        self.pending = None
        self.pending_done, self.pending_tables, self.pending_frames = set(), [], []
        _save_checkpoint(self.ckpt_path, self.opt, self.n_told, self.iteration, None, self.fsync, self.rec.run_id,
                         self.digest)
        self._check_not_all_failed()

    def _check_not_all_failed(self) -> None:
        """``EvaluationError`` when every evaluation so far failed and there are at least
        ``ALL_FAILED_LIMIT`` of them (or the whole budget): the problem cannot be evaluated, and
        spending the budget would only record more failures (a run never "completes" with every
        row failed and no best point)."""
        n = self.n_told
        if n and self.n_failed_told == n and n >= min(ALL_FAILED_LIMIT, self.budget):
            raise EvaluationError(f"{self.run_dir}: all {n} evaluations so far failed (first: {self.first_failure}); "
                                  "the problem cannot be evaluated as it stands: fix it, then start a new run (the "
                                  "records are kept)")


def _span(iters: list[int]) -> str:
    """Short text of a list of iteration numbers (the first and last few)."""
    return str(iters) if len(iters) <= 8 else f"[{', '.join(map(str, iters[:4]))}, ..., {', '.join(map(str, iters[-3:]))}]"


def _loads(s: str) -> dict[str, Any]:
    import json

    try:
        v = json.loads(s) if s else {}
    except json.JSONDecodeError:
        return {}
    return v if isinstance(v, dict) else {}
