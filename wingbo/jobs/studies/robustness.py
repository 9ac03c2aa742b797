"""The robustness study: the optimum under design tolerances, and a robust optimum.

A built wing is its drawing plus an error on each variable within a tolerance ``± t_j``
(``tolerances``, display units; ``distribution``: uniform on ``[-t, t]``, or normal with
``sigma = t / 2``). Monte Carlo on the batched evaluator (``n_samples`` perturbations, seeded,
clipped to the physical range) gives, at a design: P*'s mean, p5 and p95, the lift margin
``2F/(mg) - 1``'s mean, p5 and p95, and the probability that the two wings lift less than the
weight, with its 95 % Wilson interval.

The robust optimum at level ``alpha`` minimises the nominal P* subject to "at most a fraction
``alpha`` of ``n_crn`` fixed perturbations lift less than m g" (a chance constraint by sample
average approximation with common random numbers: ``wingbo.problems.robust.ChanceConstrainedHover``),
by the reference optimiser's SLSQP chain (``wingbo.optim.slsqp.direct_chain``) from the nominal
optimum. Both designs are then evaluated on the same fresh Monte Carlo sample (seed + 1), so
the probability the report gives is out of sample.

Points: ``nominal``, and ``robust-a<alpha>`` per level (e.g. ``robust-a0.05``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Mapping

import numpy as np
import pandas as pd
import torch

from wingbo._util.atomic_files import atomic_write_text
from wingbo.jobs.studies.base import Study
from wingbo.jobs.studies.config import check_problem, config_from_doc, positive_int, problem_spec
from wingbo.jobs.studies.nominal import check_design, nominal_optimum, read_nominal
from wingbo.jobs.studies.optimum import design_summary
from wingbo.jobs.studies.stats import wilson_interval
from wingbo.problems.robust import ChanceConstrainedHover, perturbations, perturbed_designs, physical_limits

__all__ = ["RobustnessConfig", "RobustnessStudy", "DEFAULT_TOLERANCES", "monte_carlo", "robust_optimum"]

#: ± manufacturing tolerances of the default study (display units: mm, Hz, deg, -)
DEFAULT_TOLERANCES = {"r0_mm": 1.0, "L_mm": 1.0, "C_R_mm": 1.0, "f_hz": 0.1, "phi_m_deg": 1.0,
                      "theta_root_deg": 1.0, "theta_tip_deg": 1.0, "c_theta": 0.1}


@dataclass(frozen=True)
class RobustnessConfig:
    """The robustness study (module docstring). problem: ``HoverSpec`` fields (default the
    paper's problem); design: the nominal optimum (``"auto"``: the stored one, or found)."""

    study: ClassVar[str] = "robustness"

    problem: Mapping[str, Any] = field(default_factory=dict)
    design: Any = "auto"
    tolerances: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_TOLERANCES))
    distribution: str = "uniform"
    n_samples: int = 4096
    n_crn: int = 256
    alphas: tuple[float, ...] = (0.05,)
    maxiter: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "problem", check_problem(self.problem))
        object.__setattr__(self, "design", check_design(self.design))
        if not isinstance(self.tolerances, Mapping):
            raise ValueError(f"tolerances must be a table {{variable = ±value}}, got {self.tolerances!r}")
        object.__setattr__(self, "tolerances", dict(self.tolerances))
        perturbations(self.tolerances, [c for c in DEFAULT_TOLERANCES], 1, 0, self.distribution)  # checks them
        for name in ("n_samples", "n_crn", "maxiter"):
            positive_int(name, getattr(self, name))
        alphas = tuple(self.alphas)
        if any(isinstance(a, bool) or not isinstance(a, (int, float)) or not 0 <= a < 1 for a in alphas):
            raise ValueError(f"alphas must be numbers in [0, 1), got {list(alphas)}")
        object.__setattr__(self, "alphas", tuple(sorted({float(a) for a in alphas})))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"study": self.study, "problem": dict(self.problem),
                "design": self.design if isinstance(self.design, str) else list(self.design),
                "tolerances": dict(self.tolerances), "distribution": self.distribution, "n_samples": self.n_samples,
                "n_crn": self.n_crn, "alphas": list(self.alphas), "maxiter": self.maxiter, "seed": self.seed}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], source: str = "config"):
        return config_from_doc(cls, doc, source)

    @property
    def spec(self):
        return problem_spec(self.problem)

    def label(self, alpha: float) -> str:
        return f"robust-a{alpha:g}"


def monte_carlo(problem, u: list[float], deltas: torch.Tensor, chunk: int = 4096) -> dict[str, Any]:
    """P* and lift margin of the design ``u`` (unit cube) under the perturbations ``deltas``
    (``n x 8``, display units): samples and their summary."""
    lo, hi = physical_limits(problem.space)
    x = problem.designs_from_unit(torch.as_tensor([u], dtype=torch.float64))
    X = perturbed_designs(x, deltas, lo, hi)[0]
    p, s = [], []
    with torch.no_grad():
        for i in range(0, X.shape[0], chunk):
            r = problem.evaluate_designs(X[i:i + chunk])
            p.append(r.p_star.double().numpy())
            s.append(r.slack_lift.double().numpy())
    p_star, slack = np.concatenate(p), np.concatenate(s)
    n_short = int((slack < 0).sum())
    lo95, hi95 = wilson_interval(n_short, slack.size)
    q = lambda a, v: float(np.quantile(a, v))  # noqa: E731
    return {"n": int(slack.size), "p_star_mean": float(p_star.mean()), "p_star_std": float(p_star.std(ddof=1)),
            "p_star_p5": q(p_star, 0.05), "p_star_p95": q(p_star, 0.95), "margin_mean": float(slack.mean()),
            "margin_p5": q(slack, 0.05), "margin_p95": q(slack, 0.95), "n_lift_short": n_short,
            "p_lift_short": n_short / slack.size, "p_lift_short_low": lo95, "p_lift_short_high": hi95,
            "samples": {"p_star": p_star, "slack_lift": slack}}


def robust_optimum(problem, u0: list[float], deltas: torch.Tensor, alpha: float, maxiter: int = 100,
                   max_evals: int = 400) -> dict[str, Any]:
    """The chance-constrained optimum (module docstring) by an SLSQP chain from ``u0``."""
    from wingbo.optim.slsqp import direct_chain

    cc = ChanceConstrainedHover(problem, deltas, alpha)
    res = direct_chain(cc, np.asarray(u0, dtype=float), maxiter, 1e-12, 1e-9, max_evals)
    o = cc.evaluate(torch.as_tensor(res.x).reshape(1, -1))
    return {"u": [float(v) for v in res.x], "objective": float(res.objective), "slacks": [float(v) for v in res.slacks],
            "feasible": bool((np.asarray(res.slacks) >= 0).all()), "evaluations": int(res.evaluations),
            "message": str(res.message), "p_lift_short_crn": float(o.extras["p_lift_short"][0]),
            "k_allowed": cc.k, "n_crn": int(deltas.shape[0])}


class RobustnessStudy(Study):
    name = "robustness"
    config_cls = RobustnessConfig

    def points(self, config: RobustnessConfig) -> list[str]:
        return ["nominal"] + [config.label(a) for a in config.alphas]

    def prepare(self, config: RobustnessConfig, out: Path, log: Callable[[str], None]) -> None:
        nominal_optimum(config.spec, config.design, out, config.seed, log)

    def point_config(self, config: RobustnessConfig, label: str, out: Path) -> dict[str, Any]:
        try:
            u = read_nominal(out).get("u")
        except (OSError, ValueError):
            u = None
        doc = {"problem": config.spec.identity(), "optimum_u": u, "tolerances": dict(config.tolerances),
               "distribution": config.distribution, "n_samples": config.n_samples, "seed": config.seed}
        if label != "nominal":
            doc.update(n_crn=config.n_crn, maxiter=config.maxiter, alpha=self._alpha(config, label))
        return doc

    def _alpha(self, config: RobustnessConfig, label: str) -> float:
        for a in config.alphas:
            if config.label(a) == label:
                return a
        raise KeyError(label)

    def run_point(self, config: RobustnessConfig, label: str, point_dir: Path, out: Path, *, progress: bool,
                  fsync: bool, callback: Callable | None) -> dict[str, Any]:
        problem = config.spec.build()
        cols = problem.space.columns
        u0 = read_nominal(out)["u"]
        t0 = time.perf_counter()
        mc_deltas = perturbations(config.tolerances, cols, config.n_samples, config.seed + 1, config.distribution)
        result: dict[str, Any] = {}
        u = u0
        if label != "nominal":
            alpha = self._alpha(config, label)
            crn = perturbations(config.tolerances, cols, config.n_crn, config.seed, config.distribution)
            result["robust"] = robust_optimum(problem, u0, crn, alpha, config.maxiter)
            u = result["robust"]["u"]
            result["alpha"] = alpha
        mc = monte_carlo(problem, u, mc_deltas)
        samples = mc.pop("samples")
        np.savez_compressed(point_dir / "samples.npz", **samples)
        summary = design_summary(problem, u)
        return {**result, "monte_carlo": mc, **summary, "objective": summary["outputs"]["p_star_w_per_g"],
                "n_evaluations": int(mc["n"] + result.get("robust", {}).get("evaluations", 0) * (config.n_crn + 1)),
                "seconds": time.perf_counter() - t0}

    def report(self, config: RobustnessConfig, out: Path, points: Mapping[str, dict[str, Any]]) -> dict[str, Path]:
        from wingbo.jobs.grid.config import run_dir_for
        from wingbo.jobs.studies.figures import plot_robustness
        from wingbo.plots import save_figure

        files: dict[str, Path] = {}
        nom = read_nominal(out)
        tol = ", ".join(f"{k} ± {v:g}" for k, v in config.tolerances.items() if v)
        lines = ["# Robustness: the optimum under design tolerances", "",
                 f"Problem: {', '.join(f'{k} = {v}' for k, v in config.problem.items()) or 'the paper problem'}; "
                 f"nominal optimum: {nom['source']}. Tolerances ({config.distribution}): {tol}. Monte Carlo: "
                 f"{config.n_samples} samples (seed {config.seed + 1}); the robust optima hold the chance constraint "
                 f"on {config.n_crn} common random numbers (seed {config.seed}).", "",
                 "| design | P* nominal [W/g] | P* mean | P* p5 | P* p95 | lift margin mean | margin p5 | margin p95 "
                 "| P(lift < mg) [95 % CI] | P* vs nominal |",
                 "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
        rows, samples = [], {}
        p0 = points.get("nominal", {}).get("objective")
        for label in self.points(config):
            p = points.get(label)
            if p is None:
                continue
            mc = p["monte_carlo"]
            name = "nominal optimum" if label == "nominal" else f"robust, α = {p['alpha']:g}"
            rel = f"{100 * (p['objective'] / p0 - 1):+.2f} %" if p0 else "–"
            lines.append(f"| {name} | {p['objective']:.6g} | {mc['p_star_mean']:.6g} | {mc['p_star_p5']:.6g} | "
                         f"{mc['p_star_p95']:.6g} | {100 * mc['margin_mean']:+.2f} % | {100 * mc['margin_p5']:+.2f} % | "
                         f"{100 * mc['margin_p95']:+.2f} % | {mc['p_lift_short']:.3f} [{mc['p_lift_short_low']:.3f}, "
                         f"{mc['p_lift_short_high']:.3f}] | {rel} |")
            rows.append({"label": label, "p_star": p["objective"], **mc, **{c: p["design"][c] for c in p["design"]}})
            try:
                z = np.load(run_dir_for(out, label, config.seed) / "samples.npz")
                samples[name] = {"p_star": z["p_star"], "slack_lift": z["slack_lift"]}
            except OSError:
                pass
        lines.append("")
        for label in self.points(config)[1:]:
            p = points.get(label)
            if p is not None:
                r = p["robust"]
                lines.append(f"- {label}: SLSQP {r['message']} after {r['evaluations']} evaluations; on the common "
                             f"random numbers P(lift < mg) = {r['p_lift_short_crn']:.4f} (at most {r['k_allowed']} of "
                             f"{r['n_crn']} allowed); design " + ", ".join(f"{k} {v:.4g}" for k, v in p["design"].items()))
        pd.DataFrame(rows).to_csv(out / "robustness.csv", index=False)
        files["table"] = out / "robustness.csv"
        if samples:
            files["figure"] = save_figure(plot_robustness(samples), out / "robustness")[0]
            lines += ["", "Figure: `robustness.png` / `.svg`.", ""]
        atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
        files["report"] = out / "report.md"
        return files
