"""Acceptance tests against the reference values of docs/model.md §10 at the paper's optimum chi*.

Every line of the §10 table is checked to 0.1 % (the acceptance criterion of §10) at a
converged resolution (``Resolution.converged()``) and at the default ``Resolution()``.

Note on a few of the reference component values (docs/model.md §13, E1): they were computed
with a midpoint time rule at M = 1600, which carries a small O(h^2) error from the kinks of
the positive parts. E.g. the pitch-rotational component is 0.02359734 W in the §10 table,
~0.0235966 W converged (-0.003 %), and the pitching-inertial one 0.0246572 rho_S in the
table against ~0.024654 rho_S converged (-0.013 %). Both are well inside the 0.1 % asserted
here.
"""

from __future__ import annotations

import pytest

from wingbo.constants import PhysicalConstants
from wingbo.physics import Resolution, UBETEvaluator
from wingbo.problems.hover import HoverProblem

RHO_S = 0.1081  # docs/model.md §1 / §9, kg m^-2
G = 9.8  # docs/model.md §1
MASS_G = 30.0  # docs/model.md §1
REL = 1e-3  # docs/model.md §10: "better than 0.1 % on every line"

# ---- docs/model.md §10 reference values at chi* (one wing, SI) -----------------------------------
REF = {
    "reynolds": 12735.58,
    "lift": 0.1482802,  # N
    "power_flap_trans": 0.5121781,
    "power_flap_rot": 0.02826587,
    "power_flap_added": 0.03824235,
    "power_pitch_trans": 0.004450676,
    "power_pitch_rot": 0.02359734,  # midpoint-M=1600 value; converged ~0.0235966 (see docstring)
    "power_pitch_added": 0.001239579,
    "power_aero": 0.6079739,
    "power_flap_inertial": 3.508039 * RHO_S,
    "power_pitch_inertial": 0.0246572 * RHO_S,  # midpoint value; converged ~0.024654 rho_S
    "power_inertial": 0.3818845,
    "power": 0.9898584,
    "power_inertial_net": 0.81944 * RHO_S,  # plain mean of P_f,I + P_r,I (docs/model.md §5, §10)
}
LIFT_G = 15.13063  # gram-force
LIFT_T_G = 14.03125
LIFT_A_G = 1.099381
P_STAR = 0.03299528  # W/g
SLACK_LIFT = 0.008708799  # 2F/(mg) - 1
RE_TERM_P51 = 0.02076199  # 13000/Re - 1, the (P51) penalty form; the slack is 1 - Re/13000
PENALIZED = 0.03299528  # no penalty at chi*
RATIO_AERO_INERTIAL = 1.5920

RESOLUTIONS = {
    "converged": Resolution.converged(),
    "default": Resolution(),
}


@pytest.fixture(scope="module", params=list(RESOLUTIONS))
def result(request, chi_star, converged_at_optimum):
    if request.param == "converged":
        return converged_at_optimum
    return UBETEvaluator(RESOLUTIONS[request.param]).evaluate(chi_star)


@pytest.mark.parametrize("name", list(REF))
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_cycle_mean_values(result, name):
    value = float(getattr(result, name))
    assert value == pytest.approx(REF[name], rel=REL), name


def test_reynolds_number_is_exact(result):
    # closed form, independent of the quadrature
    assert float(result.reynolds) == pytest.approx(REF["reynolds"], rel=1e-6)


def test_lift_in_grams_and_components(result):
    assert float(result.lift_g) == pytest.approx(LIFT_G, rel=REL)
    to_g = 1e3 / G
    assert float(result.lift_translational) * to_g == pytest.approx(LIFT_T_G, rel=REL)
    assert float(result.lift_added_mass) * to_g == pytest.approx(LIFT_A_G, rel=REL)
    # rotational and inertial means vanish (docs/model.md §6): below 1e-9 of the total
    assert abs(float(result.lift_rotational)) < 1e-9 * float(result.lift)
    assert abs(float(result.lift_inertial)) < 1e-9 * float(result.lift)
    total = (result.lift_translational + result.lift_rotational + result.lift_added_mass + result.lift_inertial)
    assert float(total) == pytest.approx(float(result.lift), rel=1e-14)
    assert float(result.lift_g) == pytest.approx(float(result.lift) * 1e3 / G, rel=1e-15)


def test_inertial_components_as_multiples_of_rho_s(result):
    assert float(result.power_flap_inertial) / RHO_S == pytest.approx(3.508039, rel=REL)
    assert float(result.power_pitch_inertial) / RHO_S == pytest.approx(0.0246572, rel=REL)
    assert float(result.power_inertial_net) / RHO_S == pytest.approx(0.81944, rel=REL)


def test_power_sums(result):
    aero = (result.power_flap_trans + result.power_flap_rot + result.power_flap_added
            + result.power_pitch_trans + result.power_pitch_rot + result.power_pitch_added)
    assert float(result.power_aero) == pytest.approx(float(aero), rel=1e-14)
    assert float(result.power_inertial) == pytest.approx(
        float(result.power_flap_inertial + result.power_pitch_inertial), rel=1e-14)
    assert float(result.power) == pytest.approx(float(result.power_aero + result.power_inertial), rel=1e-14)


def test_aero_to_inertial_ratio(result):
    assert float(result.power_aero / result.power_inertial) == pytest.approx(RATIO_AERO_INERTIAL, rel=REL)


def test_inflow_converged(result):
    assert int(result.nonconverged.sum()) == 0
    assert bool(result.converged.all())


@pytest.mark.parametrize("res_name", list(RESOLUTIONS))
def test_problem_quantities(res_name, chi_star):
    hp = HoverProblem(resolution=RESOLUTIONS[res_name])
    r = hp.evaluate_designs(chi_star)
    assert float(r.p_star) == pytest.approx(P_STAR, rel=REL)
    # slack_lift amplifies relative lift errors ~115x; at these resolutions it still meets 0.1 %
    assert float(r.slack_lift) == pytest.approx(SLACK_LIFT, rel=REL)
    re = float(r.ubet.reynolds)
    assert 13000.0 / re - 1.0 == pytest.approx(RE_TERM_P51, rel=REL)  # the P51 form (docs/model.md §7)
    assert float(r.slack_re) == pytest.approx(1.0 - REF["reynolds"] / 13000.0, rel=REL)  # 0.0203400
    assert float(r.slack_re) == pytest.approx(0.0203400, abs=1e-6)
    assert float(r.penalized) == pytest.approx(PENALIZED, rel=REL)
    assert float(r.penalized) == float(r.p_star)  # no penalty: both slacks positive
    assert bool(r.feasible)


def test_rho_s_linearity_of_inertial_power(chi_star):
    """docs/model.md §5, §9: P_m,a is independent of rho_S and P_m,i exactly proportional to it."""
    base = UBETEvaluator().evaluate(chi_star)
    other = UBETEvaluator(constants=PhysicalConstants(wing_areal_density=2 * RHO_S)).evaluate(chi_star)
    zero = UBETEvaluator(constants=PhysicalConstants(wing_areal_density=0.0)).evaluate(chi_star)
    assert float(other.power_aero) == pytest.approx(float(base.power_aero), rel=1e-14)
    assert float(other.power_inertial) == pytest.approx(2 * float(base.power_inertial), rel=1e-12)
    assert float(zero.power_inertial) == 0.0
    assert float(zero.lift) == pytest.approx(float(base.lift), rel=1e-9)  # inertial lift mean is zero
    # docs/model.md §9 calibration: P_m,a = 0.60797 W, P_m,i = 3.53270 rho_S W
    assert float(base.power_inertial) / RHO_S == pytest.approx(3.53270, rel=REL)


@pytest.mark.parametrize("res", [Resolution(n_span=40, n_time=80, scheme="midpoint"), Resolution.reference()],
                         ids=["midpoint-40x80", "reference-100x600"])
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_midpoint_schemes_at_optimum(res, chi_star):
    """docs/model.md §8: at chi* alone, midpoint N=40, M=80 already gives 0.1 % (F and P_m)."""
    r = UBETEvaluator(res).evaluate(chi_star)
    assert float(r.lift) == pytest.approx(REF["lift"], rel=REL)
    assert float(r.power) == pytest.approx(REF["power"], rel=REL)


def test_paper_reported_values_roughly(converged_at_optimum):
    """What the paper itself reports (docs/model.md §10, last paragraph): F ~ 15.05 g, P_m ~ 0.99 W,
    Re ~ 12,740, AR = 4.41; the model agrees to about 0.5 %."""
    r = converged_at_optimum
    assert float(r.lift_g) == pytest.approx(15.05, rel=0.01)
    assert float(r.power) == pytest.approx(0.99, rel=0.002)
    assert float(r.reynolds) == pytest.approx(12740, rel=0.001)
    assert float(r.aspect_ratio) == pytest.approx(4.41, abs=0.005)
