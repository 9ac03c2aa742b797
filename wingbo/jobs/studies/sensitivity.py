"""The sensitivity study: which design variables matter for lift, power and P*.

Three views, side by side:

* **global, Sobol** (SALib): first-order and total indices of each output to the 8 variables,
  from ``replicates`` independently scrambled Saltelli samples (``SALib.sample.sobol``,
  ``n_base (d + 2)`` evaluations each on the batched evaluator) and SALib's first-order
  (Saltelli 2010) and total (Jansen) estimators; each index is the mean over the replicates and
  its 95 % interval the Student-t interval of that mean; over the whole box and over a
  neighbourhood of the optimum (each variable within ``radius`` of its box span around the
  optimum, cut to the box). Every index is cross-checked against an independent estimate from
  ``replicates`` samples of ``2 n_base`` (seeds of their own), and the totals against FAST
  (``SALib.analyze.fast``, ``n_fast d`` evaluations), a second opinion with a bias of its own.
* **local, gradients**: elasticities ``d ln y / d ln x_j`` at the optimum by autograd through
  the model (display units; 0 for a variable whose value is 0).
* **one at a time**: the paper's study (0.8x .. 1.2x of each variable, ``wingbo reproduce``'s
  ``sensitivity``) at the optimum.

Outputs: ``lift_g`` (one wing's mean vertical force), ``power_w`` (its mean mechanical power),
``p_star`` (P* = power / mass: at a fixed mass its indices equal the power's) and
``penalized`` (the paper's penalised objective F, P51, where the constraints enter).
Points: ``box-sobol``, ``box-check``, ``box-fast``, ``optimum-sobol``, ``optimum-check``,
``optimum-fast``, ``local``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Mapping

import numpy as np
import pandas as pd
import torch

from wingbo._util.atomic_files import atomic_write_text
from wingbo.jobs.studies.base import Study, require_salib
from wingbo.jobs.studies.config import check_problem, config_from_doc, positive_int, problem_spec
from wingbo.jobs.studies.nominal import check_design, nominal_optimum, read_nominal

__all__ = ["SensitivityConfig", "SensitivityStudy", "OUTPUTS", "sobol_indices", "fast_indices", "elasticities",
           "region_bounds", "replicate_seeds", "agreement"]

OUTPUTS = ("lift_g", "power_w", "p_star", "penalized")
_SYMBOL = {"lift_g": "lift", "power_w": "power", "p_star": "P*", "penalized": "F (penalised)"}


@dataclass(frozen=True)
class SensitivityConfig:
    """The sensitivity study (module docstring). problem: ``HoverSpec`` fields (default: the
    paper's problem); design: the optimum (``"auto"``: the stored one, or found);
    n_base: Saltelli's N per replicate; replicates: independently scrambled Saltelli samples
    (``sobol_indices``: with R > 1 the half-widths come from their spread, with 1 from SALib's
    bootstrap); the cross-check is ``replicates`` more samples of ``2 n_base`` with seeds of
    their own; n_fast: FAST's N per variable; radius: the neighbourhood's half-width
    as a fraction of each variable's box span; oat_points: points per one-at-a-time sweep;
    num_resamples: bootstrap resamples (of replicate 0 when R > 1); chunk: designs per batched evaluation;
    sample_resolution: ``HoverSpec`` quadrature fields for the Sobol and FAST samples (default a
    coarse quadrature, 7x cheaper than the default one; {} for the problem's own): the report
    gives the largest relative difference from the problem's resolution on ``check_points``
    of the sample. The optimum, the gradients and the one-at-a-time study use the problem's."""

    study: ClassVar[str] = "sensitivity"

    problem: Mapping[str, Any] = field(default_factory=dict)
    design: Any = "auto"
    n_base: int = 16384
    replicates: int = 16
    n_fast: int = 8192
    radius: float = 0.1
    oat_points: int = 41
    num_resamples: int = 100
    chunk: int = 4096
    sample_resolution: Mapping[str, Any] = field(default_factory=lambda: {"n_span": 4, "n_time": 8})
    check_points: int = 512
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "problem", check_problem(self.problem))
        if not isinstance(self.sample_resolution, Mapping) or set(self.sample_resolution) - {"scheme", "n_span",
                                                                                              "n_time", "n_fine"}:
            raise ValueError("sample_resolution takes the quadrature fields scheme, n_span, n_time, n_fine; got "
                             f"{self.sample_resolution!r}")
        object.__setattr__(self, "sample_resolution", dict(self.sample_resolution))
        problem_spec(self.problem, **self.sample_resolution)  # its own checks
        if self.problem.get("flat_wing"):
            raise ValueError("problem: the sensitivity study is for the 8 variables (flat_wing off)")
        object.__setattr__(self, "design", check_design(self.design))
        for name in ("n_base", "replicates", "n_fast", "oat_points", "chunk", "check_points"):
            positive_int(name, getattr(self, name))
        if isinstance(self.num_resamples, bool) or not isinstance(self.num_resamples, int) or self.num_resamples < 0 \
                or (self.replicates == 1 and self.num_resamples < 2):
            raise ValueError("num_resamples must be an integer >= 2 (>= 0 with replicates > 1: 0 skips the "
                             f"bootstrap), got {self.num_resamples!r}")
        if self.n_base & (self.n_base - 1):
            raise ValueError(f"n_base must be a power of 2 (Sobol points), got {self.n_base}")
        if self.n_fast <= 64:
            raise ValueError(f"n_fast must be > 64 (4 M^2 with M = 4), got {self.n_fast}")
        if not isinstance(self.radius, (int, float)) or not 0 < self.radius <= 1:
            raise ValueError(f"radius must be in (0, 1], got {self.radius!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"study": self.study, "problem": dict(self.problem),
                "design": self.design if isinstance(self.design, str) else list(self.design),
                "n_base": self.n_base, "replicates": self.replicates, "n_fast": self.n_fast, "radius": self.radius,
                "oat_points": self.oat_points,
                "num_resamples": self.num_resamples, "chunk": self.chunk,
                "sample_resolution": dict(self.sample_resolution), "check_points": self.check_points, "seed": self.seed}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], source: str = "config"):
        return config_from_doc(cls, doc, source)

    @property
    def spec(self):
        return problem_spec(self.problem)

    @property
    def sample_spec(self):
        return problem_spec(self.problem, **self.sample_resolution)


# ---------------------------------------------------------------------------------------- the estimators
def _salib_problem(names, bounds: np.ndarray) -> dict[str, Any]:
    return {"num_vars": len(names), "names": list(names), "bounds": [[float(lo), float(hi)] for lo, hi in bounds]}


def replicate_seeds(seed: int, stream: int, n: int) -> list[int]:
    """``n`` independent seeds for the scrambles of stream ``stream`` (0: the indices' samples,
    1: the cross-check's) of ``seed`` (``numpy.random.SeedSequence``)."""
    return [int(v) for v in np.random.SeedSequence([seed, stream]).generate_state(n)]


def _sobol_estimates(prob: Mapping[str, Any], y: np.ndarray, n_base: int) -> tuple[np.ndarray, np.ndarray]:
    """SALib's first-order (Saltelli 2010) and total (Jansen) estimators of one Saltelli sample's
    outputs ``y`` (``n_base (d + 2)``), normalised as ``SALib.analyze.sobol.analyze`` does: ``(S1, ST)``."""
    from SALib.analyze.sobol import first_order, separate_output_values, total_order

    d = prob["num_vars"]
    y = (y - y.mean()) / y.std()
    A, B, AB, _ = separate_output_values(y, d, n_base, False)
    return (np.array([first_order(A, AB[:, j], B) for j in range(d)]),
            np.array([total_order(A, AB[:, j], B) for j in range(d)]))


def sobol_indices(fn: Callable[[np.ndarray], Mapping[str, np.ndarray]], names, bounds: np.ndarray, n_base: int,
                  seed: int, num_resamples: int = 100, replicates: int = 1, stream: int = 0
                  ) -> tuple[pd.DataFrame, int]:
    """Sobol first-order and total indices of every output of ``fn`` (``n x d`` points in
    ``bounds`` (``d x 2``) -> ``{output: n}``) from ``replicates`` independently scrambled
    Saltelli samples (``SALib.sample.sobol``) of ``n_base (d + 2)`` points each.

    One replicate: SALib's estimates and its bootstrap 95 % half-widths (``num_resamples``).
    R > 1 replicates (randomised quasi-Monte Carlo): the index is the mean of the R estimates and
    its 95 % half-width ``t(0.975, R - 1) s / sqrt(R)``, s the estimates' standard deviation; the
    bootstrap of replicate 0 (``num_resamples``; 0 skips it) is kept beside it as ``*_boot``. The
    bootstrap resamples the points of one sample as if they were independent, so it measures the
    error of plain Monte Carlo; the spread of independent scrambles measures the error of the
    scrambled Sobol points in use, which is smaller for a smooth model.

    Returns (rows ``output, variable, S1, S1_conf, ST, ST_conf`` (+ ``S1_boot``, ``ST_boot``
    and ``S1_rep``, ``ST_rep``, the 95 % half-width of one replicate's estimate, 1.96 s, when
    R > 1), the number of evaluations)."""
    require_salib()
    from scipy import stats
    from SALib.analyze import sobol as sobol_analyze
    from SALib.sample import sobol as sobol_sample

    prob = _salib_problem(names, bounds)
    est: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    boot: dict[str, Any] = {}
    n_eval = 0
    # one sample of stream 0 is SALib's sample of ``seed`` itself
    seeds = [seed] if replicates == 1 and stream == 0 else replicate_seeds(seed, stream, replicates)
    for r, rseed in enumerate(seeds):
        X = sobol_sample.sample(prob, n_base, calc_second_order=False, scramble=True, seed=rseed)
        n_eval += int(X.shape[0])
        for out, y in fn(X).items():
            y = np.asarray(y, dtype=float)
            if not np.isfinite(y).all():
                raise ValueError(f"{out}: {int((~np.isfinite(y)).sum())} non-finite values in the Sobol sample")
            if r == 0 and num_resamples > 0:
                boot[out] = sobol_analyze.analyze(prob, y, calc_second_order=False, num_resamples=num_resamples,
                                                  conf_level=0.95, seed=rseed)
            est.setdefault(out, []).append(_sobol_estimates(prob, y, n_base))
    rows = []
    t = stats.t.ppf(0.975, replicates - 1) if replicates > 1 else math.nan
    z = stats.norm.ppf(0.975)
    for out, reps in est.items():
        s1 = np.array([e[0] for e in reps])  # R x d
        st = np.array([e[1] for e in reps])
        b = boot.get(out)
        for j, v in enumerate(names):
            if replicates == 1:
                row = {"S1": float(s1[0, j]), "S1_conf": float(b["S1_conf"][j]) if b else math.nan,
                       "ST": float(st[0, j]), "ST_conf": float(b["ST_conf"][j]) if b else math.nan}
            else:
                sd1, sdt = float(s1[:, j].std(ddof=1)), float(st[:, j].std(ddof=1))
                row = {"S1": float(s1[:, j].mean()), "S1_conf": t * sd1 / math.sqrt(replicates),
                       "ST": float(st[:, j].mean()), "ST_conf": t * sdt / math.sqrt(replicates),
                       "S1_boot": float(b["S1_conf"][j]) if b else math.nan,
                       "ST_boot": float(b["ST_conf"][j]) if b else math.nan,
                       "S1_rep": z * sd1, "ST_rep": z * sdt}
            rows.append({"output": out, "variable": v, **row})
    return pd.DataFrame(rows), n_eval


def fast_indices(fn: Callable[[np.ndarray], Mapping[str, np.ndarray]], names, bounds: np.ndarray, n: int,
                 seed: int, num_resamples: int = 100) -> pd.DataFrame:
    """The same as ``sobol_indices`` by extended FAST (``SALib.sample.fast_sampler``, ``n d`` points, M = 4)."""
    require_salib()
    from SALib.analyze import fast as fast_analyze
    from SALib.sample import fast_sampler

    prob = _salib_problem(names, bounds)
    X = fast_sampler.sample(prob, n, M=4, seed=seed)
    Y = fn(X)
    rows = []
    for out, y in Y.items():
        r = fast_analyze.analyze(prob, np.asarray(y, dtype=float), M=4, num_resamples=num_resamples,
                                 conf_level=0.95, seed=seed)
        for j, v in enumerate(names):
            rows.append({"output": out, "variable": v, "S1": float(r["S1"][j]), "S1_conf": float(r["S1_conf"][j]),
                         "ST": float(r["ST"][j]), "ST_conf": float(r["ST_conf"][j])})
    return pd.DataFrame(rows), int(X.shape[0])


def model_outputs(problem, chunk: int) -> Callable[[np.ndarray], dict[str, np.ndarray]]:
    """``X`` (``n x 8`` display units) -> ``{output: n}`` on the batched evaluator, ``chunk`` at a time."""

    def fn(X: np.ndarray) -> dict[str, np.ndarray]:
        parts: dict[str, list[np.ndarray]] = {k: [] for k in OUTPUTS}
        with torch.no_grad():
            for i in range(0, X.shape[0], chunk):
                res = problem.evaluate_designs(torch.as_tensor(X[i:i + chunk], dtype=torch.float64))
                cols = problem.output_columns(res)
                parts["lift_g"].append(cols["lift_g"])
                parts["power_w"].append(cols["power_w"])
                parts["p_star"].append(cols["p_star_w_per_g"])
                parts["penalized"].append(cols["penalized_objective"])
        return {k: np.concatenate(v) for k, v in parts.items()}

    return fn


def region_bounds(problem, x_opt: np.ndarray, region: str, radius: float) -> np.ndarray:
    """``d x 2`` bounds: the box, or the optimum's neighbourhood (``x +- radius span``, cut to the box)."""
    box = problem.space.bounds().numpy().T  # d x 2
    if region == "box":
        return box
    half = radius * (box[:, 1] - box[:, 0])
    return np.stack([np.maximum(box[:, 0], x_opt - half), np.minimum(box[:, 1], x_opt + half)], axis=1)


def elasticities(problem, x_opt: np.ndarray) -> pd.DataFrame:
    """``d ln y / d ln x_j`` of each output at ``x_opt`` (display units) by autograd, and ``dy/dx_j``."""
    x = torch.tensor([list(x_opt)], dtype=torch.float64, requires_grad=True)
    res = problem.evaluate_designs(x)
    outs = {"lift_g": res.ubet.lift, "power_w": res.ubet.power, "p_star": res.p_star}
    rows = []
    for k, (name, y) in enumerate(outs.items()):
        g = torch.autograd.grad(y.sum(), x, retain_graph=k < len(outs) - 1)[0][0].numpy()
        y0 = float(y.detach()[0])
        for j, col in enumerate(problem.space.columns):
            rows.append({"output": name, "variable": col, "derivative": float(g[j]),
                         "elasticity": float(g[j] * x_opt[j] / y0) if y0 else math.nan})
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------------------- the study
class SensitivityStudy(Study):
    name = "sensitivity"
    config_cls = SensitivityConfig
    _POINTS = ("box-sobol", "optimum-sobol", "box-check", "optimum-check", "box-fast", "optimum-fast", "local")

    def points(self, config: SensitivityConfig) -> list[str]:
        return list(self._POINTS)

    def prepare(self, config: SensitivityConfig, out: Path, log: Callable[[str], None]) -> None:
        require_salib()
        nominal_optimum(config.spec, config.design, out, config.seed, log)

    def point_config(self, config: SensitivityConfig, label: str, out: Path) -> dict[str, Any]:
        try:
            u = read_nominal(out).get("u")
        except (OSError, ValueError):
            u = None
        doc = {"problem": config.spec.identity(), "seed": config.seed, "optimum_u": u}
        if label != "local":
            doc.update(sample_problem=config.sample_spec.identity(), check_points=config.check_points)
        if label.endswith("sobol"):
            doc.update(n_base=config.n_base, num_resamples=config.num_resamples)
            if config.replicates > 1:
                doc["replicates"] = config.replicates
        elif label.endswith("check"):
            doc.update(n_base=2 * config.n_base, replicates=config.replicates)
        elif label.endswith("fast"):
            doc.update(n_fast=config.n_fast, num_resamples=config.num_resamples)
        else:
            doc.update(oat_points=config.oat_points)
        if label.startswith("optimum"):
            doc["radius"] = config.radius
        return doc

    def run_point(self, config: SensitivityConfig, label: str, point_dir: Path, out: Path, *, progress: bool,
                  fsync: bool, callback: Callable | None) -> dict[str, Any]:
        problem = config.spec.build()
        nom = read_nominal(out)
        x_opt = np.array([nom["design"][c] for c in problem.space.columns])
        names = problem.space.columns
        t0, c0 = time.perf_counter(), time.process_time()
        if label == "local":
            from wingbo.jobs.reproduce.compute import sensitivity as one_at_a_time

            local = elasticities(problem, x_opt)
            sweeps, summary = one_at_a_time(problem, list(x_opt), config.oat_points)
            return {"local": local.to_dict("records"), "oat": sweeps.to_dict("records"),
                    "oat_summary": summary.drop(columns=["symbol"]).to_dict("records"),
                    "n_evaluations": int(len(sweeps) + 1), "seconds": time.perf_counter() - t0,
                    "cpu_seconds": time.process_time() - c0}
        region, method = label.split("-")
        bounds = region_bounds(problem, x_opt, region, config.radius)
        sample_problem = config.sample_spec.build()
        fn = model_outputs(sample_problem, config.chunk)
        if method == "sobol":
            df, n = sobol_indices(fn, names, bounds, config.n_base, config.seed, config.num_resamples,
                                  config.replicates)
        elif method == "check":  # an independent estimate from samples of twice the size
            df, n = sobol_indices(fn, names, bounds, 2 * config.n_base, config.seed,
                                  config.num_resamples if config.replicates == 1 else 0, config.replicates, stream=1)
        else:
            df, n = fast_indices(fn, names, bounds, config.n_fast, config.seed, config.num_resamples)
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
        # the sample's quadrature against the problem's, on check_points Sobol points of the region
        from wingbo.sampling import sobol

        u = sobol(config.check_points, len(names), seed=config.seed + 1).numpy()
        X = bounds[:, 0] + u * (bounds[:, 1] - bounds[:, 0])
        coarse, fine = fn(X), model_outputs(problem, config.chunk)(X)
        diff = {k: float(np.max(np.abs(coarse[k] / fine[k] - 1.0))) for k in ("lift_g", "power_w")}
        return {"region": region, "method": method, "bounds": bounds.tolist(), "indices": df.to_dict("records"),
                "n_evaluations": n, "seconds": seconds, "cpu_seconds": cpu, "resolution_difference": diff}

    def report(self, config: SensitivityConfig, out: Path, points: Mapping[str, dict[str, Any]]) -> dict[str, Path]:
        from wingbo.jobs.studies.figures import plot_local_sensitivity, plot_sobol
        from wingbo.plots import plot_sensitivity, save_figure

        files: dict[str, Path] = {}
        nom = read_nominal(out)
        lines = ["# Sensitivity: which variables matter", "",
                 f"Problem: {', '.join(f'{k} = {v}' for k, v in config.problem.items()) or 'the paper problem'}; "
                 f"optimum: {nom['source']} (P* = {nom['objective']:.6g} W/g). Indices with 95 % half-widths "
                 f"({_interval_text(config)}). P*'s indices equal the power's (fixed mass).", ""]
        frames = []
        for region in ("box", "optimum"):
            for method in ("sobol", "check", "fast"):
                p = points.get(f"{region}-{method}")
                if p is not None:
                    frames.append(pd.DataFrame(p["indices"]).assign(region=region, method=method,
                                                                   seconds=p["seconds"], n=p["n_evaluations"]))
        if frames:
            allidx = pd.concat(frames, ignore_index=True)
            allidx.to_csv(out / "sobol_indices.csv", index=False)
            files["indices"] = out / "sobol_indices.csv"
        for region, what in (("box", "the whole box"),
                             ("optimum", f"the optimum's neighbourhood (± {config.radius:g} of each box span)")):
            s = points.get(f"{region}-sobol")
            if s is None:
                continue
            df = pd.DataFrame(s["indices"])
            half = max(df["S1_conf"].max(), df["ST_conf"].max())
            rd = s.get("resolution_difference", {})
            res = ", ".join(f"{k} = {v}" for k, v in config.sample_resolution.items()) or "the problem's"
            if config.replicates > 1:
                how = (f"{config.replicates} independently scrambled Saltelli samples of N = {config.n_base} "
                       f"({s['n_evaluations']} evaluations, {_time(s)}); each index is the mean of the "
                       f"{config.replicates} estimates, its 95 % half-width t s / √{config.replicates} from their spread")
            else:
                how = (f"Saltelli sample N = {config.n_base} ({s['n_evaluations']} evaluations, {_time(s)}), "
                       f"SALib's bootstrap half-widths ({config.num_resamples} resamples)")
            lines += [f"## Sobol indices over {what}", "",
                      f"{how}; quadrature {res} (at {config.check_points} points of the region it differs from the "
                      f"problem's by at most {100 * rd.get('lift_g', math.nan):.2g} % in lift and "
                      f"{100 * rd.get('power_w', math.nan):.2g} % in power). **Largest 95 % half-width "
                      f"{half:.4f}.**", ""]
            if config.replicates > 1 and "ST_boot" in df and df["ST_boot"].notna().any():
                boot = max(df["S1_boot"].max(), df["ST_boot"].max())
                rep = max(df["S1_rep"].max(), df["ST_rep"].max())
                lines += [f"One sample of N = {config.n_base} alone: SALib's bootstrap gives a largest half-width of "
                          f"{boot:.4f}, the spread of the scrambles 1.96 s = {rep:.4f} (the bootstrap treats the "
                          "quasi-random points as independent ones).", ""]
            lines += _indices_table(df)
            c = points.get(f"{region}-check")
            if c is not None:
                lines += ["", *cross_check_lines(df, pd.DataFrame(c["indices"]),
                                                 f"an independent estimate from {config.replicates} samples of "
                                                 f"N = {2 * config.n_base} (seeds of its own; {c['n_evaluations']} "
                                                 f"evaluations, {_time(c)})", "check"), ""]
            f = points.get(f"{region}-fast")
            if f is not None:
                lines += ["", *cross_check_lines(df, pd.DataFrame(f["indices"]),
                                                 f"extended FAST (a second opinion with its own bias; N = "
                                                 f"{config.n_fast} per variable, {f['n_evaluations']} evaluations, "
                                                 f"{_time(f)})", "FAST", totals_only=True), ""]
            fig = plot_sobol(df, OUTPUTS, f"Sobol indices over {what}")
            files[f"sobol_{region}"] = save_figure(fig, out / f"sobol_{region}")[0]
            lines += [f"Figure: `sobol_{region}.png`.", ""]
        loc = points.get("local")
        if loc is not None:
            ld = pd.DataFrame(loc["local"])
            lines += ["## Local sensitivities at the optimum (autograd)", "",
                      "| variable | " + " | ".join(f"∂ln {_SYMBOL[o]}/∂ln x" for o in ("lift_g", "power_w", "p_star"))
                      + " |", "|---|---:|---:|---:|"]
            for v in dict.fromkeys(ld["variable"]):
                e = ld[ld["variable"] == v].set_index("output")["elasticity"]
                lines.append(f"| {v} | {e['lift_g']:+.4f} | {e['power_w']:+.4f} | {e['p_star']:+.4f} |")
            ld.to_csv(out / "local_sensitivity.csv", index=False)
            files["local"] = save_figure(plot_local_sensitivity(ld, ["lift_g", "power_w"]),
                                         out / "local_sensitivity")[0]
            sweeps = pd.DataFrame(loc["oat"])
            sweeps.to_csv(out / "one_at_a_time.csv", index=False)
            files["oat"] = save_figure(plot_sensitivity(sweeps), out / "one_at_a_time")[0]
            summ = pd.DataFrame(loc["oat_summary"])
            lines += ["", "## One at a time, 0.8x and 1.2x of each variable (the paper's study)", "",
                      "| variable | lift 0.8x | lift 1.2x | power 0.8x | power 1.2x |", "|---|---:|---:|---:|---:|"]
            for _, r in summ.iterrows():
                hi = {k: (f"{r[f'{k}_change_pct_1.2']:+.2f} %" if math.isfinite(r[f"{k}_change_pct_1.2"]) else
                          f"{r[f'{k}_change_pct_end']:+.2f} % (at {r['scale_end']:.3g}x)") for k in ("lift", "power")}
                lines.append(f"| {r['variable']} | {r['lift_change_pct_0.8']:+.2f} % | {hi['lift']} "
                             f"| {r['power_change_pct_0.8']:+.2f} % | {hi['power']} |")
            lines += ["", "A sweep stops at a variable's physical limit (90 deg), where the value is given.", "",
                      "Figures: `local_sensitivity.png`, `one_at_a_time.png`.", ""]
        atomic_write_text(out / "report.md", "\n".join(lines))
        files["report"] = out / "report.md"
        return files


def _time(point: Mapping[str, Any]) -> str:
    """A point's time: wall and, where recorded, CPU seconds."""
    cpu = point.get("cpu_seconds")
    return f"{point['seconds']:.1f} s" + (f" wall, {cpu:.1f} CPU s" if cpu is not None else "")


def _interval_text(config: SensitivityConfig) -> str:
    if config.replicates > 1:
        return f"Student-t intervals of the mean of {config.replicates} independently scrambled samples"
    return f"SALib's bootstrap, {config.num_resamples} resamples"


def agreement(a: pd.DataFrame, b: pd.DataFrame, index: str) -> pd.DataFrame:
    """Per (output, variable): two estimates of ``index`` (``S1`` | ``ST``), ``|a - b|`` and the
    95 % half-width of the difference of two independent estimates, ``sqrt(h_a^2 + h_b^2)``
    (``combined``); ``agree``: ``|a - b| <= combined``. At the 95 % level about 1 in 20 honest
    pairs disagrees by chance."""
    m = a.merge(b, on=["output", "variable"], suffixes=("", "_b")).set_index(["output", "variable"])
    diff = (m[index] - m[f"{index}_b"]).abs()
    comb = np.sqrt(m[f"{index}_conf"] ** 2 + m[f"{index}_conf_b"] ** 2)
    return pd.DataFrame({"a": m[index], "b": m[f"{index}_b"], "diff": diff, "combined": comb,
                         "agree": diff <= comb, "agree_sum": diff <= m[f"{index}_conf"] + m[f"{index}_conf_b"]})


def cross_check_lines(df: pd.DataFrame, other: pd.DataFrame, what: str, name: str, totals_only: bool = False
                      ) -> list[str]:
    """The report's lines on the agreement of the indices ``df`` with ``other``."""
    parts = []
    for index, label in (("ST", "totals"), ("S1", "first-order indices")):
        if totals_only and index == "S1":
            continue
        g = agreement(df, other, index)
        bad = g[~g["agree"]]
        worst = ", ".join(f"{_SYMBOL[o]}/{v} ({r['a']:.4f} vs {r['b']:.4f})" for (o, v), r in
                          bad.sort_values("diff", ascending=False).head(4).iterrows())
        parts.append(f"{label}: **{int(g['agree'].sum())} of {len(g)}** within the combined 95 % half-width "
                     f"√(h² + h'²) ({int(g['agree_sum'].sum())} within h + h'), largest difference "
                     f"{g['diff'].max():.4f}" + (f"; outside: {worst}" if len(bad) else ""))
    return [f"Cross-check against {what}: " + "; ".join(parts) + "."]


def _indices_table(df: pd.DataFrame) -> list[str]:
    head = "| variable | " + " | ".join(f"S1 {_SYMBOL[o]} | ST {_SYMBOL[o]}" for o in OUTPUTS) + " |"
    lines = [head, "|---|" + "---:|" * (2 * len(OUTPUTS))]
    for v in dict.fromkeys(df["variable"]):
        cells = []
        for o in OUTPUTS:
            r = df[(df["variable"] == v) & (df["output"] == o)].iloc[0]
            cells += [f"{r['S1']:.3f} ± {r['S1_conf']:.3f}", f"{r['ST']:.3f} ± {r['ST_conf']:.3f}"]
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return lines
