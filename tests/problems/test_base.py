"""The generic problem protocol: ``FunctionProblem``'s outputs, shapes and failed rows."""

from __future__ import annotations

import math

import pytest
import torch

from wingbo.errors import EvaluationError
from wingbo.problems.base import FunctionProblem


def problem(fn, m=1):
    return FunctionProblem(fn, lower=[0, 0], upper=[1, 1], constraint_names=[f"c{j}" for j in range(m)], name="toy")


def test_accepted_output_shapes():
    u = torch.full((3, 2), 0.5, dtype=torch.float64)
    shapes = [(lambda x: (x.sum(-1), x[:, 0])),                     # slacks n for m = 1
              (lambda x: (x.sum(-1, keepdim=True), x[:, :1])),      # objective n x 1
              (lambda x: (x.sum(-1).tolist(), x[:, :1].tolist()))]  # plain lists
    for fn in shapes:
        out = problem(fn).evaluate(u)
        assert out.objective.shape == (3,) and out.slacks.shape == (3, 1) and not out.failed.any()
    out = FunctionProblem(lambda x: (x.sum(-1), torch.empty(3, 0)), lower=[0, 0], upper=[1, 1]).evaluate(u)
    assert out.slacks.shape == (3, 0)


def test_a_wrong_shape_names_the_expected_shapes():
    u = torch.full((1, 2), 0.5, dtype=torch.float64)
    with pytest.raises(EvaluationError) as info:
        problem(lambda x: (torch.zeros(3), torch.zeros(1, 1))).evaluate(u)
    assert str(info.value) == ("toy: for 1 point(s) the function must return an objective of shape (1,) and slacks "
                               "of shape (1, 1); it returned shapes (3,) and (1, 1)")
    with pytest.raises(EvaluationError, match=r"slacks of shape \(1, 2\); it returned shapes \(1,\) and \(1, 3\)"):
        problem(lambda x: (torch.zeros(1), torch.zeros(1, 3)), m=2).evaluate(u)
    with pytest.raises(EvaluationError, match="must return \\(objective, slacks\\) as numbers"):
        problem(lambda x: ("a", "b")).evaluate(u)


def test_a_non_finite_output_fails_the_row_with_nan_outcomes():
    def fn(x):
        slack = torch.where(x[:, 0] > 0.5, torch.full_like(x[:, 0], math.inf), x[:, 1])
        obj = torch.where(x[:, 1] > 0.5, torch.full_like(x[:, 0], math.nan), x[:, 0])
        return obj, slack

    u = torch.tensor([[0.2, 0.2], [0.8, 0.2], [0.2, 0.8], [0.8, 0.8]], dtype=torch.float64)
    out = problem(fn).evaluate(u)
    assert out.failed.tolist() == [False, True, True, True]
    assert out.messages == ("", "non-finite output (slack 'c0' = inf)", "non-finite output (objective = nan)",
                            "non-finite output (objective = nan, slack 'c0' = inf)")
    assert torch.isnan(out.objective[1:]).all() and torch.isnan(out.slacks[1:]).all()
    assert out.objective[0] == pytest.approx(0.2) and not out.feasible[1:].any()
