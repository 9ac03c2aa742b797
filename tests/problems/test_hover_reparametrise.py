"""``HoverSpec.reparametrise_re``: the hover problem's frequency coordinate read as the position
between f_lo and min(f_hi, f_Re) (``HoverProblem.designs_from_unit``), so that Re <= Re_max
holds by construction; the designs, outcomes and records are the plain problem's."""

from __future__ import annotations

import pytest
import torch

from wingbo.errors import ConfigError
from wingbo.problems.hover import HoverProblem
from wingbo.problems.hover_spec import HoverSpec

F64 = torch.float64
CHEAP = dict(n_span=4, n_time=8)
J_F = 3  # the frequency's index in the design vector


@pytest.fixture(scope="module")
def plain() -> HoverProblem:
    return HoverProblem(**CHEAP)


@pytest.fixture(scope="module")
def rep() -> HoverProblem:
    return HoverProblem(**CHEAP, reparametrise_re=True)


@pytest.fixture(scope="module")
def u512() -> torch.Tensor:
    return torch.quasirandom.SobolEngine(8, scramble=True, seed=1).draw(512, dtype=F64)


def _f_cap(problem: HoverProblem, u: torch.Tensor) -> torch.Tensor:
    """The frequency at which Re = Re_max for the other variables (Re is linear in f), from
    the plain box map and Re at f = f_hi, clipped to f_hi."""
    x = problem.space.from_unit(u)
    x[..., J_F] = problem.space.parameters[J_F].upper
    re_hi = problem._reynolds_si(problem.space.to_si(x))
    f_hi = problem.space.parameters[J_F].upper
    return torch.where(re_hi > problem.re_max, f_hi * problem.re_max / re_hi, torch.full_like(re_hi, f_hi))


def test_frequency_is_the_fourth_coordinate(plain):
    assert plain.space.columns.index("f_hz") == J_F


def test_flag_off_is_the_box_map(plain, u512):
    assert plain.spec.reparametrise_re is False
    assert torch.equal(plain.designs_from_unit(u512), plain.space.from_unit(u512))


def test_reynolds_slack_is_non_negative_everywhere(rep, u512):
    s = rep.reynolds_slack_unit(u512)
    assert s.shape == (512,)
    assert bool((s >= 0).all()), float(s.min())
    # the evaluator's own Re (the recorded slack) agrees
    out = rep.evaluate(u512)
    assert not bool(out.failed.any())
    assert bool((out.slacks[:, 1] >= 0).all()), float(out.slacks[:, 1].min())
    assert float((out.slacks[:, 1] - s).abs().max()) < 1e-12
    # while the plain map of the same points breaks the limit often
    assert bool((HoverProblem(**CHEAP).reynolds_slack_unit(u512) < 0).any())


def test_the_face_s_1_is_the_re_limit_where_it_binds(rep, plain, u512):
    u1 = u512.clone()
    u1[:, J_F] = 1.0
    x = rep.designs_from_unit(u1)
    f_hi = rep.space.parameters[J_F].upper
    cap = _f_cap(rep, u1)
    binds = cap < f_hi
    assert 0.2 < float(binds.double().mean()) < 0.95  # both cases occur
    s = rep.reynolds_slack_unit(u1)
    assert bool((s[binds] >= 0).all()) and float(s[binds].max()) < 1e-9
    assert float((x[binds, J_F] - cap[binds]).abs().max()) < 1e-9
    # where the cap does not bind, s = 1 is the box's upper bound, as without the flag
    assert bool((x[~binds, J_F] == f_hi).all())
    assert torch.equal(x[~binds], plain.designs_from_unit(u1[~binds]))
    assert bool((s[~binds] > 0).all())


def test_frequency_is_affine_in_s_between_f_lo_and_the_cap(rep, u512):
    x = rep.designs_from_unit(u512)
    cap = _f_cap(rep, u512)
    f_lo = rep.space.parameters[J_F].lower
    expected = f_lo + u512[:, J_F] * (cap - f_lo)
    assert float((x[:, J_F] - expected).abs().max()) < 1e-9
    assert bool((x[:, J_F] <= cap + 1e-12).all())


def test_the_other_coordinates_are_unchanged(rep, u512):
    x = rep.designs_from_unit(u512)
    box = rep.space.from_unit(u512)
    others = [j for j in range(8) if j != J_F]
    assert torch.equal(x[:, others], box[:, others])
    assert not torch.equal(x[:, J_F], box[:, J_F])


def test_a_lower_frequency_bound_above_f_re_wins(u512):
    p = HoverProblem(**CHEAP, reparametrise_re=True, bounds=(("f", 10.0, 30.0),))
    x = p.designs_from_unit(u512)
    cap = _f_cap(p, u512)
    s = p.reynolds_slack_unit(u512)
    low = cap < 10.0
    assert low.any() and (~low).any()
    assert bool((x[low, J_F] == 10.0).all())  # no room: f = f_lo whatever s
    assert bool((s[low] < 0).all())
    assert bool((s[~low] >= 0).all())
    assert bool(((x[:, J_F] >= 10.0) & (x[:, J_F] <= 30.0)).all())


def test_outcome_equals_the_plain_problem_at_the_mapped_design(rep, plain, u512):
    u = u512[:64]
    a = rep.evaluate(u)
    b = plain.evaluate(plain.space.to_unit(rep.designs_from_unit(u)))
    assert not bool(a.failed.any()) and not bool(b.failed.any())
    assert float(((a.objective - b.objective) / b.objective).abs().max()) < 1e-12
    assert float((a.slacks - b.slacks).abs().max()) < 1e-12
    assert float(((a.penalized - b.penalized) / b.penalized).abs().max()) < 1e-12
    assert set(a.extras) == set(b.extras)
    for k in ("lift_g", "power_w", "reynolds"):
        assert float(((a.extras[k] - b.extras[k]) / b.extras[k]).abs().max()) < 1e-12, k


def test_designs_from_unit_gradient_matches_finite_differences(rep):
    u = 0.05 + 0.9 * torch.quasirandom.SobolEngine(8, scramble=True, seed=2).draw(6, dtype=F64)
    x = u.clone().requires_grad_(True)
    d = rep.designs_from_unit(x)
    jac = torch.stack([torch.autograd.grad(d[:, i].sum(), x, retain_graph=True)[0] for i in range(8)], 1)  # n x 8 x 8
    h = 1e-6
    fd = torch.stack([(rep.designs_from_unit(u + h * e) - rep.designs_from_unit(u - h * e)) / (2 * h)
                      for e in torch.eye(8, dtype=F64)], -1)
    assert float((jac - fd).abs().max()) < 1e-6 * (1 + float(fd.abs().max()))
    # where the cap binds the frequency depends on r0, L, C_R, f and phi_m (Re's variables);
    # elsewhere it is the box's map of u_f alone
    cap = _f_cap(rep, u)
    binds = cap < rep.space.parameters[J_F].upper
    assert binds.any() and (~binds).any()
    assert bool((jac[binds][:, J_F, [0, 1, 2, 4]].abs() > 0).all())
    box_row = torch.zeros(8, dtype=F64)
    box_row[J_F] = rep.space.parameters[J_F].span
    assert torch.equal(jac[~binds][:, J_F], box_row.expand(int((~binds).sum()), 8))


def test_evaluate_gradients_match_finite_differences(rep):
    u = 0.05 + 0.9 * torch.quasirandom.SobolEngine(8, scramble=True, seed=2).draw(6, dtype=F64)
    out = rep.evaluate(u, with_gradients=True)
    assert out.objective_grad.shape == (6, 8) and out.slack_grad.shape == (6, 2, 8)
    h = 1e-6
    E = torch.eye(8, dtype=F64) * h
    up = (u.unsqueeze(1) + E).reshape(-1, 8)
    um = (u.unsqueeze(1) - E).reshape(-1, 8)
    op, om = rep.evaluate(up), rep.evaluate(um)
    fd_obj = ((op.objective - om.objective) / (2 * h)).reshape(6, 8)
    fd_sl = ((op.slacks - om.slacks) / (2 * h)).reshape(6, 8, 2).transpose(1, 2)
    assert float((fd_obj - out.objective_grad).abs().max()) < 1e-6 * float(fd_obj.abs().max())
    for k in range(2):
        scale = float(fd_sl[:, k].abs().max())
        assert float((fd_sl[:, k] - out.slack_grad[:, k]).abs().max()) < 1e-6 * scale, k
    # where the cap binds (f_lo = 0): slack_re = 1 - (1 - 1e-12) s, a function of s alone
    binds = _f_cap(rep, u) < rep.space.parameters[J_F].upper
    g = out.slack_grad[binds, 1]
    assert float((g[:, J_F] + 1.0).abs().max()) < 1e-9
    assert float(g[:, [0, 1, 2, 4, 5, 6, 7]].abs().max()) < 1e-9


def test_recorded_design_columns_show_the_physical_frequency(rep, plain, u512):
    u = u512[:32]
    cols = rep.design_columns(u)
    assert list(cols) == list(rep.space.columns)
    x = rep.designs_from_unit(u)
    for j, name in enumerate(rep.space.columns):
        assert (cols[name] == x[:, j].numpy()).all(), name
    box_f = plain.design_columns(u)["f_hz"]
    assert (cols["f_hz"] != box_f).any() and (cols["f_hz"] <= box_f + 1e-12).all()
    # the recorded design, evaluated as a design, gives the recorded outcome
    des = rep.space.dict_to_tensor(cols)
    r = rep.evaluate_designs(des)
    o = rep.evaluate(u)
    assert float((r.p_star.double() - o.objective).abs().max()) < 1e-12 * float(o.objective.abs().max())


def test_spec_validation_and_metadata():
    with pytest.raises(ConfigError) as exc:
        HoverSpec(reparametrise_re="yes")
    assert str(exc.value) == "reparametrise_re must be true or false, got 'yes'"
    with pytest.raises(ConfigError) as exc:
        HoverSpec(reparametrise_re=1)
    assert str(exc.value) == "reparametrise_re must be true or false, got 1"
    with pytest.raises(ConfigError) as exc:
        HoverSpec.from_dict({"reparametrise_re": "yes"})
    assert str(exc.value) == "problem.reparametrise_re must be true or false, got 'yes'"
    spec = HoverSpec(reparametrise_re=True, **CHEAP)
    assert HoverSpec.from_dict(spec.to_dict()) == spec
    assert spec.to_dict()["reparametrise_re"] is True
    # the identity carries the flag only when it is on (old identities still match)
    assert spec.identity()["reparametrise_re"] is True
    assert "reparametrise_re" not in HoverSpec(**CHEAP).identity()
    assert not spec.is_default and HoverSpec().is_default
    problem = spec.build()
    assert isinstance(problem, HoverProblem) and problem.spec.reparametrise_re is True
    assert problem.describe()["reparametrise_re"] is True
    assert HoverProblem(**CHEAP).describe()["reparametrise_re"] is False


def test_known_constraint_is_the_reparametrised_slack(rep, u512):
    (kc,) = rep.known_constraints
    assert kc.index == rep.constraint_names.index("reynolds") == 1
    assert torch.equal(kc.fn(u512), rep.reynolds_slack_unit(u512))
    assert bool((kc.fn(u512) >= 0).all())
    # batch shapes: ... x 8
    assert kc.fn(u512.reshape(8, 64, 8)).shape == (8, 64)


def test_float32_keeps_the_re_limit_at_s_1(u512):
    """The cap's margin follows the dtype (1 - 1e-12 rounds to 1 in float32)."""
    p = HoverProblem(**CHEAP, reparametrise_re=True, dtype="float32")
    u1 = u512.clone()
    u1[:, J_F] = 1.0
    out = p.evaluate(u1)
    assert bool((out.slacks[:, 1] >= 0).all()), float(out.slacks[:, 1].min())
