"""Acceptance tests of the design space (docs/model.md §1, §7): bounds, scaling law, unit maps,
physical validation and the box test."""

from __future__ import annotations

import math
import re

import pytest
import torch

from wingbo.constants import DEG
from wingbo.space import (
    COLUMNS,
    PAPER_OPTIMUM,
    TABLE1_SPACE,
    DesignError,
    Parameter,
    ParameterSpace,
    scaling_law,
)

# docs/model.md §1, Table 1 as printed: [r0, L, C_R, f, phi_m, theta_root, theta_tip, C_theta]
TABLE1_LOWER = [0.0, 78.9, 39.1, 0.0, 0.0, 0.0, 0.0, 0.0]
TABLE1_UPPER = [100.0, 188.3, 58.7, 30.0, 90.0, 90.0, 90.0, 5.0]
# docs/model.md §1, Table 2 optimum chi*
TABLE2_OPTIMUM = [72.27, 179.81, 51.95, 6.54, 65.88, 39.01, 75.96, 3.18]
# design-vector order and display units (docs/model.md §1)
EXPECTED_COLUMNS = ("r0_mm", "L_mm", "C_R_mm", "f_hz", "phi_m_deg", "theta_root_deg", "theta_tip_deg", "c_theta")
# display -> SI factors: mm -> m, Hz, deg -> rad, dimensionless
SI_SCALE = [1e-3, 1e-3, 1e-3, 1.0, math.pi / 180, math.pi / 180, math.pi / 180, 1.0]


def opt(n: int = 1) -> torch.Tensor:
    return torch.tensor([TABLE2_OPTIMUM] * n, dtype=torch.float64)


# ----------------------------------------------------------------------------- Table 1
def test_table1_bounds_as_printed():
    b = TABLE1_SPACE.bounds()
    assert b.shape == (2, 8) and b.dtype == torch.float64
    assert b[0].tolist() == pytest.approx(TABLE1_LOWER, abs=0)
    assert b[1].tolist() == pytest.approx(TABLE1_UPPER, abs=0)


def test_columns_and_names():
    assert COLUMNS == EXPECTED_COLUMNS
    assert TABLE1_SPACE.columns == EXPECTED_COLUMNS
    assert TABLE1_SPACE.dim == 8
    assert len(set(TABLE1_SPACE.names)) == 8


def test_c_theta_is_dimensionless():
    # docs/model.md A18: the "deg" unit of C_theta in Table 1 is a typo
    p = TABLE1_SPACE.parameters[7]
    assert p.unit == "" and p.si_scale == 1.0


def test_paper_optimum_is_table2_and_inside_table1():
    assert list(PAPER_OPTIMUM) == TABLE2_OPTIMUM
    assert bool(TABLE1_SPACE.in_bounds(opt())[0])


def test_bounds_dtype_and_device():
    b = TABLE1_SPACE.bounds(dtype=torch.float32, device="cpu")
    assert b.dtype == torch.float32 and b.device.type == "cpu"


# ----------------------------------------------------------------------------- scaling law
def test_scaling_law_values_m30():
    # docs/model.md §7 (P34-P36): L = 21.07 m^0.62, S = 133.42 m^1.15, C_R = 4 S / (pi L) = 8.06 m^0.53
    law = scaling_law(30.0)
    assert law["L"] == pytest.approx(21.07 * 30**0.62, rel=1e-12)
    assert law["L"] == pytest.approx(173.6, abs=0.05)  # docs/model.md A15: L_hat = 173.6 mm
    assert law["S"] == pytest.approx(133.42 * 30**1.15, rel=1e-12)
    assert law["C_R"] == pytest.approx(4 * law["S"] / (math.pi * law["L"]), rel=1e-12)
    # the rounded exponent form 8.06 m^0.53 agrees to rounding of the printed constants
    assert law["C_R"] == pytest.approx(8.06 * 30**0.53, rel=2e-3)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_scaling_law_rejects_bad_mass(bad):
    with pytest.raises(ValueError, match="body mass"):
        scaling_law(bad)


def test_scaling_law_box_m30_sigma02_and_A15_discrepancy_with_table1_L():
    """docs/model.md A15: the law gives L in [138.9, 208.3] mm, but Table 1 prints [78.9, 188.3];
    the C_R range [39.1, 58.7] of Table 1 does match the law (to 0.1 mm)."""
    sp = ParameterSpace.from_body_mass(30.0, 0.2)
    b = sp.bounds()
    lo, hi = b[0], b[1]
    # L box from the law (docs/model.md A15)
    assert float(lo[1]) == pytest.approx(138.9, abs=0.05)
    assert float(hi[1]) == pytest.approx(208.3, abs=0.05)
    # C_R box matches Table 1 to 0.1 mm
    assert float(lo[2]) == pytest.approx(39.1, abs=0.1)
    assert float(hi[2]) == pytest.approx(58.7, abs=0.1)
    # the documented discrepancy: Table 1's L range is NOT the law's
    t1 = TABLE1_SPACE.bounds()
    assert abs(float(t1[0, 1]) - float(lo[1])) > 50.0
    assert abs(float(t1[1, 1]) - float(hi[1])) > 15.0
    # every other variable keeps its Table 1 bounds
    for j in (0, 3, 4, 5, 6, 7):
        assert float(lo[j]) == TABLE1_LOWER[j] and float(hi[j]) == TABLE1_UPPER[j]
    # the paper's optimum lies inside both boxes
    assert bool(sp.in_bounds(opt())[0])


def test_scaling_law_box_is_symmetric_about_the_law():
    sp = ParameterSpace.from_body_mass(12.0, 0.1)
    law = scaling_law(12.0)
    b = sp.bounds()
    assert float(b[0, 1]) == pytest.approx(0.9 * law["L"], rel=1e-12)
    assert float(b[1, 1]) == pytest.approx(1.1 * law["L"], rel=1e-12)
    assert float(b[0, 2]) == pytest.approx(0.9 * law["C_R"], rel=1e-12)
    assert float(b[1, 2]) == pytest.approx(1.1 * law["C_R"], rel=1e-12)


@pytest.mark.parametrize("sigma", [0.0, 1.0, -0.1, math.nan])
def test_from_body_mass_rejects_bad_sigma(sigma):
    with pytest.raises(ValueError, match="sigma"):
        ParameterSpace.from_body_mass(30.0, sigma)


def test_with_bounds_replaces_and_rejects_unknown():
    sp = TABLE1_SPACE.with_bounds(f=(1.0, 30.0))
    assert float(sp.bounds()[0, 3]) == 1.0
    assert float(TABLE1_SPACE.bounds()[0, 3]) == 0.0  # the original is untouched
    with pytest.raises(KeyError, match="unknown parameter"):
        TABLE1_SPACE.with_bounds(frequency=(1.0, 2.0))


def test_parameter_requires_lower_below_upper():
    with pytest.raises(ValueError, match="lower < upper"):
        Parameter("x", "x", "", 1.0, 1.0, 1.0, "bad")


# ----------------------------------------------------------------------------- unit maps
def test_to_si_values():
    si = TABLE1_SPACE.to_si(opt())[0]
    expected = [v * s for v, s in zip(TABLE2_OPTIMUM, SI_SCALE)]
    assert si.tolist() == pytest.approx(expected, rel=1e-15)
    assert float(si[4]) == pytest.approx(65.88 * DEG, rel=1e-15)


@pytest.mark.parametrize("shape", [(8,), (1, 8), (5, 8), (2, 3, 8), (2, 1, 3, 8)])
def test_round_trips_any_batch_shape(shape):
    g = torch.Generator().manual_seed(1)
    u = torch.rand(shape, dtype=torch.float64, generator=g)
    x = TABLE1_SPACE.from_unit(u)
    assert x.shape == shape
    assert torch.allclose(TABLE1_SPACE.to_unit(x), u, rtol=0, atol=1e-14)
    si = TABLE1_SPACE.to_si(x)
    assert si.shape == shape
    assert torch.allclose(TABLE1_SPACE.from_si(si), x, rtol=1e-15, atol=0)
    # the unit cube fills the box
    assert bool(TABLE1_SPACE.in_bounds(x).all())
    assert TABLE1_SPACE.in_bounds(x).shape == shape[:-1]


def test_unit_cube_corners_are_the_box():
    b = TABLE1_SPACE.bounds()
    assert torch.equal(TABLE1_SPACE.from_unit(torch.zeros(8, dtype=torch.float64)), b[0])
    assert torch.allclose(TABLE1_SPACE.from_unit(torch.ones(8, dtype=torch.float64)), b[1], rtol=1e-15, atol=0)


def test_maps_keep_float32():
    x = opt().float()
    assert TABLE1_SPACE.to_si(x).dtype == torch.float32
    assert TABLE1_SPACE.to_unit(x).dtype == torch.float32


def test_columns_dict_round_trip():
    x = TABLE1_SPACE.from_unit(torch.rand(4, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(3)))
    d = TABLE1_SPACE.columns_to_dict(x)
    assert tuple(d) == EXPECTED_COLUMNS
    assert torch.equal(TABLE1_SPACE.dict_to_tensor(d), x)
    with pytest.raises(KeyError, match="c_theta"):
        TABLE1_SPACE.dict_to_tensor({k: v for k, v in d.items() if k != "c_theta"})


# ----------------------------------------------------------------------------- validation
BAD_CASES = [
    # (column index, value, expected fragment of the reason)
    (1, math.nan, "is not a finite number"),
    (2, math.inf, "is not a finite number"),
    (0, -math.inf, "is not a finite number"),
    (1, 0.0, "must be > 0 mm"),
    (1, -5.0, "must be > 0 mm"),
    (2, 0.0, "must be > 0 mm"),
    (2, -1.0, "must be > 0 mm"),
    (0, -1.0, "must be >= 0 mm"),
    (3, -1.0, "must be >= 0 Hz"),
    (4, -0.1, "must be >= 0 deg"),
    (7, -0.5, "must be >= 0"),
    (4, 95.0, "must be <= 90 deg"),
    (5, 91.0, "must be <= 90 deg"),
    (6, 90.0001, "must be <= 90 deg"),
]


@pytest.mark.parametrize("col,value,why", BAD_CASES)
def test_validate_physical_names_row_column_value(col, value, why):
    x = opt(4)
    x[2, col] = value
    with pytest.raises(DesignError) as info:
        TABLE1_SPACE.validate_physical(x)
    msg = str(info.value)
    assert msg.startswith("row 2: ")
    assert f"{EXPECTED_COLUMNS[col]} = {value!r}" in msg
    assert why in msg


def test_validate_physical_reports_first_bad_entry():
    x = opt(3)
    x[1, 4] = -2.0
    x[2, 1] = math.nan
    with pytest.raises(DesignError, match=r"^row 1: phi_m_deg = -2\.0"):
        TABLE1_SPACE.validate_physical(x)


def test_validate_physical_flattened_row_for_batch_shapes():
    x = opt(6).reshape(2, 3, 8)
    x[1, 2, 3] = math.nan  # flattened row 1 * 3 + 2 = 5
    with pytest.raises(DesignError, match=r"^row 5: f_hz = nan is not a finite number"):
        TABLE1_SPACE.validate_physical(x)


def test_design_error_is_value_error():
    assert issubclass(DesignError, ValueError)


def test_validate_physical_accepts_closed_limits_and_out_of_box_designs():
    x = opt(3)
    x[0, [0, 3, 4, 7]] = 0.0  # r0 = f = phi_m = C_theta = 0 are meaningful
    x[1, [4, 5, 6]] = 90.0  # angles up to 90 deg
    x[2, 1] = 500.0  # far outside the box but physical
    x[2, 7] = 50.0
    TABLE1_SPACE.validate_physical(x)  # no exception
    assert TABLE1_SPACE.in_bounds(x).tolist() == [True, True, False]


def test_check_shape_messages():
    with pytest.raises(DesignError, match=r"shape \(\.\.\., 8\).*got \(3, 7\)"):
        TABLE1_SPACE.validate_physical(torch.zeros(3, 7, dtype=torch.float64))
    with pytest.raises(TypeError, match="floating-point"):
        TABLE1_SPACE.validate_physical(torch.zeros(3, 8, dtype=torch.long))
    with pytest.raises(TypeError, match="torch.Tensor"):
        TABLE1_SPACE.validate_physical([list(TABLE2_OPTIMUM)])


# ----------------------------------------------------------------------------- in_bounds
def test_in_bounds_each_variable():
    b = TABLE1_SPACE.bounds()
    for j in range(8):
        lo, hi = float(b[0, j]), float(b[1, j])
        span = hi - lo
        x = opt(4)
        x[0, j], x[1, j], x[2, j], x[3, j] = lo, hi, lo - 1e-3 * span, hi + 1e-3 * span
        assert TABLE1_SPACE.in_bounds(x).tolist() == [True, True, False, False], COLUMNS[j]


def test_in_bounds_tolerance_is_relative_to_the_span():
    x = opt(2)
    span = 188.3 - 78.9
    x[0, 1] = 188.3 + 0.5e-9 * span
    x[1, 1] = 188.3 + 2e-9 * span
    assert TABLE1_SPACE.in_bounds(x).tolist() == [True, False]
    assert TABLE1_SPACE.in_bounds(x, atol=1e-8).tolist() == [True, True]


def test_in_bounds_l_range_of_table1_vs_law():
    # docs/model.md A15: L = 200 mm is inside the law's box but outside Table 1
    x = opt()
    x[0, 1] = 200.0
    assert not bool(TABLE1_SPACE.in_bounds(x)[0])
    assert bool(ParameterSpace.from_body_mass(30.0, 0.2).in_bounds(x)[0])


def test_as_table_lists_every_column():
    table = TABLE1_SPACE.as_table()
    for c in EXPECTED_COLUMNS:
        assert re.search(rf"^{c}\s", table, flags=re.M)
