"""The columns of a dataset: names, Arrow types, units and descriptions.

In order: ``design_index``; the design in display units (``r0_mm .. c_theta``, as
evaluated); its unit-cube coordinates ``u0 .. u7`` in the sampled box (positional, the same
order and naming as the ``u<j>`` columns of run records: the optimiser's coordinates of the
problem built from the dataset's ``HoverSpec``); every ``OUTPUT_COLUMNS`` column of the
hover problem; then, when asked for, the time-history list columns ``hist_*`` and the
gradients ``dlift_g_d_<input>``, ``dpower_w_d_<input>``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import pyarrow as pa

from wingbo.problems.hover import OUTPUT_COLUMNS

if TYPE_CHECKING:
    from wingbo.jobs.dataset.config import DatasetConfig
    from wingbo.space import ParameterSpace

__all__ = ["ColumnInfo", "dataset_schema", "arrow_schema", "unit_column", "HISTORY_COLUMNS"]


@dataclass(frozen=True)
class ColumnInfo:
    """One column of the dataset: name, Arrow type (as text), unit and description."""

    name: str
    dtype: str
    unit: str
    description: str


def unit_column(j: int) -> str:
    """The name of the unit-cube column of input ``j`` (``u0 .. u7``, as in run records)."""
    return f"u{j}"


def _unit_of_output(name: str) -> str:
    for suffix, unit in (("_w_per_g", "W/g"), ("_mm2", "mm^2"), ("_mm", "mm"), ("_w", "W"),
                         ("_g", "g"), ("_hz", "Hz"), ("_deg", "deg")):
        if name.endswith(suffix):
            return unit
    return "-"


#: time-history list columns: name -> (unit, description); one wing, t_k = k T / N
HISTORY_COLUMNS: dict[str, tuple[str, str]] = {
    "hist_phi_deg": ("deg", "flapping angle phi(t)"),
    "hist_theta_root_deg": ("deg", "pitch angle theta_r at the root, 90 deg + theta_root G(t)"),
    "hist_theta_tip_deg": ("deg", "pitch angle theta_r at the tip, 90 deg + theta_tip G(t)"),
    "hist_lift_g": ("g", "vertical force F_zeta(t), sum of the four parts [gram-force]"),
    "hist_lift_translational_g": ("g", "translational part of hist_lift_g"),
    "hist_lift_rotational_g": ("g", "rotational part of hist_lift_g"),
    "hist_lift_added_mass_g": ("g", "added-mass part of hist_lift_g"),
    "hist_lift_inertial_g": ("g", "wing-inertia part of hist_lift_g"),
    "hist_horizontal_g": ("g", "horizontal force (in the stroke plane), sum of the four parts [gram-force]"),
    "hist_horizontal_translational_g": ("g", "translational part of hist_horizontal_g"),
    "hist_horizontal_rotational_g": ("g", "rotational part of hist_horizontal_g"),
    "hist_horizontal_added_mass_g": ("g", "added-mass part of hist_horizontal_g"),
    "hist_horizontal_inertial_g": ("g", "wing-inertia part of hist_horizontal_g"),
    "hist_power_flap_trans_w": ("W", "flapping power P_f,T(t) (signed)"),
    "hist_power_flap_rot_w": ("W", "flapping power P_f,R(t) (signed)"),
    "hist_power_flap_added_w": ("W", "flapping power P_f,A(t) (signed)"),
    "hist_power_flap_inertial_w": ("W", "flapping power P_f,I(t) (signed)"),
    "hist_power_pitch_trans_w": ("W", "pitching power P_r,T(t) (signed)"),
    "hist_power_pitch_rot_w": ("W", "pitching power P_r,R(t) (signed)"),
    "hist_power_pitch_added_w": ("W", "pitching power P_r,A(t) (signed)"),
    "hist_power_pitch_inertial_w": ("W", "pitching power P_r,I(t) (signed)"),
    "hist_power_aero_w": ("W", "aerodynamic positive-part power, sum of max(P, 0) (P46 before the mean)"),
    "hist_power_inertial_w": ("W", "inertial positive-part power (P47 before the mean)"),
    "hist_power_w": ("W", "total positive-part power hist_power_aero_w + hist_power_inertial_w; "
                          "its mean over the period approximates power_w"),
}


def gradient_columns(space: "ParameterSpace") -> list[ColumnInfo]:
    """``dlift_g_d_<column>`` then ``dpower_w_d_<column>`` for the inputs of ``space``."""
    cols = []
    for out, unit_out, what in (("lift_g", "g", "lift_g"), ("power_w", "W", "power_w")):
        for p in space.parameters:
            unit = f"{unit_out}/{p.unit}" if p.unit else unit_out
            cols.append(ColumnInfo(f"d{out}_d_{p.column}", "double", unit,
                                   f"d {what} / d {p.column} (autograd, display units per display unit)"))
    return cols


def dataset_schema(config: "DatasetConfig") -> list[ColumnInfo]:
    """The columns of a dataset made with ``config``, in order."""
    space = config.build_space()
    cols = [ColumnInfo("design_index", "int64", "-", "row index i in the sample sequence (0-based; sort key)")]
    cols += [ColumnInfo(p.column, "double", p.unit or "-", f"{p.description} (display units, as evaluated)")
             for p in space.parameters]
    cols += [ColumnInfo(unit_column(j), "double", "-",
                        f"unit-cube coordinate of {p.column} in the sampled box, in [0, 1) "
                        "(the optimiser's coordinate, as in run records)")
             for j, p in enumerate(space.parameters)]
    bool_cols, int_cols = {"feasible", "converged"}, {"nonconverged_points"}
    for name, desc in OUTPUT_COLUMNS.items():
        dtype = "bool" if name in bool_cols else ("int64" if name in int_cols else "double")
        cols.append(ColumnInfo(name, dtype, _unit_of_output(name), desc))
    if config.histories is not None:
        n = config.histories
        for name, (unit, desc) in HISTORY_COLUMNS.items():
            cols.append(ColumnInfo(name, f"fixed_size_list<double>[{n}]", unit,
                                   f"{desc}; {n} samples at t_k = k T / {n}, k = 0..{n - 1} (one wing)"))
    if config.gradients:
        cols += gradient_columns(space)
    return cols


def arrow_schema(config: "DatasetConfig") -> pa.Schema:
    """The Arrow schema of a part (every column non-nullable)."""
    fields_ = []
    for c in dataset_schema(config):
        if c.dtype == "double":
            t = pa.float64()
        elif c.dtype == "int64":
            t = pa.int64()
        elif c.dtype == "bool":
            t = pa.bool_()
        else:
            t = pa.list_(pa.float64(), config.histories)
        fields_.append(pa.field(c.name, t, nullable=False))
    return pa.schema(fields_)
