"""The hover problem for BoTorch and Optuna users: ``HoverTestFunction`` (a BoTorch
``ConstrainedSyntheticTestFunction``) gives ``HoverProblem``'s values, and ``OptunaObjective``
puts the constraints through Optuna's own mechanism. The README's examples run here too."""

from __future__ import annotations

import importlib.util

import pytest
import torch

from wingbo.problems.botorch_test_function import HoverTestFunction
from wingbo.problems.hover import HoverProblem
from wingbo.problems.hover_spec import HoverSpec
from wingbo.problems.registry import reference_optimum

needs_optuna = pytest.mark.skipif(importlib.util.find_spec("optuna") is None,
                                  reason="optuna is not installed (pip install -e '.[peers]')")


def _designs(f, n=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    return f.bounds[0] + (f.bounds[1] - f.bounds[0]) * torch.rand(n, 8, dtype=torch.float64, generator=g)


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_test_function_equals_hover_problem():
    f = HoverTestFunction()
    p = HoverProblem()
    X = _designs(f)
    res = p.evaluate_designs(X)
    torch.testing.assert_close(f.evaluate_true(X), res.p_star, rtol=0, atol=0)
    torch.testing.assert_close(f.evaluate_slack_true(X), torch.stack([res.slack_lift, res.slack_re], -1),
                               rtol=0, atol=0)
    # the same through the Problem protocol (unit cube), and the feasibility test agrees
    out = p.evaluate(p.space.to_unit(X))
    torch.testing.assert_close(f.evaluate_true(X), out.objective, rtol=1e-12, atol=0)
    assert torch.equal(f.is_feasible(X, noise=False), out.feasible)
    torch.testing.assert_close(f.bounds, p.space.bounds())
    assert f.optimal_value == reference_optimum("hover").value
    assert f(X, noise=False).shape == (16,)


def test_test_function_optimum_gradients_and_other_specs():
    f = HoverTestFunction()
    x_opt = torch.tensor(f._optimizers, dtype=torch.float64)
    assert float(f.evaluate_true(x_opt)[0]) == pytest.approx(f.optimal_value, rel=1e-6)  # see test_suites
    assert bool(f.is_feasible(x_opt, noise=False)[0])
    X = _designs(f, 3).requires_grad_(True)
    f.evaluate_true(X).sum().backward()
    assert X.grad is not None and torch.isfinite(X.grad).all() and X.grad.abs().sum() > 0
    g = HoverTestFunction(HoverSpec(mass_g=10.0, space="scaling-law"))
    assert g.optimal_value == reference_optimum("hover-10g").value
    with pytest.raises(NotImplementedError):  # no stored optimum for it: BoTorch's own answer
        HoverTestFunction(HoverSpec(mass_g=20.0)).optimal_value
    assert HoverTestFunction(optimal_value=0.5).optimal_value == 0.5
    assert HoverTestFunction(negate=True).optimal_value == -f.optimal_value


def test_readme_botorch_example():
    """The README's BoTorch example (a few random designs; the loop a benchmark would run)."""
    from wingbo.problems.botorch_test_function import HoverTestFunction

    f = HoverTestFunction()                                   # Table 1 box, 30 g
    X = f.bounds[0] + (f.bounds[1] - f.bounds[0]) * torch.rand(8, 8, dtype=torch.float64)
    y, slack = f(X), f.evaluate_slack_true(X)                # P* [W/g]; slacks >= 0 feasible
    feasible = f.is_feasible(X)
    regret = (y[feasible].min() - f.optimal_value) if feasible.any() else None
    assert y.shape == (8,) and slack.shape == (8, 2) and (regret is None or regret >= 0)


@needs_optuna
def test_optuna_objective_constraints_through_optuna():
    import optuna

    from wingbo.problems.optuna_objective import OptunaObjective, constraint_values

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    assert constraint_values(torch.tensor([0.5, -0.25])) == [-0.5, 0.25]
    p = HoverProblem(n_span=4, n_time=8)
    objective = OptunaObjective(p)
    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=1, n_startup_trials=5))
    study.optimize(objective, n_trials=12)
    t = study.trials[3]
    assert list(t.params) == list(p.variable_names)
    out = p.evaluate(objective.unit(t.params))
    assert t.value == float(out.objective[0])
    assert list(t.constraints.values()) == [-float(s) for s in out.slacks[0]]  # Optuna: <= 0 feasible
    assert OptunaObjective.constraints(t) == list(t.constraints.values())
    assert t.user_attrs["slacks"] == dict(zip(p.constraint_names, out.slacks[0].tolist())) and "lift_g" in t.user_attrs
    best = objective.best_feasible(study)
    feasible = [x for x in study.trials if all(v <= 0 for v in x.constraints.values())]
    assert (best is None) == (not feasible)
    if best is not None:
        assert best.value == min(x.value for x in feasible)


@needs_optuna
def test_readme_optuna_example():
    """The README's Optuna example, on a coarse model and few trials."""
    import optuna

    from wingbo.problems.optuna_objective import OptunaObjective

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    objective = OptunaObjective(HoverProblem(n_span=4, n_time=8))   # README: OptunaObjective() (the hover problem)
    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0))
    study.optimize(objective, n_trials=15)
    best = objective.best_feasible(study)                            # lowest P* whose constraints hold, or None
    assert best is None or set(best.params) == set(objective.names)


@needs_optuna
def test_optuna_objective_failed_evaluation_is_a_failed_trial():
    import optuna

    from wingbo.problems.base import FunctionProblem
    from wingbo.problems.optuna_objective import OptunaObjective

    optuna.logging.set_verbosity(optuna.logging.ERROR)

    def fn(x):
        return torch.where(x[:, 0] > 0.5, torch.nan, x[:, 0]), (0.2 - x[:, 1]).unsqueeze(-1)

    objective = OptunaObjective(FunctionProblem(fn, [0, 0], [1, 1], ["c"], ["a", "b"]))
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    study.optimize(objective, n_trials=10)
    states = {t.state for t in study.trials}
    assert optuna.trial.TrialState.FAIL in states and optuna.trial.TrialState.COMPLETE in states
