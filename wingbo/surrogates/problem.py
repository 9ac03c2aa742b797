"""``SurrogateProblem``: the hover problem with a trained surrogate in place of the UBET model.

Any optimiser runs on it through the same runner and records (``wingbo.runner.run``): the
objective is the predicted P*, the slacks are the predicted lift slack and the exact Reynolds
slack (the same known closed-form constraint as ``HoverProblem``), the penalised objective is
the paper's P51 on the predictions, and gradients (``with_gradients=True``) come from
autograd through the model. The records name the model: the run metadata's ``problem``
(``run.json``) holds its name (``hover-surrogate-<model>``), the model, its data fingerprint
and settings (``describe()``); the rows carry the predicted lift, power and P* (and the
model's uncertainty where it has one).

It lives in the surrogate layer because ``wingbo.problems`` may not import surrogates.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from wingbo.errors import ConfigError
from wingbo.problems.base import KnownConstraint, Outcome, Problem
from wingbo.surrogates.hover import HoverSurrogate

__all__ = ["SurrogateProblem"]


class SurrogateProblem(Problem):
    """The hover problem on a ``HoverSurrogate`` (unit cube of the surrogate's box).

    Args:
        surrogate: a fitted ``HoverSurrogate``.
        with_extras: record the predicted lift, power and P* (and their uncertainty) per row.
    """

    constraint_names = ("lift", "reynolds")

    def __init__(self, surrogate: HoverSurrogate, with_extras: bool = True) -> None:
        if not surrogate.model.fitted:
            raise ConfigError("SurrogateProblem needs a fitted surrogate")
        self.surrogate = surrogate
        self.with_extras = with_extras
        self.space = surrogate.space
        self.dim = self.space.dim
        self.variable_names = self.space.columns
        self.name = f"hover-surrogate-{surrogate.model.name}"
        desc = {"lift_g": "predicted mean vertical force of one wing [gram-force]",
                "power_w": "predicted mean mechanical power of one wing [W]",
                "p_star_w_per_g": "predicted objective P* [W/g]"}
        if surrogate.model.has_std:
            desc.update({"lift_std_g": "surrogate's standard deviation of lift_g [gram-force]",
                         "power_std_w": "surrogate's standard deviation of power_w [W]"})
        self.column_descriptions = desc if with_extras else {}

    @property
    def raw_bounds(self) -> Tensor:
        return self.space.bounds()

    @property
    def known_constraints(self) -> tuple[KnownConstraint, ...]:
        return (KnownConstraint(index=1, fn=self.surrogate.problem.reynolds_slack_unit),)

    def design_columns(self, u: Tensor) -> dict[str, np.ndarray]:
        return self.space.columns_to_dict(self.space.from_unit(u.detach().double().cpu()))

    def _evaluate(self, u: Tensor, with_gradients: bool) -> Outcome:
        x = u.detach().clone().requires_grad_(with_gradients)
        with torch.set_grad_enabled(with_gradients):
            h = self.surrogate.predict(x)
        obj_grad = slack_grad = None
        if with_gradients:
            outs = [h.p_star, h.slack_lift, h.slack_re]
            grads = [torch.autograd.grad(o.sum(), x, retain_graph=i < 2, allow_unused=True)[0]
                     for i, o in enumerate(outs)]
            grads = [torch.zeros_like(x) if g is None else g.detach().double() for g in grads]
            obj_grad, slack_grad = grads[0], torch.stack(grads[1:], dim=1)
        cpu = lambda t: t.detach().double().cpu()  # noqa: E731
        objective = cpu(h.p_star)
        slacks = torch.stack([cpu(h.slack_lift), cpu(h.slack_re)], -1)
        bad = ~torch.isfinite(objective) | ~torch.isfinite(slacks).all(-1)
        msgs = tuple("non-finite prediction" if b else "" for b in bad.tolist())
        extras: dict[str, Any] = {}
        if self.with_extras:
            extras = {"lift_g": cpu(h.lift_g), "power_w": cpu(h.power_w), "p_star_w_per_g": objective}
            if h.lift_std_g is not None:
                extras.update(lift_std_g=cpu(h.lift_std_g), power_std_w=cpu(h.power_std_w))
        return Outcome(objective, slacks, bad, msgs, penalized=cpu(h.penalized), extras=extras,
                       objective_grad=obj_grad, slack_grad=slack_grad)

    def describe(self) -> dict[str, Any]:
        p = self.surrogate.problem
        return {"name": self.name, "dim": self.dim, "constraints": list(self.constraint_names),
                "space": self.space.label, "bounds": {q.column: [q.lower, q.upper] for q in self.space.parameters},
                "mass_g": p.mass_g, "re_max": p.re_max, "surrogate": self.surrogate.describe()}
