"""Known-constraint elimination (``wingbo.optim.bo.elimination.KnownElimination`` and
on in bo whenever a known constraint is monotone): detection of the monotone coordinate, the root, the maps
between the problem's cube and BO's search cube, and a BO run that proposes only points that
satisfy the eliminated constraint."""

from __future__ import annotations

import io

import pytest
import torch

from wingbo.optim.bo import BayesianOptimizer
from wingbo.optim.bo.elimination import KnownElimination
from wingbo.problems.base import KnownConstraint, Outcome, Problem
from wingbo.problems.hover import HoverProblem

from tests.optim.test_bo import FAST

F64 = torch.float64


def _open_cube(n: int, d: int, seed: int = 3) -> torch.Tensor:
    """``n x d`` points strictly inside the unit cube."""
    g = torch.Generator().manual_seed(seed)
    return 1e-3 + (1 - 2e-3) * torch.rand(n, d, dtype=F64, generator=g)


def _err(a: torch.Tensor, b: torch.Tensor) -> float:
    """The largest absolute difference (shapes must agree)."""
    assert a.shape == b.shape
    return float((a - b).abs().max())


def _elim(fn, dim: int, index: int = 0) -> KnownElimination:
    e = KnownElimination.detect([KnownConstraint(index, fn)], dim)
    assert e is not None
    return e


# ---------------------------------------------------------------------------------------- detection
def test_hover_reynolds_constraint_is_eliminated_in_the_frequency():
    p = HoverProblem(n_span=4, n_time=8)
    e = KnownElimination.detect(p.known_constraints, p.dim)
    assert e is not None
    assert e.j == p.space.columns.index("f_hz") == 3
    assert e.decreasing is True
    assert e.index == 1 == p.constraint_names.index("reynolds")
    # every mapped point satisfies Re <= Re_max, and f = f_cap maps onto the constraint
    v = _open_cube(64, p.dim)
    assert bool((p.reynolds_slack_unit(e.to_problem(v)) >= 0).all())
    v1 = v.clone()
    v1[:, 3] = 1.0
    u1 = e.to_problem(v1)
    binds = e.root(v1) < 1.0  # Re reaches Re_max below the box's upper f
    assert binds.any()
    s = p.reynolds_slack_unit(u1)
    assert bool((s[binds] >= 0).all()) and float(s[binds].max()) < 1e-12


def test_linear_decreasing_constraint():
    e = _elim(lambda u: 0.7 - u[..., 0], 2)
    assert (e.j, e.decreasing, e.index) == (0, True, 0)
    v = _open_cube(200, 2)
    r = e.root(v)
    assert r.shape == (200,)
    assert float((r - 0.7).abs().max()) < 1e-15
    assert bool((0.7 - r >= 0).all())  # the root is on the feasible side
    u = e.to_problem(v)
    assert torch.equal(u[:, 1], v[:, 1])  # the other coordinate is unchanged
    assert torch.equal(u[:, 0], v[:, 0] * r)
    assert bool((0.7 - u[:, 0] >= 0).all())
    assert _err(e.to_search(u), v) < 1e-12


def test_linear_increasing_constraint_in_the_second_coordinate():
    e = _elim(lambda u: u[..., 1] - 0.3, 3, index=2)
    assert (e.j, e.decreasing, e.index) == (1, False, 2)
    v = _open_cube(200, 3)
    r = e.root(v)
    assert float((r - 0.3).abs().max()) < 1e-15 and bool((r - 0.3 >= 0).all())
    u = e.to_problem(v)
    assert torch.equal(u[:, 1], r + v[:, 1] * (1 - r))
    assert torch.equal(u[:, [0, 2]], v[:, [0, 2]])
    assert bool((u[:, 1] - 0.3 >= 0).all())
    assert _err(e.to_search(u), v) < 1e-12


def test_coupled_constraint_maps_into_the_feasible_set_and_round_trips():
    fn = lambda u: 1.2 - u[..., 0] - 0.4 * u[..., 1] ** 2 - 0.3 * u[..., 2]  # noqa: E731
    e = _elim(fn, 3)
    assert (e.j, e.decreasing) == (0, True)  # mean effects 1, 0.4 and 0.3
    v = _open_cube(500, 3)
    u = e.to_problem(v)
    assert bool((fn(u) >= 0).all())
    assert bool(((u >= 0) & (u <= 1)).all())
    assert _err(e.to_search(u), v) < 1e-12
    # the exact root where the interval is inside (0, 1): c(r) ~ 0
    r = e.root(v)
    inner = (r > 0) & (r < 1)
    assert inner.any()
    x = v.clone()
    x[:, 0] = r
    c = fn(x)[inner]
    assert bool((c >= 0).all()) and float(c.max()) < 1e-14
    # the face v_0 = 1 maps onto the constraint (or the upper bound where it does not bind)
    v1 = v.clone()
    v1[:, 0] = 1.0
    assert torch.equal(e.to_problem(v1)[:, 0], r)


def test_the_coordinate_where_the_constraint_changes_most_is_chosen():
    assert _elim(lambda u: 1.0 - u[..., 0] - 2.0 * u[..., 1], 2).j == 1
    assert _elim(lambda u: 1.0 - 3.0 * u[..., 0] - u[..., 1], 2).j == 0
    # ties (within 1 %): the lower index
    assert _elim(lambda u: 1.0 - u[..., 0] - u[..., 1], 2).j == 0
    assert _elim(lambda u: 1.0 - u[..., 0] - 1.005 * u[..., 1], 2).j == 0
    assert _elim(lambda u: 1.0 - u[..., 0] - 1.05 * u[..., 1], 2).j == 1
    # a coordinate in which the constraint does not change is never chosen
    e = _elim(lambda u: u[..., 2] - 0.5 + 0.0 * u[..., 0], 3)
    assert (e.j, e.decreasing) == (2, False)


def test_non_monotone_constraints_are_not_eliminated():
    disc = KnownConstraint(0, lambda u: 0.1 - (u[..., 0] - 0.5) ** 2 - (u[..., 1] - 0.5) ** 2)
    assert KnownElimination.detect([disc], 2) is None
    saddle = KnownConstraint(0, lambda u: (u[..., 0] - 0.5) * (u[..., 1] - 0.5))
    assert KnownElimination.detect([saddle], 2) is None
    # constant in every coordinate: nothing to eliminate
    assert KnownElimination.detect([KnownConstraint(0, lambda u: 0.5 + 0.0 * u[..., 0])], 2) is None
    # non-finite values: that coordinate is skipped
    assert KnownElimination.detect([KnownConstraint(0, lambda u: 0.5 - u[..., 0].log())], 2) is None
    assert KnownElimination.detect([], 2) is None


def test_the_first_monotone_constraint_wins():
    disc = KnownConstraint(0, lambda u: 0.1 - (u[..., 0] - 0.5) ** 2 - (u[..., 1] - 0.5) ** 2)
    lin = KnownConstraint(2, lambda u: u[..., 1] - 0.3)
    other = KnownConstraint(1, lambda u: 0.8 - u[..., 0])
    e = KnownElimination.detect([disc, lin, other], 2)
    assert (e.index, e.j, e.decreasing) == (2, 1, False)
    e = KnownElimination.detect([other, lin], 2)
    assert (e.index, e.j, e.decreasing) == (1, 0, True)


# ---------------------------------------------------------------------------------------- edge cases
def test_empty_and_full_intervals_decreasing():
    # c = 0.5 - u0 - u1: for u1 > 0.5 no u0 is feasible (root 0), else root 0.5 - u1
    fn = lambda u: 0.5 - u[..., 0] - u[..., 1]  # noqa: E731
    e = _elim(fn, 2)
    assert (e.j, e.decreasing) == (0, True)
    u = torch.tensor([[0.3, 0.8], [0.0, 0.9], [0.2, 0.1]], dtype=F64)
    r = e.root(u)
    assert r[0] == 0.0 and r[1] == 0.0
    assert abs(float(r[2]) - 0.4) < 1e-15
    v = e.to_search(u)
    assert v[0, 0] == 1.0 and v[1, 0] == 1.0  # empty interval: v_j = 1
    assert float(v[2, 0]) == pytest.approx(0.5, abs=1e-12)
    assert torch.equal(v[:, 1], u[:, 1])
    p = e.to_problem(torch.tensor([[0.7, 0.8], [1.0, 0.6]], dtype=F64))
    assert p[0, 0] == 0.0 and p[1, 0] == 0.0  # the interval's only end
    # a point outside its feasible interval goes outside the search cube (v_j > 1)
    v_out = e.to_search(torch.tensor([[0.6, 0.1]], dtype=F64))
    assert float(v_out[0, 0]) == pytest.approx(1.5, rel=1e-12)
    # a constraint that holds on the whole cube: root 1, the maps are the identity
    e_full = _elim(lambda u: 2.0 - u[..., 0] - u[..., 1], 2)
    w = _open_cube(50, 2)
    assert bool((e_full.root(w) == 1.0).all())
    assert torch.equal(e_full.to_problem(w), w) and torch.equal(e_full.to_search(w), w)


def test_empty_and_full_intervals_increasing():
    # c = u0 + u1 - 1.5: for u1 < 0.5 no u0 is feasible (root 1), else root 1.5 - u1
    fn = lambda u: u[..., 0] + u[..., 1] - 1.5  # noqa: E731
    e = _elim(fn, 2)
    assert (e.j, e.decreasing) == (0, False)
    u = torch.tensor([[0.3, 0.2], [1.0, 0.0], [0.9, 0.7]], dtype=F64)
    r = e.root(u)
    assert r[0] == 1.0 and r[1] == 1.0
    assert abs(float(r[2]) - 0.8) < 1e-15 and float(fn(torch.tensor([[float(r[2]), 0.7]], dtype=F64))) >= 0
    v = e.to_search(u)
    assert v[0, 0] == 0.0 and v[1, 0] == 0.0  # empty interval: v_j = 0
    assert float(v[2, 0]) == pytest.approx(0.5, abs=1e-12)
    assert torch.equal(e.to_problem(torch.tensor([[0.3, 0.2]], dtype=F64))[:, 0], torch.ones(1, dtype=F64))
    # below the interval: v_j < 0
    assert float(e.to_search(torch.tensor([[0.4, 0.7]], dtype=F64))[0, 0]) == pytest.approx(-2.0, rel=1e-12)
    e_full = _elim(lambda u: u[..., 0] + u[..., 1] + 0.1, 2)
    w = _open_cube(50, 2)
    assert bool((e_full.root(w) == 0.0).all())
    assert torch.equal(e_full.to_problem(w), w) and torch.equal(e_full.to_search(w), w)


def test_maps_take_batch_shapes_and_do_not_modify_their_input():
    e = _elim(lambda u: 0.7 - u[..., 0] - 0.2 * u[..., 1], 2)
    v = _open_cube(12, 2).reshape(3, 4, 2)
    before = v.clone()
    u = e.to_problem(v)
    assert u.shape == (3, 4, 2) and e.root(v).shape == (3, 4)
    assert torch.equal(v, before)
    assert torch.equal(u.reshape(12, 2), e.to_problem(v.reshape(12, 2)))
    assert _err(e.to_search(u), v) < 1e-12


# ---------------------------------------------------------------------------------------- BO
def _known(u: torch.Tensor) -> torch.Tensor:
    return 0.9 - u[..., 0] - 0.5 * u[..., 1]


class Wedge(Problem):
    """min (x0-1)^2 + (x1-1)^2  s.t.  x1 >= 0.1 (modelled), 0.9 - x0 - 0.5 x1 >= 0 (known).

    The optimum lies on the known constraint (x* = (0.5, 0.8))."""

    name = "wedge"
    dim = 2
    constraint_names = ("x1", "wedge")

    @property
    def known_constraints(self):
        return (KnownConstraint(1, _known),)

    def _evaluate(self, u: torch.Tensor, with_gradients: bool) -> Outcome:
        f = (u[:, 0] - 1) ** 2 + (u[:, 1] - 1) ** 2
        s = torch.stack([u[:, 1] - 0.1, _known(u)], -1)
        return Outcome(f, s, torch.zeros(u.shape[0], dtype=torch.bool))


def _opt(p: Problem, **kw) -> BayesianOptimizer:
    return BayesianOptimizer.from_problem(p, seed=0, n_init=5, **{**FAST, **kw})


@pytest.fixture(scope="module")
def wedge_run():
    """A run of 8 evaluations (5 init, 3 BO); the state after 6, and the asks and outcomes after it."""
    p = Wedge()
    opt = _opt(p)
    phases, asks, outs, state = [], [], [], None
    while opt.n_told < 8:
        if opt.n_told == 6:
            buf = io.BytesIO()
            torch.save(opt.state_dict(), buf)
            state = buf.getvalue()
        u = opt.ask(1)
        phases.append(opt.last_ask_info["phase"])
        out = p.evaluate(u)
        asks.append(u)
        outs.append(out)
        opt.tell(u, out)
    return p, opt, phases, asks, outs, state


def test_bo_with_elimination_proposes_only_points_on_the_feasible_side(wedge_run):
    p, opt, phases, asks, _outs, _state = wedge_run
    cfg = opt.config()
    assert cfg["known_eliminated"] == {"constraint": 1, "coordinate": 0}
    assert phases[:5] == ["init"] * 5
    bo = [u for u, ph in zip(asks, phases) if ph != "init"]
    assert len(bo) == 3 and all(ph in ("tr", "bo") for ph in phases[5:]), phases
    for u in asks:
        assert u.shape == (1, 2) and bool(((u >= 0) & (u <= 1)).all())
    bo_slack = torch.cat([_known(u) for u in bo])
    assert bool((bo_slack >= 0).all()), bo_slack
    # the optimum is on the constraint: the face v_0 = 1 of the search cube, which BO reaches
    assert float(bo_slack.min()) < 1e-9, bo_slack
    # the initial design is mapped into the search cube's image too
    assert bool((_known(opt.initial_design()) >= 0).all())
    assert bool((_known(opt.data.u) >= 0).all())
    assert opt.data.best_feasible() is not None


def test_bo_elimination_is_on_whenever_a_known_constraint_is_monotone():
    p = Wedge()
    opt = BayesianOptimizer.from_problem(p, seed=0, n_init=5, **FAST)
    assert opt.config()["known_eliminated"] == {"constraint": 1, "coordinate": 0}
    assert bool((_known(opt.initial_design()) >= 0).all())  # the design is mapped into the feasible side


def test_bo_with_elimination_state_round_trip_gives_identical_asks(wedge_run):
    p, _opt_done, phases, asks, outs, state = wedge_run
    assert phases[6:] != ["init"] * 2
    opt2 = _opt(p)
    opt2.load_state_dict(torch.load(io.BytesIO(state), weights_only=False))
    assert opt2.n_told == 6
    for k in (6, 7):
        u = opt2.ask(1)
        assert opt2.last_ask_info["phase"] == phases[k]
        assert torch.equal(u, asks[k])
        opt2.tell(u, outs[k])
