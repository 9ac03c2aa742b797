"""The multi-objective protocol: Outcome.objectives, FunctionProblem and HoverProblem with several
objectives, their records, the registry's refusal of one-objective methods, Pareto tools."""

import pytest
import torch

from wingbo.errors import ConfigError
from wingbo.optim.pareto import hypervolume, log_hypervolume_regret, pareto_front, pareto_mask
from wingbo.problems.base import FunctionProblem, Outcome
from wingbo.problems.hover import HoverProblem
from wingbo.problems.hover_spec import HoverSpec


def _two_objectives(x):
    """f1 = x0, f2 = (1 - x0)^2 + x1^2; one constraint x0 + x1 <= 1.5."""
    return torch.stack([x[:, 0], (1 - x[:, 0]) ** 2 + x[:, 1] ** 2], -1), (1.5 - x.sum(-1)).unsqueeze(-1)


def mo_function_problem():
    return FunctionProblem(_two_objectives, [0, 0], [1, 1], constraint_names=["sum"],
                           objective_names=["f1", "f2"], hypervolume_reference=[1.1, 1.1], name="toy-mo")


def test_outcome_checks_objectives_shape_and_first_column():
    obj = torch.tensor([1.0, 2.0], dtype=torch.float64)
    slacks, failed = torch.zeros(2, 0, dtype=torch.float64), torch.zeros(2, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"objectives must have shape \(2, k\) with k >= 2"):
        Outcome(obj, slacks, failed, objectives=obj.unsqueeze(-1))
    with pytest.raises(ValueError, match="objective must equal the first column of objectives"):
        Outcome(obj, slacks, failed, objectives=torch.tensor([[1.0, 0.0], [3.0, 0.0]], dtype=torch.float64))
    o = Outcome(obj, slacks, failed, objectives=torch.tensor([[1.0, 5.0], [2.0, 6.0]], dtype=torch.float64))
    assert o.n_objectives == 2 and o.objective_values[:, 1].tolist() == [5.0, 6.0]
    assert Outcome.concat([o, o.select([1])]).objectives[:, 1].tolist() == [5.0, 6.0, 6.0]
    single = Outcome(obj, slacks, failed)
    assert single.n_objectives == 1 and single.objective_values.shape == (2, 1)


def test_function_problem_returns_every_objective_and_its_gradients():
    p = mo_function_problem()
    assert p.n_objectives == 2 and p.hypervolume_reference == (1.1, 1.1)
    u = torch.tensor([[0.25, 0.5], [1.0, 1.0]], dtype=torch.float64)
    o = p.evaluate(u, with_gradients=True)
    assert o.objectives.tolist() == [[0.25, 0.5625 + 0.25], [1.0, 1.0]]
    assert o.objective.tolist() == [0.25, 1.0]
    # d f2 / d u = (-2 (1 - x0), 2 x1) at (0.25, 0.5): the box is the unit square
    assert o.objectives_grad[0].tolist() == [[1.0, 0.0], [-1.5, 1.0]]
    assert o.feasible.tolist() == [True, False]


def test_function_problem_names_wrong_objective_shapes():
    p = FunctionProblem(lambda x: (x[:, 0], x[:, :1]), [0, 0], [1, 1], constraint_names=["c"],
                        objective_names=["a", "b"], name="bad")
    with pytest.raises(Exception, match=r"objectives of shape \(1, 2\)"):
        p.evaluate(torch.full((1, 2), 0.5))
    with pytest.raises(ValueError, match="objective_names must be distinct"):
        FunctionProblem(_two_objectives, [0, 0], [1, 1], objective_names=["a", "a"])
    with pytest.raises(ValueError, match="hypervolume_reference needs 2 values, got 1"):
        FunctionProblem(_two_objectives, [0, 0], [1, 1], objective_names=["a", "b"], hypervolume_reference=[1])


def test_hover_spec_objectives_are_validated():
    assert HoverSpec().objectives == ("power",)
    assert HoverSpec(objectives="power, tip_radius_mm").objectives == ("power", "tip_radius")
    with pytest.raises(ConfigError, match="objectives: unknown 'span'; choose from power, tip_radius, wing_mass, "
                                          "frequency"):
        HoverSpec(objectives=("power", "span"))
    with pytest.raises(ConfigError, match="objectives: each at most once, got power, power"):
        HoverSpec(objectives=("power", "power"))
    with pytest.raises(ConfigError, match="one objective must be power"):
        HoverSpec(objectives=("tip_radius",))
    spec = HoverSpec(objectives=("power", "frequency"))
    assert HoverSpec.from_dict(spec.to_dict()) == spec and spec.identity()["objectives"] == ["power", "frequency"]
    assert "objectives" not in HoverSpec().identity()


def test_hover_objectives_match_the_design_and_the_single_objective_problem():
    mo = HoverProblem(HoverSpec(objectives=("power", "tip_radius", "wing_mass", "frequency")))
    so = HoverProblem()
    assert mo.objective_names == ("p_star_w_per_g", "tip_radius_mm", "wing_mass_g", "f_hz")
    assert [k.index for k in mo.known_objectives] == [1, 2, 3] and so.known_objectives == ()
    u = torch.rand(5, 8, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    o, ref = mo.evaluate(u, with_gradients=True), so.evaluate(u, with_gradients=True)
    assert torch.equal(o.objective, ref.objective) and torch.equal(o.objective_grad, ref.objective_grad)
    x = mo.designs_from_unit(u)
    assert torch.allclose(o.objectives[:, 1], x[:, 0] + x[:, 1])  # R = r0 + L [mm]
    assert torch.allclose(o.objectives[:, 2], torch.as_tensor(o.extras["wing_mass_g"], dtype=torch.float64))
    assert torch.allclose(o.objectives[:, 3], x[:, 3])
    for k in mo.known_objectives:  # the closed forms the optimisers use are the recorded values
        assert torch.allclose(k.fn(u), o.objectives[:, k.index])
    # d R / d u: dR/du_r0 = r0's box width, dR/du_L = L's box width, nothing else
    widths = mo.raw_bounds[1] - mo.raw_bounds[0]
    assert torch.allclose(o.objectives_grad[0, 1], torch.cat([widths[:2], torch.zeros(6, dtype=torch.float64)]))


def test_hover_failed_rows_carry_nan_objectives(monkeypatch):
    mo = HoverProblem(objectives=("power", "tip_radius"))
    flag_second = lambda self, x: ["", "r0_mm = -1 must be >= 0"] if x.reshape(-1, 8).shape[0] == 2 else [
        ""] * x.reshape(-1, 8).shape[0]  # noqa: E731
    monkeypatch.setattr(type(mo.space), "physical_problems", flag_second)
    o = mo.evaluate(torch.full((2, 8), 0.5, dtype=torch.float64), with_gradients=True)
    assert o.failed.tolist() == [False, True] and o.message(1) == "DesignError: r0_mm = -1 must be >= 0"
    assert torch.isfinite(o.objectives[0]).all() and torch.isnan(o.objectives[1]).all()
    assert o.objectives_grad.shape == (2, 2, 8) and torch.isnan(o.objectives_grad[1]).all()


def test_one_objective_methods_refuse_a_multi_objective_problem():
    from wingbo.optim.registry import MULTI_OBJECTIVE, make_optimizer

    p = HoverProblem(objectives=("power", "tip_radius"))
    with pytest.raises(ConfigError, match=r"^method 'cobyqa' optimises one objective; problem 'hover' has 2 "
                                          r"\(p_star_w_per_g, tip_radius_mm\): choose one of "):
        make_optimizer("cobyqa", p)
    from wingbo.optim.registry import optimizer_class, missing_dependency

    for method in MULTI_OBJECTIVE:
        if missing_dependency(method) is None:
            assert optimizer_class(method).multi_objective


def test_records_round_trip_every_objective(tmp_path):
    from wingbo.records.reader import outcome_from_frame
    from wingbo.records.recorder import RunRecorder
    from wingbo.records.schema import RecordSchema

    p = mo_function_problem()
    schema = RecordSchema.for_problem(p, gradients=True)
    assert schema.objective_names == ("f1", "f2")
    assert RecordSchema.from_json(schema.to_json()) == schema
    u = torch.tensor([[0.25, 0.5], [0.75, 0.125]], dtype=torch.float64)
    o = p.evaluate(u, with_gradients=True)
    rec = RunRecorder(tmp_path / "run", schema, run_id="r", method="m", seed=0)
    table = rec.record(u, o, p, eval_index=[0, 1], iteration=0, batch_position=[0, 1], batch_size=2,
                       ask_seconds=0.0, eval_seconds=0.0)
    df = rec.schema.to_pandas(table)
    assert df["objective_f2"].tolist() == o.objectives[:, 1].tolist()
    back = outcome_from_frame(df, rec.schema)
    assert torch.equal(back.objectives, o.objectives) and torch.equal(back.objectives_grad, o.objectives_grad)


def test_pareto_tools_against_hand_computed_fronts():
    Y = torch.tensor([[1.0, 3.0], [2.0, 2.0], [2.0, 2.0], [3.0, 1.0], [3.0, 3.0], [0.5, float("nan")]],
                     dtype=torch.float64)
    assert pareto_mask(Y).tolist() == [True, True, False, True, False, False]
    assert pareto_mask(Y, feasible=torch.tensor([True, False, False, True, True, True])).tolist() == [
        True, False, False, True, False, False]
    assert pareto_front(Y).tolist() == [[1.0, 3.0], [2.0, 2.0], [3.0, 1.0]]
    # staircase: (4-1)(4-3) + (4-2)(3-2) + (4-3)(2-1) = 3 + 2 + 1
    assert hypervolume(Y, (4.0, 4.0)) == 6.0
    assert hypervolume(Y, (1.0, 1.0)) == 0.0  # nothing better than the reference point
    assert hypervolume(Y[:1], (2.0, 5.0)) == 2.0  # one point: the box to the reference
    assert log_hypervolume_regret(5.0, 6.0) == 0.0 and log_hypervolume_regret(6.0, 6.0) == float("-inf")
