"""``ax``: Ax's default generation strategy through its ``ax.api.Client`` (Ax 1.x API).

One ``Client(random_seed=seed)`` per optimiser, configured once: the parameters ``u0 ..
u{d-1}`` (``RangeParameterConfig``, float, [0, 1]: the unit cube), the objective
``"-objective"`` (Ax maximises the expression; ``-objective`` minimises ours) and one outcome
constraint ``"slack_<j> >= 0"`` per constraint (Ax's constraints are written as inequalities,
so our slacks go in as they are: no sign change). The generation strategy is Ax's default
for the experiment (``configure_generation_strategy(method=...)``: the centre of the box, a
Sobol initialisation, then ``MBM`` = BoTorch's modular BO with Ax's default model and
acquisition for outcome constraints). ``ask(n)`` is ``client.get_next_trials(max_trials=n)``
(topped up with further calls when Ax gives fewer); ``tell`` is ``complete_trial(index,
raw_data={"objective", "slack_<j>"})`` or ``mark_trial_failed(index)``. Ax seeds every
generation call with ``random_seed`` (``with_rng_seed``), so the same seed and outcomes give
the same trials.

Resume: Ax has a state API (``Client.save_to_json_file`` / ``load_from_json_file``), but a
client restored from it proposes other points than the original would (the model's warm
start is not part of the snapshot; measured here), so the adapter replays the history into a
fresh client (``LibraryPeer``): exact, and it costs Ax's proposal time again (about 1-5 s
per model-based ask on 2 cores; no evaluations).

Options (``AxConfig``): ``method`` (``"fast"``, Ax's default, or ``"quality"``),
``initialization_budget`` (Sobol/centre trials before the model; None: Ax's choice),
``initialize_with_center`` (default True, Ax's).
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any, Literal

import torch
from torch import Tensor

from wingbo.optim.peers.base import LibraryPeer, require
from wingbo.optim.slsqp import point_key
from wingbo.problems.base import Outcome, Problem

__all__ = ["AxConfig", "AxOptimizer"]


@dataclass(frozen=True)
class AxConfig:
    """Settings of the ``ax`` peer (see the module docstring)."""

    method: Literal["fast", "quality"] = "fast"
    initialization_budget: int | None = None
    initialize_with_center: bool = True

    def __post_init__(self) -> None:
        if self.method not in ("fast", "quality"):
            raise ValueError(f"method must be 'fast' or 'quality', got {self.method!r}")
        if self.initialization_budget is not None and self.initialization_budget < 1:
            raise ValueError(f"initialization_budget must be >= 1, got {self.initialization_budget}")


def _quiet_ax() -> None:
    """Ax logs every trial at INFO level: keep its loggers at WARNING."""
    for name in list(logging.root.manager.loggerDict):
        if name == "ax" or name.startswith("ax."):
            logging.getLogger(name).setLevel(logging.WARNING)


class AxOptimizer(LibraryPeer):
    """Ax's default generation strategy with outcome constraints; see the module docstring."""

    name = "ax"
    options_source = AxConfig

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0, known_constraints=(),
                 config: AxConfig | None = None, **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        self.cfg = config if config is not None else AxConfig(**options)
        require("ax.api.client", self.name, "ax-platform")
        self._pending: dict[bytes, int] = {}

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "AxOptimizer":
        return cls(problem.dim, problem.n_constraints, seed=seed, **options)

    def config(self) -> dict[str, Any]:
        import ax

        return {**super().config(), **asdict(self.cfg), "ax": ax.__version__}

    def _new_library(self) -> Any:
        from ax.api.client import Client
        from ax.api.configs import RangeParameterConfig

        _quiet_ax()
        self._pending = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            client = Client(random_seed=self.seed)
            client.configure_experiment(parameters=[
                RangeParameterConfig(name=f"u{j}", parameter_type="float", bounds=(0.0, 1.0)) for j in range(self.dim)])
            client.configure_optimization(objective="-objective",
                                          outcome_constraints=[f"slack_{j} >= 0" for j in range(self.n_constraints)])
            client.configure_generation_strategy(method=self.cfg.method,
                                                 initialization_budget=self.cfg.initialization_budget,
                                                 initialization_random_seed=self.seed,
                                                 initialize_with_center=self.cfg.initialize_with_center)
        _quiet_ax()
        return client

    def _lib_ask(self, n: int) -> Tensor:
        rows: list[list[float]] = []
        nodes: list[str] = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _ in range(n):  # Ax may give fewer than asked (e.g. while trials await data)
                trials = self.lib.get_next_trials(max_trials=n - len(rows))
                if not trials:
                    break
                for index, params in trials.items():
                    x = [float(params[f"u{j}"]) for j in range(self.dim)]
                    self._pending[point_key(torch.as_tensor(x, dtype=torch.float64).numpy())] = index
                    rows.append(x)
                    nodes.append(self._node(index))
                if len(rows) >= n:
                    break
        if len(rows) < n:
            raise RuntimeError(f"ax: the generation strategy gave {len(rows)} of {n} points")
        self.last_ask_info = {"phase": nodes[0] if len(set(nodes)) == 1 else "+".join(dict.fromkeys(nodes)),
                              "trial": min(self._pending.values()) if self._pending else 0}
        return torch.as_tensor(rows, dtype=torch.float64)

    def _node(self, index: int) -> str:
        """The generation node that made trial ``index`` (``CenterOfSearchSpace``, ``Sobol``, ``MBM``)."""
        try:
            gr = self.lib._experiment.trials[index].generator_runs[0]
            return str(getattr(gr, "_generation_node_name", None) or gr._model_key or "ax")
        except (AttributeError, IndexError, KeyError):
            return "ax"

    def _lib_tell(self, u: Tensor, outcome: Outcome) -> None:
        for i in range(outcome.n):
            index = self._pending.pop(point_key(u[i].numpy()), None)
            if index is None:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    index = self.lib.attach_trial({f"u{j}": float(u[i, j]) for j in range(self.dim)})
            self._complete(index, outcome, i)

    def _complete(self, index: int, outcome: Outcome, i: int) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if bool(outcome.failed[i]) or not math.isfinite(float(outcome.objective[i])):
                self.lib.mark_trial_failed(index)
                return
            data = {"objective": float(outcome.objective[i])}
            data.update({f"slack_{j}": float(outcome.slacks[i, j]) for j in range(self.n_constraints)})
            self.lib.complete_trial(index, raw_data=data)
