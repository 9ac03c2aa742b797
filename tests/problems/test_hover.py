"""Acceptance tests of the hover problem (docs/model.md §7, P34-P39, P43, P50-P52)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from wingbo.constants import PhysicalConstants
from wingbo.physics import Resolution
from wingbo.problems.hover import OUTPUT_COLUMNS, HoverProblem
from wingbo.space import PAPER_OPTIMUM, TABLE1_SPACE, DesignError, ParameterSpace

F64 = torch.float64
# docs/model.md §10 at chi*
P_STAR = 0.03299528  # W/g
SLACK_LIFT = 0.008708799  # 2F/(mg) - 1
RE = 12735.58
PENALIZED = 0.03299528
G = 9.8
NAMES = ["r0", "L", "C_R", "f", "phi_m", "theta_root", "theta_tip", "c_theta"]


def design(**changes) -> torch.Tensor:
    x = list(PAPER_OPTIMUM)
    for k, v in changes.items():
        x[NAMES.index(k)] = v
    return torch.tensor([x], dtype=F64)


@pytest.fixture(scope="module")
def hp() -> HoverProblem:
    return HoverProblem()


def u_of(x: torch.Tensor) -> torch.Tensor:
    return TABLE1_SPACE.to_unit(x)


# ----------------------------------------------------------------------------- at chi*
def test_objective_slacks_penalty_at_optimum(hp):
    r = hp.evaluate_designs(design())
    assert float(r.p_star) == pytest.approx(P_STAR, rel=1e-3)
    assert float(r.slack_lift) == pytest.approx(SLACK_LIFT, rel=1e-3)
    assert float(r.slack_re) == pytest.approx(1 - RE / 13000, rel=1e-4)  # RE is rounded to 7 digits
    assert float(r.penalized) == pytest.approx(PENALIZED, rel=1e-3)
    assert float(r.penalized) == float(r.p_star)
    assert bool(r.feasible)
    # definitions (docs/model.md §7): P* = P_m / m [W/g], slack = 2F/(m g) - 1 with m in kg
    assert float(r.p_star) == pytest.approx(float(r.ubet.power) / 30.0, rel=1e-15)
    assert float(r.slack_lift) == pytest.approx(2 * float(r.ubet.lift) / (0.030 * G) - 1, rel=1e-12)
    assert hp.weight == pytest.approx(0.030 * G, rel=1e-15)


def test_outcome_on_unit_cube_at_optimum(hp):
    o = hp.evaluate(u_of(design()))
    assert o.n == 1 and o.objective.dtype == F64 and o.slacks.shape == (1, 2)
    assert float(o.objective[0]) == pytest.approx(P_STAR, rel=1e-3)
    assert float(o.slacks[0, 0]) == pytest.approx(SLACK_LIFT, rel=1e-3)
    assert float(o.slacks[0, 1]) == pytest.approx(1 - RE / 13000, rel=1e-4)
    assert float(o.penalized[0]) == pytest.approx(PENALIZED, rel=1e-3)
    assert o.failed.tolist() == [False] and o.feasible.tolist() == [True]
    assert o.message(0) == ""
    assert o.objective_grad is None and o.slack_grad is None
    assert hp.constraint_names == ("lift", "reynolds")
    assert hp.variable_names == TABLE1_SPACE.columns


# ----------------------------------------------------------------------------- penalty (P51)
def test_lift_penalty_positive_and_quadratic(hp):
    """F = P* + r min(2F/(mg) - 1, 0)^2 with r = 1000 (P51)."""
    x = design().repeat(4, 1)
    x[:, 3] = torch.tensor([6.54, 6.0, 5.0, 4.0], dtype=F64)  # lower f: less lift, Re still fine
    r = hp.evaluate_designs(x)
    assert r.feasible.tolist() == [True, False, False, False]
    assert bool((r.slack_re > 0).all())
    slack = r.slack_lift[1:]
    assert bool((slack < 0).all())
    penalty = r.penalized[1:] - r.p_star[1:]
    assert bool((penalty > 0).all())
    assert torch.allclose(penalty, 1000.0 * slack**2, rtol=1e-12, atol=0)
    # quadratic: the penalty grows with the square of the violation
    assert bool((penalty[1:] > penalty[:-1]).all())
    assert float(r.penalized[0]) == float(r.p_star[0])


def test_reynolds_penalty_uses_the_p51_form(hp):
    """Re > 13000: F = P* + s (13000/Re - 1)^2 with s = 1000 (P51, A12); the slack is 1 - Re/13000."""
    x = design(f=8.0)  # Re = 12735.58 * 8 / 6.54 ~ 15579
    r = hp.evaluate_designs(x)
    re = float(r.ubet.reynolds)
    assert re == pytest.approx(RE * 8.0 / 6.54, rel=1e-6)
    assert float(r.slack_re) == pytest.approx(1 - re / 13000, rel=1e-14)
    assert float(r.slack_re) < 0 and not bool(r.feasible)
    lift_term = 1000.0 * min(float(r.slack_lift), 0.0) ** 2
    expected = float(r.p_star) + lift_term + 1000.0 * (13000 / re - 1) ** 2
    assert float(r.penalized) == pytest.approx(expected, rel=1e-13)
    assert float(r.penalized) > float(r.p_star)


def test_penalty_is_continuous_at_the_reynolds_limit():
    re = float(HoverProblem().evaluate_designs(design()).ubet.reynolds)
    hp = HoverProblem(re_max=re * (1 + 1e-9))
    r = hp.evaluate_designs(design())
    assert bool(r.feasible) and float(r.penalized) == float(r.p_star)
    hp2 = HoverProblem(re_max=re * (1 - 1e-6))
    r2 = hp2.evaluate_designs(design())
    assert not bool(r2.feasible)
    assert 0 < float(r2.penalized - r2.p_star) < 1e-8


# ----------------------------------------------------------------------------- known constraint
def test_known_reynolds_slack_equals_evaluated(hp):
    u = torch.rand(6, 8, dtype=F64, generator=torch.Generator().manual_seed(4))
    u[0] = u_of(design())[0]
    (known,) = hp.known_constraints
    assert known.index == 1 and hp.constraint_names[known.index] == "reynolds"
    closed = known.fn(u)
    o = hp.evaluate(u)
    assert closed.shape == (6,)
    assert torch.allclose(closed, o.slacks[:, 1], rtol=1e-13, atol=1e-15)
    assert torch.allclose(hp.reynolds_slack_unit(u.reshape(2, 3, 8)), closed.reshape(2, 3), rtol=1e-15, atol=0)
    # differentiable
    uu = u.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(known.fn(uu).sum(), uu)
    assert bool(torch.isfinite(g).all()) and float(g[:, 5:].abs().max()) == 0.0


# ----------------------------------------------------------------------------- gradients
def central_fd(hp, u, h=1e-6):
    n, d = u.shape
    obj = torch.zeros(n, d, dtype=F64)
    sl = torch.zeros(n, 2, d, dtype=F64)
    for j in range(d):
        up, um = u.clone(), u.clone()
        up[:, j] += h
        um[:, j] -= h
        op, om = hp.evaluate(up), hp.evaluate(um)
        obj[:, j] = (op.objective - om.objective) / (2 * h)
        sl[:, :, j] = (op.slacks - om.slacks) / (2 * h)
    return obj, sl


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_gradients_match_finite_differences(hp):
    u = torch.cat([u_of(design()), torch.tensor([[0.4, 0.6, 0.5, 0.3, 0.55, 0.45, 0.7, 0.35],
                                                 [0.8, 0.2, 0.9, 0.6, 0.3, 0.2, 0.5, 0.8]], dtype=F64)])
    o = hp.evaluate(u, with_gradients=True)
    assert o.objective_grad.shape == (3, 8) and o.slack_grad.shape == (3, 2, 8)
    assert o.objective_grad.dtype == F64
    fd_obj, fd_sl = central_fd(hp, u)
    assert torch.allclose(o.objective_grad, fd_obj, rtol=1e-5, atol=1e-9)
    assert torch.allclose(o.slack_grad, fd_sl, rtol=1e-5, atol=1e-9)
    # values are unchanged by asking for gradients
    plain = hp.evaluate(u)
    assert torch.allclose(plain.objective, o.objective, rtol=1e-12, atol=0)
    assert torch.allclose(plain.slacks, o.slacks, rtol=1e-10, atol=1e-14)


def test_gradient_of_known_slack_matches_problem_gradient(hp):
    u = u_of(design())
    o = hp.evaluate(u, with_gradients=True)
    uu = u.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(hp.reynolds_slack_unit(uu).sum(), uu)
    assert torch.allclose(o.slack_grad[:, 1], g, rtol=1e-12, atol=1e-15)


# ----------------------------------------------------------------------------- custom settings
def test_custom_mass():
    hp20 = HoverProblem(mass_g=20.0)
    r = hp20.evaluate_designs(design())
    assert float(r.p_star) == pytest.approx(float(r.ubet.power) / 20.0, rel=1e-15)
    assert float(r.slack_lift) == pytest.approx(2 * float(r.ubet.lift) / (0.020 * G) - 1, rel=1e-12)
    assert float(r.slack_lift) == pytest.approx((1 + SLACK_LIFT) * 1.5 - 1, rel=1e-3)
    hp60 = HoverProblem(mass_g=60.0)
    r60 = hp60.evaluate_designs(design())
    assert float(r60.slack_lift) < 0
    assert float(r60.penalized) == pytest.approx(float(r60.p_star) + 1000 * float(r60.slack_lift) ** 2, rel=1e-13)


def test_custom_re_max_and_penalties():
    hp = HoverProblem(re_max=12000.0, penalty_lift=10.0, penalty_re=50.0, mass_g=40.0)
    r = hp.evaluate_designs(design())
    re = float(r.ubet.reynolds)
    assert float(r.slack_re) == pytest.approx(1 - re / 12000, rel=1e-14)
    expected = float(r.p_star) + 10.0 * float(r.slack_lift) ** 2 + 50.0 * (12000 / re - 1) ** 2
    assert float(r.slack_lift) < 0
    assert float(r.penalized) == pytest.approx(expected, rel=1e-13)
    free = HoverProblem(re_max=12000.0, penalty_lift=0.0, penalty_re=0.0, mass_g=40.0).evaluate_designs(design())
    assert float(free.penalized) == float(free.p_star)
    d = hp.describe()
    assert (d["mass_g"], d["re_max"], d["penalty_lift"], d["penalty_re"]) == (40.0, 12000.0, 10.0, 50.0)


def test_custom_constants_and_resolution():
    consts = PhysicalConstants(air_density=1.225, gravity=9.81)
    hp = HoverProblem(constants=consts, resolution=Resolution(n_span=8, n_time=24))
    r = hp.evaluate_designs(design())
    # docs/model.md A14: ISA rho = 1.225 gives Re = 12958 (+1.7 %) and F = 15.40 g (+2.3 %) (at g = 9.8)
    assert float(r.ubet.reynolds) == pytest.approx(12958, rel=1e-4)
    assert float(r.ubet.lift) * 1e3 / 9.8 == pytest.approx(15.40, abs=0.01)
    assert hp.weight == pytest.approx(0.030 * 9.81, rel=1e-15)
    assert float(r.slack_lift) == pytest.approx(2 * float(r.ubet.lift) / (0.030 * 9.81) - 1, rel=1e-12)
    assert hp.describe()["resolution"]["n_span"] == 8


def test_scaling_law_space():
    hp = HoverProblem(space=ParameterSpace.from_body_mass(30.0, 0.2))
    b = hp.raw_bounds
    assert float(b[0, 1]) == pytest.approx(138.9, abs=0.05) and float(b[1, 1]) == pytest.approx(208.3, abs=0.05)
    o = hp.evaluate(torch.full((1, 8), 0.5, dtype=F64))
    assert not bool(o.failed[0])
    assert torch.equal(HoverProblem().raw_bounds, TABLE1_SPACE.bounds())


# ----------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize("kwargs,match", [
    (dict(mass_g=0.0), "mass_g"), (dict(mass_g=-30.0), "mass_g"), (dict(mass_g=math.nan), "mass_g"),
    (dict(mass_g=math.inf), "mass_g"), (dict(re_max=0.0), "re_max"), (dict(re_max=math.inf), "re_max"),
    (dict(penalty_lift=-1.0), "penalty_lift"), (dict(penalty_re=math.nan), "penalty_re"),
])
def test_bad_settings_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HoverProblem(**kwargs)


def test_bad_points_rejected(hp):
    with pytest.raises(ValueError, match=r"shape \(n, 8\)"):
        hp.evaluate(torch.zeros(3, 7, dtype=F64))
    with pytest.raises(ValueError, match=r"shape \(n, 8\)"):
        hp.evaluate(torch.zeros(8, dtype=F64))
    with pytest.raises(ValueError, match="finite"):
        hp.evaluate(torch.full((2, 8), math.nan, dtype=F64))


def test_non_physical_point_fails_with_message_never_raises(hp):
    u = torch.full((1, 8), 0.5, dtype=F64)
    u[0, 1] = -1.0  # L = 78.9 - 109.4 < 0
    o = hp.evaluate(u)
    assert o.failed.tolist() == [True]
    assert math.isnan(float(o.objective[0])) and bool(torch.isnan(o.slacks).all())
    assert "DesignError" in o.message(0) and "L_mm = -30.5" in o.message(0) and "must be > 0" in o.message(0)
    assert not bool(o.feasible[0])


def test_one_non_physical_point_does_not_fail_the_others(hp):
    u = torch.full((3, 8), 0.5, dtype=F64)
    u[1, 1] = -1.0
    o = hp.evaluate(u)
    assert o.failed.tolist() == [False, True, False]
    good = hp.evaluate(u[[0]])
    assert torch.equal(o.objective[[0, 2]], good.objective.repeat(2))
    assert "L_mm" in o.message(1) and o.message(0) == "" and o.message(2) == ""
    assert math.isnan(float(o.objective[1])) and not bool(o.extras["feasible"][1])


def test_evaluate_designs_validates(hp):
    with pytest.raises(DesignError, match=r"row 0: phi_m_deg = 120\.0 must be <= 90 deg"):
        hp.evaluate_designs(design(phi_m=120.0))


# ----------------------------------------------------------------------------- output columns
def test_output_columns(hp):
    x = design().repeat(2, 1)
    x[1, 3] = 4.0
    r = hp.evaluate_designs(x)
    cols = hp.output_columns(r)
    assert list(cols) == list(OUTPUT_COLUMNS)
    for name, v in cols.items():
        assert isinstance(v, np.ndarray) and v.shape == (2,), name
    assert cols["lift_g"][0] == pytest.approx(15.13063, rel=1e-3)
    assert np.allclose(cols["lift_total_g"], 2 * cols["lift_g"], rtol=1e-15)
    assert np.all(cols["weight_g"] == 30.0)
    assert cols["area_mm2"][0] == pytest.approx(7336.506, rel=1e-6)
    assert cols["r2_mm"][0] == pytest.approx(156.0008, rel=1e-6)
    assert cols["mean_chord_mm"][0] == pytest.approx(40.80143, rel=1e-6)
    assert cols["reynolds"][0] == pytest.approx(RE, rel=1e-6)
    assert cols["p_star_w_per_g"][0] == pytest.approx(P_STAR, rel=1e-3)
    assert cols["feasible"].tolist() == [True, False] and cols["feasible"].dtype == bool
    assert cols["converged"].tolist() == [True, True]
    assert cols["nonconverged_points"].dtype == np.int64
    assert np.allclose(cols["power_w"], cols["power_aero_w"] + cols["power_inertial_w"], rtol=1e-14)
    parts = sum(cols[k] for k in OUTPUT_COLUMNS if k.startswith(("power_flap_", "power_pitch_")))
    assert np.allclose(parts, cols["power_w"], rtol=1e-14)
    # the Outcome records the same columns as extras
    o = hp.evaluate(u_of(x))
    assert sorted(o.extras) == sorted(OUTPUT_COLUMNS)
    assert np.allclose(o.extras["lift_g"].numpy(), cols["lift_g"], rtol=1e-14)
