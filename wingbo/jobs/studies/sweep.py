"""The mass sweep and the twist study: the optimal wing against body mass.

``mass-sweep``: at every body mass of ``masses_g`` (2 g to 100 g, log-spaced, by default with
the suite's 10 g and 60 g), the minimum P* on the scaling-law box of that mass, found by
bo-grad (through the runner until it declares convergence, ``budget`` evaluations at most)
and confirmed by the reference optimiser (multi-start SLSQP); the report tables P*, the
design, Re and the active bounds and constraints per mass, fits ``P* = c m^k`` with a 95 % interval on ``k``, and compares the
10 g and 60 g points with the package's stored optima (hover-10g, hover-60g).

``twist``: the same at each mass for the twisted wing and for the flat one
(``HoverSpec(flat_wing=True)``: theta_tip = theta_root, 7 variables); the report gives the
power the twist saves, ``1 - P*_twisted / P*_flat`` in %.

One point per (mass, wing): ``m010.000g`` (twisted), ``m010.000g-flat``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Mapping

import pandas as pd

from wingbo._util.atomic_files import atomic_write_text
from wingbo.jobs.studies.base import Study
from wingbo.jobs.studies.config import (check_masses, check_problem, config_from_doc, default_masses, mass_label,
                                        positive_int, problem_spec)
from wingbo.jobs.studies.optimum import optimise, stored_suite_optimum
from wingbo.jobs.studies.stats import fit_power_law

__all__ = ["MassSweepConfig", "TwistConfig", "MassSweepStudy", "TwistStudy", "sweep_table"]


@dataclass(frozen=True)
class MassSweepConfig:
    """A mass sweep (module docstring).

    masses_g: body masses [g]; problem: ``HoverSpec`` fields other than the mass (default the
    scaling-law box); method, budget: the optimiser and its evaluations per mass at most;
    converged: end each run when the optimiser declares convergence (``wingbo.termination.Converged``;
    bo-grad: its polish ended at a KKT point and the trust region around it collapsed without
    improvement), so that ``budget`` is a cap rather than the length of every run; n_sobol,
    n_starts: the reference optimiser's Sobol scan and SLSQP chains; agreement: the largest
    relative difference between the two optima the report calls a confirmation; seed: every run's.

    Why a cap with convergence and not a fixed count: how many evaluations bo-grad's polish
    needs varies with the mass (about 30 where the optimum sits in the corner of the box, more
    than 100 where its chain follows the lift constraint a long way), and a fixed count that
    stops a chain on its way reports a point of the path, not the optimiser's optimum.
    """

    study: ClassVar[str] = "mass-sweep"
    wings: ClassVar[tuple[str, ...]] = ("twisted",)

    masses_g: tuple[float, ...] = field(default_factory=default_masses)
    problem: Mapping[str, Any] = field(default_factory=lambda: {"space": "scaling-law"})
    method: str = "bo-grad"
    budget: int = 300
    converged: bool = True
    n_sobol: int = 512
    n_starts: int = 8
    agreement: float = 1e-4
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "masses_g", check_masses(self.masses_g))
        object.__setattr__(self, "problem", check_problem(self.problem, no_mass=True))
        if "flat_wing" in self.problem:
            raise ValueError("problem: flat_wing is set by the study (the twist study runs both wings)")
        for name in ("budget", "n_sobol", "n_starts"):
            positive_int(name, getattr(self, name))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        if not isinstance(self.converged, bool):
            raise ValueError(f"converged must be true or false, got {self.converged!r}")
        if not isinstance(self.agreement, (int, float)) or not self.agreement > 0:
            raise ValueError(f"agreement must be a number > 0, got {self.agreement!r}")
        from wingbo.optim.registry import METHODS

        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; choose from {', '.join(METHODS)}")

    def to_dict(self) -> dict[str, Any]:
        return {"study": self.study, "masses_g": list(self.masses_g), "problem": dict(self.problem),
                "method": self.method, "budget": self.budget, "converged": self.converged, "n_sobol": self.n_sobol,
                "n_starts": self.n_starts,
                "agreement": self.agreement, "seed": self.seed}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], source: str = "config"):
        return config_from_doc(cls, doc, source)

    def point(self, label: str) -> tuple[float, bool]:
        """``(mass_g, flat_wing)`` of a point label."""
        for m in self.masses_g:
            for wing in self.wings:
                if mass_label(m, "flat" if wing == "flat" else "") == label:
                    return m, wing == "flat"
        raise KeyError(label)


@dataclass(frozen=True)
class TwistConfig(MassSweepConfig):
    """The twist study: a mass sweep of the twisted and the flat wing (same fields)."""

    study: ClassVar[str] = "twist"
    wings: ClassVar[tuple[str, ...]] = ("twisted", "flat")


class MassSweepStudy(Study):
    name = "mass-sweep"
    config_cls = MassSweepConfig

    def points(self, config: MassSweepConfig) -> list[str]:
        return [mass_label(m, "flat" if w == "flat" else "") for m in config.masses_g for w in config.wings]

    def point_config(self, config: MassSweepConfig, label: str, out: Path) -> dict[str, Any]:
        m, flat = config.point(label)
        doc = {"problem": problem_spec(config.problem, mass_g=m, flat_wing=flat).identity(), "method": config.method,
               "budget": config.budget, "n_sobol": config.n_sobol, "n_starts": config.n_starts, "seed": config.seed}
        if config.converged:  # a point of a fixed-count run keeps the settings it was computed with
            doc["converged"] = True
        return doc

    def run_point(self, config: MassSweepConfig, label: str, point_dir: Path, out: Path, *, progress: bool,
                  fsync: bool, callback: Callable | None) -> dict[str, Any]:
        m, flat = config.point(label)
        spec = problem_spec(config.problem, mass_g=m, flat_wing=flat)
        return optimise(spec, point_dir, config.method, config.budget, config.seed, config.n_sobol,
                        config.n_starts, fsync=fsync, callback=callback, converged=config.converged)

    def report(self, config: MassSweepConfig, out: Path, points: Mapping[str, dict[str, Any]]) -> dict[str, Path]:
        table = sweep_table(config, points, "twisted")
        files: dict[str, Path] = {}
        table.to_csv(out / "mass_sweep.csv", index=False)
        files["table"] = out / "mass_sweep.csv"
        fit = fit_power_law(table["mass_g"], table["p_star"]) if len(table) >= 3 else None
        regime = table[lift_only(table)]
        fit_lift = fit_power_law(regime["mass_g"], regime["p_star"]) if 3 <= len(regime) < len(table) else None
        from wingbo.jobs.studies.figures import plot_mass_sweep
        from wingbo.plots import save_figure

        if len(table):
            fig = plot_mass_sweep(table, fit_lift or fit, config.problem.get("sigma", 0.2))
            files["figure"] = save_figure(fig, out / "mass_sweep")[0]
        atomic_write_text(out / "report.md", mass_sweep_markdown(config, table, fit, fit_lift))
        files["report"] = out / "report.md"
        return files


class TwistStudy(MassSweepStudy):
    name = "twist"
    config_cls = TwistConfig

    def report(self, config: TwistConfig, out: Path, points: Mapping[str, dict[str, Any]]) -> dict[str, Path]:
        tw, fl = sweep_table(config, points, "twisted"), sweep_table(config, points, "flat")
        both = tw.merge(fl, on="mass_g", suffixes=("", "_flat"))
        both["saved_pct"] = 100.0 * (1.0 - both["p_star"] / both["p_star_flat"])
        both["twist_deg"] = both["theta_tip_deg"] - both["theta_root_deg"]
        files: dict[str, Path] = {}
        both.to_csv(out / "twist.csv", index=False)
        files["table"] = out / "twist.csv"
        from wingbo.jobs.studies.figures import plot_twist
        from wingbo.plots import save_figure

        if len(both):
            files["figure"] = save_figure(plot_twist(both), out / "twist")[0]
        atomic_write_text(out / "report.md", twist_markdown(config, both))
        files["report"] = out / "report.md"
        return files


# ---------------------------------------------------------------------------------------- tables
_DESIGN = ("r0_mm", "L_mm", "C_R_mm", "f_hz", "phi_m_deg", "theta_root_deg", "theta_tip_deg", "c_theta")


def _number(v) -> float:
    """A value of a point file as a float: wingbo's JSON stores +-inf as "inf" / "-inf" and NaN as
    null (``wingbo._util.jsonio``)."""
    return math.nan if v is None else float(v)


def sweep_table(config: MassSweepConfig, points: Mapping[str, dict[str, Any]], wing: str) -> pd.DataFrame:
    """One row per finished mass of ``wing`` (``twisted`` | ``flat``): P*, both optimisers' values,
    the design, the outputs, the active set and the box's L and C_R bounds."""
    rows = []
    for m in config.masses_g:
        p = points.get(mass_label(m, "flat" if wing == "flat" else ""))
        if p is None:
            continue
        o = p["outputs"]
        box = p["box"]
        stored = stored_suite_optimum(problem_spec(config.problem, mass_g=m, flat_wing=wing == "flat"))
        rows.append({
            "mass_g": m, "p_star": _number(p["objective"]), "optimiser_p_star": _number(p["optimiser"]["objective"]),
            "reference_p_star": _number(p["reference"]["objective"]),
            "relative_difference": _number(p["relative_difference"]),
            "best_by": p["best_by"], **{c: p["design"][c] for c in _DESIGN},
            "reynolds": o["reynolds"], "lift_total_g": o["lift_total_g"], "power_w": o["power_w"],
            "aspect_ratio": o["aspect_ratio"], "wing_mass_g": o["wing_mass_g"],
            "slack_lift": o["slack_lift"], "slack_re": o["slack_re"],
            "active_constraints": ",".join(p["active_constraints"]),
            "active_bounds": ",".join(f"{k}:{v}" for k, v in p["active_bounds"].items()),
            "L_low": box["L_mm"][0], "L_high": box["L_mm"][1], "C_R_low": box["C_R_mm"][0],
            "C_R_high": box["C_R_mm"][1],
            "stored_name": stored[0] if stored else "", "stored_p_star": stored[1] if stored else math.nan,
            "n_evaluations": p["optimiser"]["n_evaluations"], "reference_evaluations": p["reference"]["n_evaluations"],
            "converged": str(p["optimiser"].get("stop_reason") or "").startswith("converged"),
        })
    return pd.DataFrame(rows)


def _budget_text(config: MassSweepConfig) -> str:
    if config.converged:
        return f"until it declares convergence ({config.budget} evaluations at most)"
    return f"with {config.budget} evaluations"


def _g(v: float, digits: int = 5) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}g}"


def _bounds_short(s: str) -> str:
    short = {"r0_mm": "r0", "L_mm": "L", "C_R_mm": "C_R", "f_hz": "f", "phi_m_deg": "phi_m",
             "theta_root_deg": "th_r", "theta_tip_deg": "th_t", "c_theta": "C_th"}
    parts = [p.split(":") for p in s.split(",") if p]
    return " ".join(f"{short.get(k, k)}{'↑' if v == 'upper' else '↓'}" for k, v in parts) or "–"


def lift_only(t: pd.DataFrame) -> pd.Series:
    """The masses whose optimum flaps (phi_m > 0) with lift the only active constraint: the regime
    where the scaling law alone shapes the wing."""
    return (t["active_constraints"] == "lift") & (t["phi_m_deg"] > 1e-6)


def _fit_line(name: str, fit) -> str:
    return (f"**{name}** P* = {fit.c:.4g} m^k W/g (m in g): **k = {fit.k:.4f}**, {100 * fit.level:.0f} % interval "
            f"[{fit.k_low:.4f}, {fit.k_high:.4f}] (log-log least squares over {fit.n} masses, t with {fit.n - 2} "
            f"degrees of freedom; R² = {fit.r2:.4f}).")


def mass_sweep_markdown(config: MassSweepConfig, t: pd.DataFrame, fit, fit_lift=None) -> str:
    lines = [f"# Mass sweep: minimum P* against body mass ({len(t)} of {len(config.masses_g)} masses)", ""]
    box = ", ".join(f"{k} = {v}" for k, v in config.problem.items())
    lines += [f"Problem: {box}; at each mass {config.method} {_budget_text(config)} (seed {config.seed}), "
              f"confirmed by the reference optimiser (multi-start SLSQP, {config.n_sobol} Sobol points, "
              f"{config.n_starts} chains). P* is the better of the two.", ""]
    if config.converged and len(t):
        n = t["n_evaluations"]
        capped = int((~t["converged"]).sum())
        lines += [f"{config.method} declared convergence after {int(n.min())} to {int(n.max())} evaluations "
                  f"(median {int(n.median())}, {int(n.sum())} in all)"
                  + (f"; {capped} of {len(t)} runs reached the cap of {config.budget} first." if capped else
                     "; no run reached the cap.") , ""]
    if fit is not None:
        lines += [_fit_line("Power law, every mass:", fit), ""]
    if fit_lift is not None:
        lo, hi = t[lift_only(t)]["mass_g"].agg(["min", "max"])
        lines += [_fit_line(f"Power law where lift is the only active constraint ({lo:g} g to {hi:g} g):", fit_lift),
                  ""]
    if len(t):
        rel = t["relative_difference"].abs()
        ok = int((rel <= config.agreement).sum())
        lines += [f"**{config.method} against the reference optimiser**: {ok} of {len(t)} masses within "
                  f"{100 * config.agreement:g} % (largest |difference| {100 * rel.max():.2g} %).", ""]
        st = t[t["stored_name"] != ""]
        for _, r in st.iterrows():
            lines.append(f"- {r['mass_g']:g} g against the stored optimum of `{r['stored_name']}` "
                         f"({r['stored_p_star']:.8g} W/g): {100 * (r['p_star'] / r['stored_p_star'] - 1):+.2g} % "
                         f"({config.method}'s own optimum "
                         f"{100 * (r['optimiser_p_star'] / r['stored_p_star'] - 1):+.2g} %)")
        if len(st):
            lines.append("")
        lines += ["| m [g] | P* [W/g] | rel. diff | evals | r0 | L [mm] | C_R [mm] | f [Hz] | φ_m | θ_r | θ_t | C_θ | Re "
                  "| active constraints | bounds at |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|"]
        for _, r in t.iterrows():
            lines.append(f"| {r['mass_g']:g} | {r['p_star']:.6g} | {r['relative_difference']:+.1e} | "
                         f"{r['n_evaluations']} | "
                         f"{r['r0_mm']:.4g} | {r['L_mm']:.4g} | {r['C_R_mm']:.4g} | {r['f_hz']:.4g} | "
                         f"{r['phi_m_deg']:.4g} | {r['theta_root_deg']:.4g} | {r['theta_tip_deg']:.4g} | "
                         f"{r['c_theta']:.3g} | {r['reynolds']:.0f} | {r['active_constraints'] or '–'} | "
                         f"{_bounds_short(r['active_bounds'])} |")
        lines += ["", "rel. diff: the optimiser's P* over the reference optimiser's, minus 1; evals: the optimiser's "
                  "evaluations. ↑ / ↓: the variable "
                  "is at its upper / lower bound (within 1e-6 of the unit cube).", ""]
        flat = t[t["phi_m_deg"] <= 1e-6]
        if len(flat):
            lines += [f"At {', '.join(f'{m:g}' for m in flat['mass_g'])} g the optimum does not flap (φ_m = 0, Re = 0): "
                      "with Re <= Re_max binding, pitching alone (at f of "
                      f"{flat['f_hz'].min():.3g} to {flat['f_hz'].max():.3g} Hz) costs less power than any flapping "
                      "wing of the box in the quasi-steady model, which credits a pitching plate with lift. Read "
                      "these points as the limit of the model and of the box, not as a design.", ""]
        bad = t[t["relative_difference"].abs() > config.agreement]
        if len(bad):
            lines += [f"Where {config.method} missed the reference optimum by more than {100 * config.agreement:g} % "
                      f"({', '.join(f'{m:g} g' for m in bad['mass_g'])}), its run ended elsewhere (in another "
                      "basin, or on its way at the cap); the reported P* is the better of the two.", ""]
        re_on = t[t["active_constraints"].str.contains("reynolds")]
        if len(re_on):
            lines.append(f"Re = Re_max is active from {re_on['mass_g'].min():g} g "
                         f"({len(re_on)} of {len(t)} masses).")
        else:
            lines.append("Re = Re_max is not active at any mass.")
        lines.append("")
    lines += ["Figure: `mass_sweep.png` / `.svg`.", ""]
    return "\n".join(lines)


def twist_markdown(config: TwistConfig, t: pd.DataFrame) -> str:
    lines = [f"# Twist: the twisted wing against the flat one ({len(t)} of {len(config.masses_g)} masses)", "",
             f"At each mass the optimum of the twisted wing (8 variables) and of the flat wing (θ_tip = θ_root, "
             f"7 variables), each by {config.method} {_budget_text(config)}, confirmed by the reference "
             f"optimiser. Saved: 1 - P*_twisted / P*_flat.", ""]
    if len(t):
        agree = [f"{int((t[c].abs() <= config.agreement).sum())} of {len(t)} ({w})"
                 for c, w in (("relative_difference", "twisted"), ("relative_difference_flat", "flat"))]
        lines += [f"Power saved by the twist: median {t['saved_pct'].median():.3g} %, from "
                  f"{t['saved_pct'].min():.3g} % to {t['saved_pct'].max():.3g} %.", "",
                  f"{config.method} within {100 * config.agreement:g} % of the reference optimiser: "
                  f"{' and '.join(agree)} masses; the table uses the better of the two.", "",
                  "| m [g] | P* twisted [W/g] | P* flat [W/g] | saved [%] | θ_r, θ_t twisted [deg] | θ flat [deg] |",
                  "|---:|---:|---:|---:|---:|---:|"]
        for _, r in t.iterrows():
            lines.append(f"| {r['mass_g']:g} | {r['p_star']:.6g} | {r['p_star_flat']:.6g} | {r['saved_pct']:.3g} | "
                         f"{r['theta_root_deg']:.3g}, {r['theta_tip_deg']:.3g} | {r['theta_root_deg_flat']:.3g} |")
        lines.append("")
    lines += ["Figure: `twist.png` / `.svg`.", ""]
    return "\n".join(lines)
