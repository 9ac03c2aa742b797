"""Matplotlib figures of wingbo: the paper's Figures 8-11 and optimiser diagnostics.

One function per figure. Each takes computed results or arrays and returns a
``matplotlib.figure.Figure``; none of them runs the physics. Figures are built with the
object-oriented API (``Figure`` + Agg canvas, no ``pyplot``), so importing this module never
changes the global backend and the functions are safe in scripts, tests and notebooks.

Sizes are for a two-column paper: single panels are 3.5 in wide, multi-panel figures 7 in;
every font is >= 8 pt at that size. Units used throughout:

* time as t/T (fraction of one flapping period; t = 0 is a stroke reversal, phi = +phi_m);
* angles in deg;
* forces in gram-force (gf = 1e-3 kg x g = 9.8 mN), one wing;
* powers in W, one wing.

Save with ``save_figure(fig, path_without_suffix, formats=("png", "svg"))``.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import matplotlib
import matplotlib.lines as mlines
import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = [
    "STYLE", "COMPONENT_STYLE", "VARIABLE_LABELS",
    "plot_figure8", "plot_figure9", "plot_sensitivity", "plot_pitch_contours",
    "plot_samples", "plot_convergence", "plot_feasible_fraction", "plot_time_per_iteration", "plot_pareto",
    "save_figure",
]

STYLE: dict[str, object] = {
    "font.size": 8.5,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "legend.fontsize": 8,
    "legend.framealpha": 0.9,
    "legend.handlelength": 1.8,
    "lines.linewidth": 1.3,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "savefig.dpi": 300,
    "svg.fonttype": "path",  # text as outlines: the SVG looks exactly like the PNG in any viewer
    "pdf.fonttype": 42,
    "mathtext.default": "regular",
}
"""rc parameters applied while a figure is built (fonts >= 8 pt at column width)."""

COLUMN_WIDTH_IN = 3.5
PAGE_WIDTH_IN = 7.0

COMPONENT_STYLE: dict[str, dict[str, object]] = {
    "translational": {"label": "translational", "color": "tab:blue", "linestyle": "-"},
    "rotational": {"label": "rotational", "color": "tab:orange", "linestyle": "--"},
    "added_mass": {"label": "added mass", "color": "tab:green", "linestyle": "-."},
    "inertial": {"label": "wing inertia", "color": "tab:red", "linestyle": ":"},
    "total": {"label": "total", "color": "black", "linestyle": "-"},
}
"""Colour, line style and label of each force/power contribution (the same in every figure)."""

VARIABLE_LABELS: dict[str, tuple[str, str]] = {
    "r0_mm": (r"$r_0$", "mm"),
    "L_mm": (r"$L$", "mm"),
    "C_R_mm": (r"$C_R$", "mm"),
    "f_hz": (r"$f$", "Hz"),
    "phi_m_deg": (r"$\phi_m$", "deg"),
    "theta_root_deg": (r"$\theta_{rm,r}$", "deg"),
    "theta_tip_deg": (r"$\theta_{rm,t}$", "deg"),
    "c_theta": (r"$C_\theta$", "-"),
}
"""Mathtext symbol and display unit of each design column."""

_SWEEP_STYLE = [  # 8 distinguishable line styles for the sensitivity study
    ("tab:blue", "o", "-"), ("tab:orange", "s", "-"), ("tab:green", "^", "-"), ("tab:red", "v", "-"),
    ("tab:purple", "D", "--"), ("tab:brown", "P", "--"), ("tab:pink", "X", "--"), ("tab:gray", "*", "--"),
]


# ------------------------------------------------------------------------------------ helpers
@contextmanager
def _style():
    with matplotlib.rc_context(STYLE):
        yield


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _np(x) -> np.ndarray:
    """Tensor / array-like -> 1-D float numpy array (a leading batch of one is squeezed)."""
    if hasattr(x, "detach"):
        x = x.detach().double().cpu().numpy()
    a = np.asarray(x, dtype=float)
    a = np.squeeze(a)
    if a.ndim != 1:
        raise ValueError(f"expected the history of one design (1-D after squeezing), got shape {a.shape}")
    return a


def _time_axis(history) -> np.ndarray:
    t = _np(history.time)
    return t / t[-1] if t[-1] > 0 else np.linspace(0.0, 1.0, t.size)


def _components(comp, scale: float = 1.0) -> dict[str, np.ndarray]:
    out = {name: _np(value) * scale for name, value in comp.items()}
    out["total"] = sum(out[k] for k in ("translational", "rotational", "added_mass", "inertial"))
    return out


def _panel_label(ax, text: str) -> None:
    ax.set_title(text, loc="left", fontsize=9)


def _period_axis(ax, xlabel: bool = True) -> None:
    ax.set_xlim(0.0, 1.0)
    ax.set_xticks([0.0, 0.25, 0.5, 0.75, 1.0])
    if xlabel:
        ax.set_xlabel("t / T")


def _plot_components(ax, comps: Mapping[str, np.ndarray], t: np.ndarray, names: Sequence[str],
                     total: bool = True) -> None:
    for name in names:
        st = COMPONENT_STYLE[name]
        ax.plot(t, comps[name], color=st["color"], linestyle=st["linestyle"], label=st["label"])
    if total:
        st = COMPONENT_STYLE["total"]
        ax.plot(t, comps["total"], color=st["color"], linestyle=st["linestyle"], label=st["label"], lw=1.6)
    ax.axhline(0.0, color="0.4", lw=0.6)


def save_figure(fig: Figure, path: str | Path, formats: Iterable[str] = ("png", "svg"),
                dpi: int | None = None) -> list[Path]:
    """Write ``fig`` as ``path.<fmt>`` for each format; returns the written paths."""
    path = Path(path)
    written = []
    engine = fig.get_layout_engine()
    with _style():
        try:
            for k, fmt in enumerate(formats):
                target = path.with_suffix("." + fmt)
                # constrained layout already fits every label and legend inside the figure, so no
                # bbox_inches="tight" (it would draw the figure twice per file)
                fig.savefig(target, format=fmt, dpi=dpi or STYLE["savefig.dpi"],
                            metadata={"Date": None} if fmt == "svg" else None)
                written.append(target)
                if k == 0 and engine is not None:
                    # the layout is in inches, the same for every format: computed once, in the first
                    # file's draw; re-running it per file took a fifth of a two-format save
                    # (a 2 x 2 log-scale figure, png + svg: 1.55 s against 1.89 s)
                    fig.set_layout_engine("none")
        finally:
            if engine is not None:
                fig.set_layout_engine(engine)
    return written


# ------------------------------------------------------------------------------------ Figure 8
def plot_figure8(history, gravity: float = 9.8, aoa: Mapping[str, Sequence[float]] | None = None,
                 aoa_time: Sequence[float] | None = None, means: Mapping[str, float] | None = None,
                 title: str | None = None) -> Figure:
    """The paper's Figure 8 (b)-(f) for one design, 7 in x 7.4 in, 3 x 2 panels.

    Args:
        history: ``UBETHistoryResult`` of one design (batch shape ``()`` or ``(1,)``):
            ``time`` [s], ``phi``, ``theta_r_root``, ``theta_r_tip`` [rad], ``vertical``
            [N], ``flap_power``, ``pitch_power`` [W] and the positive-part sums.
        gravity: g [m s^-2] for the conversion N -> gf.
        aoa: optional ``{label: geometric AoA [deg]}`` at ``aoa_time`` (t/T) for the sixth
            panel (g); without it the sixth panel is left out.
        means: optional cycle means drawn as dashed lines and quoted in the legends:
            ``lift_g`` (panel c), ``power_aero_w``, ``power_inertial_w``, ``power_w`` (panel f).
        title: optional figure title.

    Panels: (b) flapping angle and root/tip rotation angles theta_r = 90 deg + theta_rm G
    [deg]; (c) vertical force and its four components [gf]; (d) flapping-axis power
    components [W]; (e) pitching-axis power components [W]; (f) aerodynamic, inertial and
    total positive-part mechanical power [W]; (g) the geometric AoA (not in the paper).
    """
    means = dict(means or {})
    t = _time_axis(history)
    to_gf = 1e3 / gravity
    with _style():
        fig = _figure(PAGE_WIDTH_IN, 7.4)
        axes = fig.subplots(3, 2, sharex=True)
        names = ("translational", "rotational", "added_mass", "inertial")

        ax = axes[0, 0]
        ax.plot(t, np.degrees(_np(history.phi)), color="black", label=r"flapping angle $\phi$")
        ax.plot(t, np.degrees(_np(history.theta_r_root)), color="tab:blue", ls="--", label=r"$\theta_r$ at root")
        ax.plot(t, np.degrees(_np(history.theta_r_tip)), color="tab:red", ls="-.", label=r"$\theta_r$ at tip")
        ax.set_ylabel("Angle [deg]")
        _panel_label(ax, "(b) Flapping and rotation angles")
        ax.legend(loc="lower left", ncol=1)
        ax.set_ylim(-95, 195)
        ax.set_yticks([-90, -45, 0, 45, 90, 135, 180])

        ax = axes[0, 1]
        vert = _components(history.vertical, to_gf)
        _plot_components(ax, vert, t, names)
        if "lift_g" in means:
            h_mean = ax.axhline(means["lift_g"], color="black", ls=(0, (4, 2)), lw=0.9,
                                label=f"cycle mean {means['lift_g']:.2f} gf")
            _headroom(ax, 0.2)
            ax.legend(handles=[h_mean], loc="upper right")
        ax.set_ylabel("Vertical force [gf]")
        _panel_label(ax, "(c) Vertical force, one wing")
        component_handles, component_labels = ax.get_legend_handles_labels()

        ax = axes[1, 0]
        _plot_components(ax, _components(history.flap_power), t, names)
        ax.set_ylabel("Flapping power [W]")
        _panel_label(ax, "(d) Flapping-axis power")

        ax = axes[1, 1]
        _plot_components(ax, _components(history.pitch_power), t, names)
        ax.set_ylabel("Pitching power [W]")
        _panel_label(ax, "(e) Pitching-axis power")
        keep = [i for i, lab in enumerate(component_labels) if not lab.startswith("cycle mean")]
        fig.legend([component_handles[i] for i in keep], [component_labels[i] for i in keep],
                   loc="outside upper center", ncol=5, frameon=False, title="Components in (c), (d), (e):",
                   title_fontsize=8)

        ax = axes[2, 0]
        series = [("power_aero", "aerodynamic", "tab:blue", "--", "power_aero_w"),
                  ("power_inertial", "inertial", "tab:red", ":", "power_inertial_w"),
                  ("power_total", "total", "black", "-", "power_w")]
        for attr, label, color, ls, key in series:
            ax.plot(t, _np(getattr(history, attr)), color=color, ls=ls,
                    label=label + (f" (mean {means[key]:.3f} W)" if key in means else ""))
            if key in means:
                ax.axhline(means[key], color=color, lw=0.8, ls=(0, (1, 2)) if key != "power_w" else (0, (4, 2)))
        ax.set_ylabel("Mechanical power [W]")
        _panel_label(ax, "(f) Positive-part mechanical power")
        ax.legend(loc="upper center", ncol=1)
        _headroom(ax, 0.45)
        ax.set_ylim(bottom=0.0)
        _period_axis(ax)

        ax = axes[2, 1]
        if aoa:
            t_aoa = np.asarray(aoa_time if aoa_time is not None else np.linspace(0, 1, len(next(iter(aoa.values())))))
            styles = [("tab:blue", "--"), ("tab:green", "-"), ("tab:red", "-.")]
            for (label, values), (color, ls) in zip(aoa.items(), styles * 3):
                ax.plot(t_aoa, np.asarray(values, dtype=float), color=color, ls=ls, label=label)
            ax.set_ylabel("Geometric AoA [deg]")
            ax.set_ylim(0, 100)
            ax.set_yticks([0, 15, 30, 45, 60, 75, 90])
            _panel_label(ax, "(g) Angle of attack (not in the paper)")
            ax.legend(loc="lower center", ncol=3)
            _period_axis(ax)
        else:
            ax.set_visible(False)
            _period_axis(axes[1, 1])
        for a in axes.flat:
            _period_axis(a, xlabel=a in (axes[2, 0], axes[2, 1]))
        if title:
            fig.suptitle(title, fontsize=9)
    return fig


def _headroom(ax, frac: float) -> None:
    """Extend the upper y limit so that a legend at the top does not cover the curves."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + frac * (hi - lo))


# ------------------------------------------------------------------------------------ Figure 9
def plot_figure9(history, gravity: float = 9.8, means: Mapping[str, float] | None = None,
                 title: str | None = None) -> Figure:
    """The paper's Figure 9: vertical and horizontal force histories of one wing, 7 x 2.8 in.

    Args:
        history: ``UBETHistoryResult`` of one design (``vertical``, ``horizontal`` [N]).
        gravity: g for N -> gf.
        means: optional ``lift_g`` (cycle-mean vertical force) drawn as a dashed line.

    Each panel shows the total force and its aerodynamic (translational + rotational + added
    mass) and wing-inertia parts. The horizontal force is the eta component: in the stroke
    plane, perpendicular to the span (it changes sign every half stroke, zero mean).
    """
    means = dict(means or {})
    t = _time_axis(history)
    to_gf = 1e3 / gravity
    with _style():
        fig = _figure(PAGE_WIDTH_IN, 2.9)
        axes = fig.subplots(1, 2, sharex=True)
        for ax, comp, label, ylabel, key in (
                (axes[0], history.vertical, "(a) Vertical force", "Vertical force [gf]", "lift_g"),
                (axes[1], history.horizontal, "(b) Horizontal (in-stroke) force", "Horizontal force [gf]", None)):
            c = _components(comp, to_gf)
            aero = c["translational"] + c["rotational"] + c["added_mass"]
            ax.plot(t, aero, color="tab:blue", ls="--", label="aerodynamic (T + R + A)")
            ax.plot(t, c["inertial"], color="tab:red", ls=":", label="wing inertia")
            ax.plot(t, c["total"], color="black", lw=1.6, label="total")
            ax.axhline(0.0, color="0.4", lw=0.6)
            if key and key in means:
                ax.axhline(means[key], color="black", ls=(0, (4, 2)), lw=0.9, label=f"cycle mean {means[key]:.2f} gf")
            ax.set_ylabel(ylabel)
            _panel_label(ax, label + ", one wing")
            _period_axis(ax)
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside upper center", ncol=len(handles), frameon=False)
        if title:
            fig.suptitle(title, fontsize=9)
    return fig


# ------------------------------------------------------------------------------------ Figure 10
def plot_sensitivity(sweeps: pd.DataFrame, lift_threshold_pct: float | None = None,
                     title: str | None = None) -> Figure:
    """The paper's Figure 10: one-at-a-time sensitivity, 7 x 3.4 in, two panels.

    Args:
        sweeps: long DataFrame with columns ``variable`` (a design column such as
            ``"f_hz"``), ``scale`` (value / optimal value), ``lift_change_pct`` and
            ``power_change_pct`` (change from the optimum [%]).
        lift_threshold_pct: optional lift change [%] at which the two wings just carry the
            weight (drawn as a horizontal line in the lift panel).

    Left: change of the mean vertical force [%]; right: change of the mean mechanical power
    [%]; both against the scale factor, one line per variable (legend below).
    """
    with _style():
        fig = _figure(PAGE_WIDTH_IN, 3.5)
        axes = fig.subplots(1, 2, sharex=True)
        variables = list(dict.fromkeys(sweeps["variable"]))
        handles = []
        for i, var in enumerate(variables):
            d = sweeps[sweeps["variable"] == var].sort_values("scale")
            color, marker, ls = _SWEEP_STYLE[i % len(_SWEEP_STYLE)]
            sym = VARIABLE_LABELS.get(var, (var, ""))[0]
            every = max(1, len(d) // 8)
            for ax, col in zip(axes, ("lift_change_pct", "power_change_pct")):
                (h,) = ax.plot(d["scale"], d[col], color=color, ls=ls, marker=marker, ms=3.5,
                               markevery=every, label=sym)
            handles.append(h)
        if lift_threshold_pct is not None:
            h = axes[0].axhline(lift_threshold_pct, color="black", lw=0.9, ls=(0, (4, 2)),
                                label="two wings carry\nthe weight")
            axes[0].legend(handles=[h], loc="upper left")
        for ax, lab, panel in ((axes[0], "Change in vertical force [%]", "(a) Vertical force"),
                               (axes[1], "Change in mechanical power [%]", "(b) Mechanical power")):
            ax.axhline(0.0, color="0.4", lw=0.6)
            ax.axvline(1.0, color="0.4", lw=0.6)
            ax.set_xlabel("Variable / optimal value")
            ax.set_ylabel(lab)
            ax.set_xlim(0.79, 1.21)
            ax.set_xticks([0.8, 0.9, 1.0, 1.1, 1.2])
            _panel_label(ax, panel)
        fig.legend(handles=handles, loc="outside lower center", ncol=8, frameon=False, columnspacing=1.2)
        if title:
            fig.suptitle(title, fontsize=9)
    return fig


# ------------------------------------------------------------------------------------ Figure 11
def plot_pitch_contours(theta_root_deg: Sequence[float], theta_tip_deg: Sequence[float],
                        lift_g: np.ndarray, power_w: np.ndarray, lift_target_g: float | None = None,
                        marker: tuple[float, float] | None = None, marker_label: str = "Table 2 design",
                        levels: int = 14, title: str | None = None) -> Figure:
    """The paper's Figure 11: contour maps over the root and tip pitch amplitudes, 7 x 3.2 in.

    Args:
        theta_root_deg: ``n_r`` root amplitudes [deg] (x axis).
        theta_tip_deg: ``n_t`` tip amplitudes [deg] (y axis).
        lift_g, power_w: ``n_t x n_r`` arrays (row = tip amplitude) of the mean vertical force
            of one wing [gf] and the mean mechanical power of one wing [W].
        lift_target_g: optional lift of one wing that carries half the weight [gf]; drawn as
            a thick contour on both maps (the feasible side is the larger-lift side).
        marker: optional (theta_root, theta_tip) [deg] point to mark (the optimum).
    """
    x = np.asarray(theta_root_deg, dtype=float)
    y = np.asarray(theta_tip_deg, dtype=float)
    with _style():
        fig = _figure(PAGE_WIDTH_IN, 3.5)
        axes = fig.subplots(1, 2, sharex=True, sharey=True)
        for ax, z, label, cmap, panel in ((axes[0], np.asarray(lift_g), "Vertical force [gf]", "viridis",
                                           "(a) Vertical force, one wing"),
                                          (axes[1], np.asarray(power_w), "Mechanical power [W]", "magma",
                                           "(b) Mechanical power, one wing")):
            cs = ax.contourf(x, y, z, levels=levels, cmap=cmap)
            ax.contour(x, y, z, levels=cs.levels, colors="white", linewidths=0.3, alpha=0.6)
            cb = fig.colorbar(cs, ax=ax, pad=0.02, fraction=0.06)
            cb.set_label(label)
            cb.ax.tick_params(labelsize=8)
            handles = []
            if lift_target_g is not None and np.nanmin(lift_g) < lift_target_g < np.nanmax(lift_g):
                ax.contour(x, y, np.asarray(lift_g), levels=[lift_target_g], colors="cyan", linewidths=1.6,
                           linestyles="--")
                handles.append(mlines.Line2D([], [], color="cyan", lw=1.6, ls="--",
                                                       label=f"lift = {lift_target_g:.1f} gf (weight / 2)"))
            if marker is not None:
                (h,) = ax.plot([marker[0]], [marker[1]], marker="*", ms=10, color="red", mec="white", mew=0.8,
                               ls="none", label=marker_label)
                handles.append(h)
            ax.set_xlabel(r"Root pitch amplitude $\theta_{rm,r}$ [deg]")
            ax.set_xlim(x.min(), x.max())
            ax.set_ylim(y.min(), y.max())
            ax.set_xticks(np.arange(0, 91, 15))
            ax.set_yticks(np.arange(0, 91, 15))
            ax.grid(False)
            ax.set_aspect("equal")
            _panel_label(ax, panel)
            if handles and ax is axes[0]:
                fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), frameon=False)
        axes[0].set_ylabel(r"Tip pitch amplitude $\theta_{rm,t}$ [deg]")
        if title:
            fig.suptitle(title, fontsize=9)
    return fig


# ------------------------------------------------------------------------------------ optimiser plots
def plot_samples(df: pd.DataFrame, threshold: float | None = 10.0, ax=None,
                 title: str | None = None) -> Figure:
    """Feasible and infeasible samples over the evaluations on a log scale (the paper's
    Figure 8a), 3.5 x 2.6 in.

    Args:
        df: DataFrame with columns ``eval_index`` (int), ``penalized_objective`` (the
            paper's F, W/g; > 0) and ``feasible`` (bool), one row per evaluation (e.g.
            ``wingbo.read_run(run_dir)``).
        threshold: optional horizontal line (the paper calls F > 10 infeasible); None: none.
        ax: draw into this Axes instead of a new figure (the figure returned is its figure).

    Feasible points are blue dots, infeasible ones red crosses; the running best feasible
    value is the black step line. Non-positive or non-finite values are left out. The
    legend goes above the axes (inside them, loc="best", when drawing into ``ax``).
    """
    for col in ("eval_index", "penalized_objective", "feasible"):
        if col not in df.columns:
            raise KeyError(f"plot_samples: the DataFrame needs a column {col!r} (has {list(df.columns)})")
    d = df.sort_values("eval_index")
    x = d["eval_index"].to_numpy(dtype=float)
    y = d["penalized_objective"].to_numpy(dtype=float)
    feas = d["feasible"].to_numpy(dtype=bool)
    ok = np.isfinite(y) & (y > 0)
    with _style():
        own = ax is None
        if own:
            fig = _figure(COLUMN_WIDTH_IN, 2.8)
            ax = fig.subplots()
        else:
            fig = ax.figure
        n_f, n = int((feas & ok).sum()), int(ok.sum())
        ax.scatter(x[ok & ~feas], y[ok & ~feas], marker="x", s=10, lw=0.7, color="tab:red",
                   label=f"infeasible ({n - n_f})")
        ax.scatter(x[ok & feas], y[ok & feas], marker="o", s=8, color="tab:blue", edgecolors="none",
                   label=f"feasible ({n_f})")
        best = np.where(feas & ok, y, np.inf)
        best = np.minimum.accumulate(best) if best.size else best
        finite = np.isfinite(best)
        if finite.any():
            ax.step(x[finite], best[finite], where="post", color="black", lw=1.1, label="best feasible")
        if threshold is not None:
            ax.axhline(threshold, color="0.3", lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_xlabel("Evaluation")
        ax.set_ylabel("Penalised objective F [W/g]")
        if own:  # outside the axes: the samples fill the whole plot
            fig.legend(*ax.get_legend_handles_labels(), loc="outside upper center", ncol=3, frameon=False,
                       columnspacing=1.0, handletextpad=0.4)
        else:
            ax.legend(loc="best")
        if title:
            _panel_label(ax, title)
    return fig


def _convergence_matrix(df: pd.DataFrame, value: str) -> tuple[np.ndarray, np.ndarray]:
    """(eval_index grid, ``n_eval x n_seed`` best-so-far matrix with inf before the first
    feasible point) from a long (``eval_index, seed, <value>``) or wide frame."""
    if "eval_index" not in df.columns:
        raise KeyError(f"plot_convergence: each DataFrame needs an 'eval_index' column (has {list(df.columns)})")
    if "seed" in df.columns:
        if value not in df.columns:
            raise KeyError(f"plot_convergence: long format needs a {value!r} column (has {list(df.columns)})")
        wide = df.pivot_table(index="eval_index", columns="seed", values=value, aggfunc="min")
    else:
        wide = df.set_index("eval_index").sort_index()
        wide = wide.groupby(level=0).min()
    wide = wide.sort_index()
    arr = wide.to_numpy(dtype=float)
    arr = np.where(np.isfinite(arr), arr, np.inf)
    arr = np.minimum.accumulate(arr, axis=0)  # best so far, carried forward over missing rows
    return wide.index.to_numpy(dtype=float), arr


def plot_convergence(df_by_method: Mapping[str, pd.DataFrame], reference: float | None = None,
                     value: str = "best_feasible_objective", ylabel: str = "Best feasible P* [W/g]",
                     title: str | None = None) -> Figure:
    """Convergence of several optimisers: median and inter-quartile band over seeds.

    Args:
        df_by_method: ``{method name: DataFrame}``. Each DataFrame is either *long*, with
            columns ``eval_index``, ``seed`` and ``value`` (default
            ``"best_feasible_objective"``), or *wide*, with ``eval_index`` and one column
            per seed. Entries are the best feasible objective so far (NaN/inf before the
            first feasible point); the running minimum is taken again here, so raw
            per-evaluation feasible objectives work too.
        reference: optional best known value (e.g. the model's true constrained optimum,
            ``wingbo/data/reference_optimum.json``). With it a second panel shows the regret
            ``best - reference`` on a log scale (clipped at 1e-12 of |reference|).
        value, ylabel, title: column name and labels.

    Returns a 3.5 x 3.2 in figure (7 x 3.0 in with the regret panel), legend below. The median at an
    evaluation count is drawn once at least half of the seeds have a feasible point.
    """
    with _style():
        two = reference is not None
        fig = _figure(PAGE_WIDTH_IN if two else COLUMN_WIDTH_IN, 3.0 if two else 3.2)
        axes = np.atleast_1d(fig.subplots(1, 2 if two else 1))
        colors = matplotlib.colormaps["tab10"].colors
        for i, (name, df) in enumerate(df_by_method.items()):
            x, arr = _convergence_matrix(df, value)
            if arr.size == 0:
                continue
            q25, med, q75 = (np.quantile(arr, q, axis=1, method="nearest") for q in (0.25, 0.5, 0.75))
            color = colors[i % len(colors)]
            n_seeds = arr.shape[1]
            series = [(axes[0], med, q25, q75)]
            if two:
                floor = 1e-12 * max(abs(reference), 1e-300)
                reg = lambda a: np.where(np.isfinite(a), np.maximum(a - reference, floor), np.inf)  # noqa: E731
                series.append((axes[1], reg(med), reg(q25), reg(q75)))
            for ax, m, lo, hi in series:
                fin = np.isfinite(m)
                ax.plot(x[fin], m[fin], color=color, label=f"{name} ({n_seeds} seed{'s' if n_seeds != 1 else ''})")
                band = np.isfinite(lo) & np.isfinite(hi)
                hi_plot = np.where(np.isfinite(hi), hi, np.nan)
                ax.fill_between(x, np.where(band, lo, np.nan), hi_plot, color=color, alpha=0.2, lw=0)
        axes[0].set_xlabel("Evaluations")
        axes[0].set_ylabel(ylabel)
        if reference is not None:
            axes[0].axhline(reference, color="black", lw=0.8, ls="--", label="reference optimum")
            axes[1].set_yscale("log")
            axes[1].set_xlabel("Evaluations")
            axes[1].set_ylabel("Regret (best - reference) [W/g]" if "W/g" in ylabel else "Regret (best - reference)")
            _panel_label(axes[1], "(b) Regret, median and IQR")
            _panel_label(axes[0], "(a) Best feasible value, median and IQR")
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(handles), 4 if two else 2),
                   frameon=False)
        if title:
            fig.suptitle(title, fontsize=9)
    return fig


def plot_feasible_fraction(per_run: pd.DataFrame, labels: Sequence[str]) -> Figure:
    """Fraction of feasible samples per method: bars = mean over seeds, dots = seeds (3.5 in wide).

    per_run: one row per run with ``label``, ``status`` and ``feasible_fraction`` (0..1).
    """
    colors = matplotlib.colormaps["tab10"].colors
    with _style():
        fig = _figure(COLUMN_WIDTH_IN, 0.9 + 0.32 * max(len(labels), 2))
        ax = fig.subplots()
        ticks = []
        for i, label in enumerate(labels):
            g = per_run[(per_run["label"] == label) & (per_run["status"] != "missing")]
            v = 100 * g["feasible_fraction"].to_numpy(dtype=float) if len(g) else np.array([])
            v = v[np.isfinite(v)]
            ticks.append(f"{label} ({v.mean():.1f} %)" if v.size else f"{label} (no runs)")
            if v.size:
                ax.barh(i, v.mean(), color=colors[i % len(colors)], alpha=0.45, height=0.6)
                jitter = np.linspace(-0.15, 0.15, v.size) if v.size > 1 else np.zeros(1)
                ax.plot(v, i + jitter, "o", ms=3, color=colors[i % len(colors)], mec="black", mew=0.3)
        ax.set_yticks(range(len(labels)), ticks)
        ax.invert_yaxis()
        ax.set_xlim(-2, 100)
        ax.set_xlabel("Feasible samples [% of evaluations]")
        ax.grid(axis="y", visible=False)
        ax.set_title("Bars: mean over seeds; dots: single seeds", fontsize=8)
    return fig


def plot_time_per_iteration(series: Mapping[str, Sequence[pd.Series]]) -> Figure | None:
    """Proposal (ask) time per iteration vs evaluations: median over seeds per method, log scale.

    series: ``{label: [one pandas Series per seed: ask seconds, indexed by the evaluations done
    at the end of that ask]}``; None when there is nothing to draw.
    """
    from matplotlib.ticker import MaxNLocator

    if not any(series.values()):
        return None
    colors = matplotlib.colormaps["tab10"].colors
    with _style():
        fig = _figure(COLUMN_WIDTH_IN, 3.0)
        ax = fig.subplots()
        for i, (label, per_seed) in enumerate(series.items()):
            if not per_seed:
                continue
            med = pd.concat(list(per_seed), axis=1).sort_index().median(axis=1, skipna=True)
            y = np.maximum(med.to_numpy(dtype=float), 1e-5)
            ax.plot(med.index.to_numpy(), y, color=colors[i % len(colors)], label=label, lw=1.1)
        ax.set_yscale("log")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("Evaluations")
        ax.set_ylabel("Proposal time per iteration [s]")
        ax.set_title("Ask time, median over seeds", fontsize=8.5)
        handles, labs = ax.get_legend_handles_labels()
        fig.legend(handles, labs, loc="outside lower center", ncol=min(len(handles), 3), frameon=False)
    return fig


def plot_pareto(objectives, feasible, labels: Sequence[str], colour=None, colour_label: str = "f [Hz]",
                reference_front=None, x: int = 1, y: int = 0, title: str | None = None) -> Figure:
    """The designs of a two-objective run and its Pareto front, 3.5 x 2.8 in.

    Args:
        objectives: ``n x k`` objective values (minimised, ``k >= 2``; NaN where failed).
        feasible: ``n`` bool.
        labels: ``k`` axis labels (with units).
        colour: ``n`` values that colour the feasible designs (the flapping frequency), or None.
        colour_label: the colour bar's label.
        reference_front: ``p x k`` points of a reference front (the exact one), drawn as a line.
        x, y: the objectives on the horizontal and vertical axes (default: the second one against
            the first, P* over the tip radius).
        title: an optional panel title.

    Feasible designs are dots (coloured by ``colour``), infeasible ones grey crosses, the front of
    the feasible ones a black staircase (the region it dominates is above and to the right) and
    the reference front a dashed line. The axes span the feasible designs and the reference front.
    """
    from wingbo.optim.pareto import pareto_front

    Y = np.asarray(objectives, dtype=float)
    if Y.ndim != 2 or Y.shape[1] < 2:
        raise ValueError(f"plot_pareto: objectives must be n x k with k >= 2, got shape {Y.shape}")
    feas = np.asarray(feasible, dtype=bool).reshape(-1)
    if feas.shape[0] != Y.shape[0] or len(labels) != Y.shape[1]:
        raise ValueError(f"plot_pareto: {Y.shape[0]} rows of {Y.shape[1]} objectives need as many feasible flags "
                         f"(got {feas.shape[0]}) and {Y.shape[1]} labels (got {len(labels)})")
    ok = np.isfinite(Y[:, [x, y]]).all(-1)
    good, bad = ok & feas, ok & ~feas
    with _style():
        fig = _figure(COLUMN_WIDTH_IN, 2.8)
        ax = fig.subplots()
        if bad.any():
            ax.scatter(Y[bad, x], Y[bad, y], marker="x", s=10, lw=0.6, color="0.6",
                       label=f"infeasible ({int(bad.sum())})")
        if good.any():
            c = None if colour is None else np.asarray(colour, dtype=float).reshape(-1)[good]
            sc = ax.scatter(Y[good, x], Y[good, y], c=c, cmap="viridis" if c is not None else None, s=10,
                            color=None if c is not None else "tab:blue", edgecolors="none", zorder=3,
                            label=f"feasible ({int(good.sum())})")
            if c is not None:
                fig.colorbar(sc, ax=ax, label=colour_label, pad=0.02)
            two = Y[good][:, [x, y]]
            front = pareto_front(two).numpy()
            front = front[np.argsort(front[:, 0])]
            ax.step(front[:, 0], front[:, 1], where="post", color="black", lw=1.1, zorder=4,
                    label=f"front ({front.shape[0]})")
        if reference_front is not None:
            R = np.asarray(reference_front, dtype=float)
            R = R[np.argsort(R[:, x])]
            ax.plot(R[:, x], R[:, y], color="tab:red", ls="--", lw=1.1, zorder=5, label="reference front")
        shown = [Y[good][:, [x, y]]] + ([np.asarray(reference_front, dtype=float)[:, [x, y]]]
                                         if reference_front is not None else [])
        pts = np.concatenate(shown) if sum(len(a) for a in shown) else Y[ok][:, [x, y]]
        if len(pts):
            lo, hi = pts.min(0), pts.max(0)
            pad = 0.05 * np.where(hi > lo, hi - lo, np.maximum(np.abs(hi), 1.0))
            ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
            ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
        ax.set_xlabel(labels[x])
        ax.set_ylabel(labels[y])
        ax.legend(loc="upper right", fontsize=7)
        if title:
            _panel_label(ax, title)
    return fig
