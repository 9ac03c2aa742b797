"""The model of mobo: one batched GP of the modelled outputs, the known ones computed exactly.

Outputs of the ``ModelList`` (``Layout`` names each column's place):

* a batched independent-output ``SingleTaskGP`` (``wingbo.optim.bo.model.fit_gp``: double
  precision, ``Normalize``/``Standardize``, a small fixed noise, warm-started fits) of every
  modelled objective (``log`` where positive, the low tail compressed as bo does) and every
  modelled slack as ``bilog(s / median|s|)``;
* a ``GenericDeterministicModel`` of the known objectives (the problem's units) and the known
  constraints' slacks, evaluated in closed form at the candidate points (no GP, no variance).

Failed rows get the worst usable value of each modelled output.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import torch
from torch import Tensor

from wingbo.optim.base import ObservedData
from wingbo.optim.bo.model import bilog, compress_low_tail, fit_gp, slack_scale
from wingbo.optim.mobo.config import MOBOConfig
from wingbo.problems.base import KnownConstraint, KnownObjective

__all__ = ["Layout", "layout_for", "training_targets", "build_model", "usable_rows"]

#: objective values <= 0 (at infeasible points only) become this fraction of the smallest positive one
LOG_FLOOR_FRACTION = 1e-3


@dataclass(frozen=True)
class Layout:
    """Where each objective and slack lives among the model's outputs.

    ``objective_cols[i]`` / ``slack_cols[j]``: the output column of objective ``i`` / slack ``j``;
    ``log_objective[i]``: whether that column holds log(objective) (modelled objectives only);
    ``n_gp``: the GP's outputs (the first columns), the known ones following.
    """

    objective_cols: tuple[int, ...]
    slack_cols: tuple[int, ...]
    log_objective: tuple[bool, ...]
    n_gp: int
    modelled_objectives: tuple[int, ...]
    modelled_slacks: tuple[int, ...]
    known_objectives: tuple[int, ...]
    known_slacks: tuple[int, ...]

    def is_known_slack(self, j: int) -> bool:
        return j in self.known_slacks


def layout_for(k: int, m: int, known_objectives: Sequence[KnownObjective], known_constraints: Sequence[KnownConstraint],
               log_objective: Sequence[bool] | None = None) -> Layout:
    """The ``Layout`` of ``k`` objectives and ``m`` slacks: GP columns [modelled objectives,
    modelled slacks], then the deterministic ones [known objectives, known slacks]."""
    ko = tuple(o.index for o in known_objectives)
    kc = tuple(c.index for c in known_constraints)
    mo = tuple(i for i in range(k) if i not in ko)
    ms = tuple(j for j in range(m) if j not in kc)
    order = [("o", i) for i in mo] + [("s", j) for j in ms] + [("o", i) for i in ko] + [("s", j) for j in kc]
    col = {key: c for c, key in enumerate(order)}
    logs = tuple(log_objective) if log_objective is not None else (False,) * len(mo)
    log_of = dict(zip(mo, logs))
    return Layout(tuple(col[("o", i)] for i in range(k)), tuple(col[("s", j)] for j in range(m)),
                  tuple(log_of.get(i, False) for i in range(k)), len(mo) + len(ms), mo, ms, ko, kc)


def usable_rows(data: ObservedData, modelled_slacks: Sequence[int] = ()) -> Tensor:
    """``n`` bool: not failed, every objective finite, the ``modelled_slacks`` finite."""
    ok = ~data.failed & torch.isfinite(data.objectives).all(-1)
    if modelled_slacks:
        ok = ok & torch.isfinite(data.slacks[:, list(modelled_slacks)]).all(-1)
    return ok


def training_targets(data: ObservedData, layout: Layout, cfg: MOBOConfig) -> tuple[Tensor, tuple[bool, ...]]:
    """``n x n_gp`` GP targets of the told points (modelled objectives, then modelled slacks) and
    whether each modelled objective is in log."""
    ok = usable_rows(data, layout.modelled_slacks)
    feasible = data.feasible & ok
    cols, logs = [], []
    for i in layout.modelled_objectives:
        y = data.objectives[:, i].clone()
        positive = ok & (y > 0)
        # log where every usable value is > 0, or where only infeasible ones are <= 0 (floored)
        use_log = cfg.log_objectives and bool(positive.any()) and bool(
            positive[ok & feasible].all() if feasible.any() else positive[ok].all())
        if use_log:
            floor = LOG_FLOOR_FRACTION * float(y[positive].min())
            y = torch.log(torch.where(ok, y, torch.ones_like(y)).clamp(min=floor))
        if cfg.objective_tail is not None:
            y = compress_low_tail(y, ok, feasible, cfg.objective_tail)
        cols.append(y)
        logs.append(use_log)
    for j in layout.modelled_slacks:
        s = data.slacks[:, j]
        cols.append(bilog(s / slack_scale(s[ok])))
    if not cols:
        return torch.empty(len(data), 0, dtype=torch.float64), tuple(logs)
    Y = torch.stack(cols, -1)
    if (~ok).any():
        n_obj = len(layout.modelled_objectives)
        worst = (torch.cat([Y[ok, :n_obj].max(0).values, Y[ok, n_obj:].min(0).values]) if ok.any()
                 else torch.zeros(Y.shape[1], dtype=Y.dtype))
        Y[~ok] = worst
    return Y, tuple(logs)


def build_model(data: ObservedData, layout: Layout, cfg: MOBOConfig, known_objectives: Sequence[KnownObjective],
                known_constraints: Sequence[KnownConstraint], warm: dict[str, Tensor] | None):
    """(the ``ModelList`` of ``layout``, the fitted GP or None where every output is known, the
    layout with ``log_objective`` as the targets have it, the GP's targets ``n x n_gp``).

    ``warm``: the last fit's hyperparameters (``wingbo.optim.bo.model.hyperparameters``)."""
    from botorch.models import ModelList
    from botorch.models.deterministic import GenericDeterministicModel

    models = []
    gp, Y = None, torch.empty(len(data), 0, dtype=torch.float64)
    if layout.n_gp:
        Y, logs = training_targets(data, layout, cfg)
        layout = replace(layout, log_objective=tuple(logs[layout.modelled_objectives.index(i)]
                                                     if i in layout.modelled_objectives else False
                                                     for i in range(len(layout.objective_cols))))
        gp = fit_gp(data.u, Y, cfg, warm)  # type: ignore[arg-type]  (MOBOConfig has fit_gp's fields)
        models.append(gp)
    fns = [o.fn for o in known_objectives] + [c.fn for c in known_constraints]
    if fns:
        models.append(GenericDeterministicModel(lambda X: torch.stack([fn(X) for fn in fns], -1),
                                                num_outputs=len(fns)))
    return ModelList(*models), gp, layout, Y
