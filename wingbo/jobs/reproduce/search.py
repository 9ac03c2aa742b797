"""The best design for the report: the stored reference optimum, or a short multi-start SLSQP
on the model's autograd gradients (``wingbo.optim.slsqp``)."""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from wingbo.jobs.reproduce.config import load_reference_optimum
from wingbo.problems.hover import HoverProblem
from wingbo.space import COLUMNS, PAPER_OPTIMUM, TABLE1_SPACE

__all__ = ["BestDesign", "search_best_design", "resolve_best_design"]


@dataclass(frozen=True)
class BestDesign:
    """The best design the optimisers found, and where it came from.

    design: 8 values in display units; source: ``"reference_optimum.json"``,
    ``"built-in search"`` or ``"given"``; description: one sentence for the report;
    stored_p_star: P* stored with it (reference file), if any; seconds: search time;
    details: JSON-serialisable extras (search settings, per-start results).
    """

    design: tuple[float, ...]
    source: str
    description: str
    stored_p_star: float | None = None
    seconds: float = 0.0
    details: dict[str, Any] = field(default_factory=dict)


def _best_feasible_from(problem: HoverProblem, u0: np.ndarray, maxiter: int = 200,
                        max_evals: int = 400) -> tuple[np.ndarray | None, float, int]:
    """SLSQP from ``u0`` (``wingbo.optim.slsqp.direct_chain``): (best feasible u or None, its
    P* (inf if none), evaluations)."""
    from wingbo.optim.slsqp import direct_chain

    res = direct_chain(problem, u0, maxiter=maxiter, max_evals=max_evals)
    return (res.x, res.objective, res.evaluations) if res.feasible else (None, math.inf, res.evaluations)


def search_best_design(problem: HoverProblem, polish_problem: HoverProblem | None = None, n_sobol: int = 512,
                       n_starts: int = 4, seed: int = 0, maxiter: int = 200,
                       progress: Callable[[str], None] | None = None) -> BestDesign:
    """Quick built-in search for the model's constrained optimum.

    SLSQP (the evaluator's autograd gradients) from the Table 2 design and from ``n_starts``
    starts picked from a ``n_sobol``-point Sobol scan (``wingbo.optim.slsqp.
    multistart_slsqp``), all on ``problem``; the winner is re-polished on
    ``polish_problem`` (the report's resolution) so that it is feasible there. ``maxiter``:
    SLSQP iterations per start.
    """
    from wingbo.optim.slsqp import multistart_slsqp

    say = progress or (lambda s: None)
    t0 = time.perf_counter()
    space = problem.space
    u_paper = space.to_unit(torch.tensor(PAPER_OPTIMUM, dtype=torch.float64)).clamp(0, 1).numpy()
    candidates: list[tuple[float, np.ndarray, str]] = []
    u, f, n_paper = _best_feasible_from(problem, u_paper, maxiter=maxiter)
    if u is not None:
        candidates.append((f, u, "SLSQP from the Table 2 design"))
    say(f"  SLSQP from the Table 2 design: P* = {f:.6g} W/g ({n_paper} evaluations)")
    n_multi = 0
    if n_starts > 0:
        try:
            x, fm, _, runs, n_multi = multistart_slsqp(problem, n_sobol=n_sobol, n_starts=n_starts, seed=seed,
                                                       maxiter=maxiter, max_evals=400)
            candidates.append((fm, np.asarray(x), f"multi-start SLSQP ({n_starts} starts from {n_sobol} Sobol points)"))
            say(f"  multi-start SLSQP: P* = {fm:.6g} W/g ({n_multi} evaluations)")
        except RuntimeError as exc:  # no start reached a feasible point
            say(f"  multi-start SLSQP: {exc}")
    if not candidates:
        raise RuntimeError("the built-in search found no feasible design")
    f_best, u_best, how = min(candidates, key=lambda c: c[0])
    n_polish = 0
    if polish_problem is not None:
        up, fp, n_polish = _best_feasible_from(polish_problem, u_best, maxiter=40, max_evals=60)
        if up is not None:
            u_best, f_best = up, fp
        say(f"  polished at the report resolution: P* = {f_best:.6g} W/g ({n_polish} evaluations)")
    x = space.from_unit(torch.as_tensor(u_best)).tolist()
    seconds = time.perf_counter() - t0
    details = {"winner": how, "evaluations": {"from_table2": n_paper, "multistart": n_multi, "polish": n_polish},
               "n_sobol": n_sobol, "n_starts": n_starts, "seed": seed, "search_resolution": vars(problem.evaluator.resolution).copy()}
    polished = ", polished at the report resolution" if polish_problem is not None else ""
    desc = (f"built-in search (no wingbo/data/reference_optimum.json): SLSQP with autograd gradients from the Table 2 "
            f"design and {n_starts} Sobol start(s), best = {how}{polished}; "
            f"{n_paper + n_multi + n_polish} evaluations, {seconds:.1f} s. A short search: the model's true "
            "optimum may be (slightly) better.")
    return BestDesign(tuple(float(v) for v in x), "built-in search", desc, None, seconds, details)


def load_best_design_file(path: str | Path) -> BestDesign:
    """The design of a best-design JSON file (``load_reference_optimum`` layouts), checked to be
    physically meaningful; ``ConfigError`` naming the file for anything wrong with it (missing,
    not JSON, a key given twice, no design, a meaningless value)."""
    from wingbo._util.jsonio import DuplicateKeyError
    from wingbo.errors import ConfigError, DesignError

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such best-design file" + (" (a folder)" if path.is_dir() else ""))
    try:
        x, p, _ = load_reference_optimum(path)
        TABLE1_SPACE.validate_physical(torch.tensor([x], dtype=torch.float64))
    except DuplicateKeyError as exc:
        raise ConfigError(f"{path}: not a usable best-design file: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not a usable best-design file: not valid JSON ({exc})") from None
    except DesignError as exc:
        raise ConfigError(f"{path}: not a usable best-design file: {str(exc).partition(': ')[2] or exc}") from None
    except (ValueError, TypeError, UnicodeDecodeError, OSError) as exc:
        msg = str(exc)
        raise ConfigError(f"{path}: not a usable best-design file: {msg.removeprefix(f'{path}: ')}") from None
    return BestDesign(tuple(x), "given", f"the design in {path.name}", p)


def resolve_best_design(best_design, data_dir: Path, problem: HoverProblem, polish: HoverProblem | None,
                  settings: dict[str, int], progress) -> BestDesign:
    if best_design is None:
        ref = data_dir / "reference_optimum.json"
        if ref.is_file():
            try:
                x, p, raw = load_reference_optimum(ref)
                return BestDesign(tuple(x), "reference_optimum.json",
                                  f"the model's constrained optimum from {ref.name} (written by the reference "
                                  "optimiser run), re-evaluated here", p, 0.0,
                                  {"file": str(ref), "keys": sorted(raw) if isinstance(raw, dict) else []})
            except (ValueError, json.JSONDecodeError) as exc:
                warnings.warn(f"ignoring {ref}: {exc}; running the built-in search instead")
        return search_best_design(problem, polish, settings["search_sobol"], settings["search_starts"],
                                  progress=progress)
    if isinstance(best_design, BestDesign):
        return best_design
    if isinstance(best_design, (str, Path)):
        x, p, raw = load_reference_optimum(best_design)
        return BestDesign(tuple(x), "given", f"the design in {Path(best_design).name}", p)
    values = torch.as_tensor(best_design, dtype=torch.float64).reshape(-1).tolist()
    if len(values) != len(COLUMNS):
        raise ValueError(f"best_design needs {len(COLUMNS)} values ({', '.join(COLUMNS)}), got {len(values)}")
    return BestDesign(tuple(values), "given", "a design given by the caller")


