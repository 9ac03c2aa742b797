"""The studies' figures, in the style of ``wingbo.plots`` (fonts >= 8 pt at 3.5 / 7 in width,
object-oriented matplotlib, no pyplot). Each function takes the study's table and returns a
``Figure``; save with ``wingbo.plots.save_figure``."""

from __future__ import annotations

from typing import Mapping, Sequence

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from wingbo.plots import COLUMN_WIDTH_IN, PAGE_WIDTH_IN, STYLE, VARIABLE_LABELS

__all__ = ["plot_mass_sweep", "plot_twist", "plot_sobol", "plot_local_sensitivity", "plot_robustness"]


_OUTPUT_TITLES = {"lift_g": "Lift", "power_w": "Power", "p_star": "$P^*$", "penalized": "F (penalised, P51)"}


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _label(ax, text: str) -> None:
    ax.set_title(text, loc="left", fontsize=9)


def _plain_log(ax, axis: str = "x") -> None:
    """A log axis labelled in plain numbers (2, 5, 10, 20, ...), minor ticks unlabelled."""
    from matplotlib.ticker import LogLocator, NullFormatter, StrMethodFormatter

    a = ax.xaxis if axis == "x" else ax.yaxis
    a.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    a.set_major_formatter(StrMethodFormatter("{x:g}"))
    a.set_minor_formatter(NullFormatter())


def plot_mass_sweep(t: pd.DataFrame, fit=None, sigma: float = 0.2) -> Figure:
    """Six panels against body mass (log axis): P* with the fitted power law, f, L and C_R with
    their scaling-law box, Re with Re_max, and the angles. Filled markers: Re = Re_max active."""
    with matplotlib.rc_context(STYLE):
        fig = _figure(PAGE_WIDTH_IN, 4.6)
        axes = fig.subplots(2, 3, sharex=True).ravel()
        m = t["mass_g"].to_numpy()
        re_on = t["active_constraints"].str.contains("reynolds").to_numpy()

        def pts(ax, y, color="tab:blue", label=None):
            ax.plot(m, y, "-", color=color, lw=1.0, label=label)
            ax.plot(m[~re_on], y[~re_on], "o", ms=3.2, mfc="white", color=color)
            ax.plot(m[re_on], y[re_on], "o", ms=3.2, color=color)

        ax = axes[0]
        pts(ax, t["p_star"].to_numpy())
        if fit is not None:
            mm = np.geomspace(m.min(), m.max(), 100)
            ax.plot(mm, fit.predict(mm), "--", color="black", lw=0.9,
                    label=f"$P^* \\propto m^{{{fit.k:.3f}}}$")
            ax.legend(loc="best")
        ax.set_ylabel(r"$P^*$ [W/g]")
        _label(ax, "(a) Minimum power")
        pts(axes[1], t["f_hz"].to_numpy())
        axes[1].set_ylabel("f [Hz]")
        _label(axes[1], "(b) Frequency")
        for ax, col, lo, hi, name in ((axes[2], "L_mm", "L_low", "L_high", "(c) Wing length L"),
                                      (axes[3], "C_R_mm", "C_R_low", "C_R_high", r"(d) Root chord $C_R$")):
            ax.fill_between(m, t[lo], t[hi], color="0.85", lw=0, label=f"scaling-law box (±{sigma:g})")
            pts(ax, t[col].to_numpy())
            ax.set_yscale("log")
            _plain_log(ax, "y")
            ax.set_ylabel(f"{VARIABLE_LABELS[col][0]} [mm]")
            _label(ax, name)
        axes[2].legend(loc="lower right")
        pts(axes[4], t["reynolds"].to_numpy())
        re_max = (t["reynolds"] / (1.0 - t["slack_re"])).median()
        axes[4].axhline(re_max, color="tab:red", lw=0.9, ls=(0, (4, 2)), label=r"$Re_{max}$")
        axes[4].legend(loc="lower right")
        axes[4].set_ylabel("Re")
        _label(axes[4], "(e) Reynolds number")
        ax = axes[5]
        for col, color in (("phi_m_deg", "tab:green"), ("theta_root_deg", "tab:orange"),
                           ("theta_tip_deg", "tab:purple")):
            pts(ax, t[col].to_numpy(), color, VARIABLE_LABELS[col][0])
        ax.set_ylabel("angle [deg]")
        ax.legend(loc="best", fontsize=7)
        _label(ax, "(f) Amplitudes")
        for ax in axes:
            ax.set_xscale("log")
            _plain_log(ax, "x")
        for ax in axes[3:]:
            ax.set_xlabel("body mass m [g]")
        return fig


def plot_twist(t: pd.DataFrame) -> Figure:
    """P* of the twisted and flat optimum against mass, and the power the twist saves [%]."""
    with matplotlib.rc_context(STYLE):
        fig = _figure(PAGE_WIDTH_IN, 2.8)
        a, b = fig.subplots(1, 2, sharex=True)
        m = t["mass_g"].to_numpy()
        a.plot(m, t["p_star"], "o-", ms=3, label="twisted (8 variables)")
        a.plot(m, t["p_star_flat"], "s--", ms=3, mfc="white", label=r"flat, $\theta_t = \theta_r$ (7)")
        a.set_ylabel(r"$P^*$ [W/g]")
        a.legend(loc="best")
        _label(a, "(a) Minimum power")
        b.plot(m, t["saved_pct"], "o-", color="tab:green", ms=3)
        b.axhline(0.0, color="0.4", lw=0.6)
        b.set_ylabel(r"saved by twist, $1 - P^*_{tw}/P^*_{flat}$ [%]")
        _label(b, "(b) Power saved by twist")
        for ax in (a, b):
            ax.set_xscale("log")
            _plain_log(ax, "x")
            ax.set_xlabel("body mass m [g]")
        return fig


def plot_sobol(indices: pd.DataFrame, outputs: Sequence[str], title: str) -> Figure:
    """First-order and total Sobol indices with their 95 % intervals, one panel per output.

    indices: rows ``variable, output, S1, S1_conf, ST, ST_conf``."""
    with matplotlib.rc_context(STYLE):
        fig = _figure(PAGE_WIDTH_IN, 2.6)
        axes = np.atleast_1d(fig.subplots(1, len(outputs), sharey=True))
        for ax, out in zip(axes, outputs):
            d = indices[indices["output"] == out]
            y = np.arange(len(d))
            ax.barh(y - 0.2, d["S1"], 0.4, xerr=d["S1_conf"], color="tab:blue", label="first order $S_1$",
                    error_kw={"lw": 0.8, "capsize": 1.5})
            ax.barh(y + 0.2, d["ST"], 0.4, xerr=d["ST_conf"], color="tab:orange", label="total $S_T$",
                    error_kw={"lw": 0.8, "capsize": 1.5})
            ax.set_yticks(y, [VARIABLE_LABELS.get(v, (v, ""))[0] for v in d["variable"]])
            ax.invert_yaxis()
            ax.set_xlim(0, 1.02)
            ax.set_xlabel("index")
            _label(ax, _OUTPUT_TITLES.get(out, out))
        axes[0].legend(loc="lower right", fontsize=7)
        fig.suptitle(title, fontsize=9)
        return fig


def plot_local_sensitivity(local: pd.DataFrame, outputs: Sequence[str]) -> Figure:
    """Elasticities ``d ln y / d ln x`` at the optimum, one group of bars per variable."""
    with matplotlib.rc_context(STYLE):
        fig = _figure(COLUMN_WIDTH_IN * 1.4, 2.8)
        ax = fig.subplots()
        variables = list(dict.fromkeys(local["variable"]))
        y = np.arange(len(variables))
        w = 0.8 / len(outputs)
        for i, out in enumerate(outputs):
            d = local[local["output"] == out].set_index("variable").loc[variables]
            ax.barh(y - 0.4 + w * (i + 0.5), d["elasticity"], w, label=_OUTPUT_TITLES.get(out, out))
        ax.set_yticks(y, [VARIABLE_LABELS.get(v, (v, ""))[0] for v in variables])
        ax.invert_yaxis()
        ax.axvline(0.0, color="0.4", lw=0.6)
        ax.set_xlabel(r"elasticity $\partial \ln y / \partial \ln x$ at the optimum")
        ax.legend(loc="best", fontsize=7)
        return fig


def plot_robustness(samples: Mapping[str, Mapping[str, np.ndarray]], weight_margin: bool = True) -> Figure:
    """Histograms of P* and of the lift margin (2F/(mg) - 1) under the tolerances, one series per
    design (``{name: {"p_star": n, "slack_lift": n}}``); the margin panel marks 0 (lift = m g)."""
    with matplotlib.rc_context(STYLE):
        fig = _figure(PAGE_WIDTH_IN, 2.6)
        a, b = fig.subplots(1, 2)
        colors = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"]
        for (name, s), c in zip(samples.items(), colors):
            a.hist(s["p_star"], bins=50, histtype="step", color=c, label=name, density=True)
            b.hist(100 * np.asarray(s["slack_lift"]), bins=50, histtype="step", color=c, label=name, density=True)
        a.set_xlabel(r"$P^*$ [W/g]")
        a.set_ylabel("density")
        _label(a, "(a) Power under tolerances")
        b.axvline(0.0, color="black", lw=0.9, ls=(0, (4, 2)), label="lift = m g")
        b.set_xlabel("lift margin 2F/(mg) - 1 [%]")
        _label(b, "(b) Lift margin")
        b.legend(loc="best", fontsize=7)
        return fig
