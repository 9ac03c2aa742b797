"""Optimisers by name: ``make_optimizer("bo", problem, seed=0, **options)``.

Entries are ``"module:Class"`` strings imported lazily, so a method whose module is not
installed (or not written yet) only fails when it is asked for, with a clear message.
Every class provides ``from_problem(problem, seed=..., **options)``; the options are checked
against ``Class.options_source`` (its config dataclass) or, without one, the constructor's
keyword parameters, before the optimiser is made (``wingbo.optim.options``).
"""

from __future__ import annotations

import importlib
from typing import Any, Mapping

from wingbo._util.jsonio import jsonable
from wingbo.problems.base import Problem
from wingbo._util.seeds import as_seed
from wingbo.errors import ConfigError, MethodUnavailableError, OptionError, UnknownMethodError
from wingbo.optim.base import Optimizer
from wingbo.optim.options import check_options, option_types

__all__ = ["METHODS", "REQUIRES", "PEERS", "MULTI_OBJECTIVE", "make_optimizer", "make_resumed_optimizer", "optimizer_class",
           "missing_dependency", "UnknownMethodError", "MethodUnavailableError", "OptionError"]

METHODS: dict[str, str] = {
    "bo": "wingbo.optim.bo.presets:BayesianOptimizer",  # the presets of wingbo.optim.bo.presets
    "bo-grad": "wingbo.optim.bo.presets:GradientBayesianOptimizer",
    "cand": "wingbo.optim.cand:CANDOptimizer",
    "sobol": "wingbo.optim.baselines:SobolSearch",
    "random": "wingbo.optim.baselines:RandomSearch",
    "reference": "wingbo.optim.reference:ReferenceOptimizer",
    "mobo": "wingbo.optim.mobo.optimizer:MultiObjectiveBO",
    "mobo-grad": "wingbo.optim.mobo.optimizer:GradientMultiObjectiveBO",
    # peers (the optional extra ``peers``): thin adapters over other libraries' ask/tell APIs
    "optuna-tpe": "wingbo.optim.peers.optuna_samplers:OptunaTPE",
    "optuna-gp": "wingbo.optim.peers.optuna_samplers:OptunaGP",
    "optuna-nsga2": "wingbo.optim.peers.optuna_samplers:OptunaNSGAII",
    "pymoo-nsga2": "wingbo.optim.peers.pymoo_nsga2:PymooNSGA2",
    "ax": "wingbo.optim.peers.ax_client:AxOptimizer",
    "cma": "wingbo.optim.peers.cma_es:CMAOptimizer",
    "cobyqa": "wingbo.optim.peers.scipy_methods:COBYQAOptimizer",
    "cobyla": "wingbo.optim.peers.scipy_methods:COBYLAOptimizer",
    "de": "wingbo.optim.peers.scipy_methods:DEOptimizer",
    "egobox": "wingbo.optim.peers.egobox_ego:EgoboxOptimizer",
}

#: the third-party module each peer needs (``missing_dependency`` checks it without importing it)
REQUIRES: dict[str, str] = {"optuna-tpe": "optuna", "optuna-gp": "optuna", "ax": "ax", "cma": "cma",
                            "egobox": "egobox", "optuna-nsga2": "optuna", "pymoo-nsga2": "pymoo"}


#: the methods that optimise several objectives (their classes set ``multi_objective = True``)
MULTI_OBJECTIVE: tuple[str, ...] = ("mobo", "mobo-grad", "sobol", "random", "optuna-tpe", "optuna-gp", "optuna-nsga2",
                                  "pymoo-nsga2")

#: the peer methods (adapters over other libraries), in registry order
PEERS: tuple[str, ...] = ("optuna-tpe", "optuna-gp", "ax", "cma", "cobyqa", "cobyla", "de", "egobox", "optuna-nsga2",
                          "pymoo-nsga2")


def missing_dependency(method: str) -> str | None:
    """Why ``method`` cannot run here (its package is not installed), or None; imports nothing."""
    import importlib.util

    module = REQUIRES.get(method)
    if module is None or importlib.util.find_spec(module) is not None:
        return None
    from wingbo.optim.peers.base import INSTALL_HINT

    return f"method {method!r} needs the {'ax-platform' if module == 'ax' else module} package; {INSTALL_HINT}"


def optimizer_class(method: str) -> type[Optimizer]:
    """The class registered under ``method`` (imported now)."""
    if method not in METHODS:
        raise UnknownMethodError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    module_name, _, cls_name = METHODS[method].partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and module_name.startswith(exc.name) and exc.name.startswith("wingbo"):
            raise MethodUnavailableError(
                f"method {method!r} is not available: module {module_name} does not exist in this installation"
            ) from None
        raise
    try:
        return getattr(module, cls_name)
    except AttributeError:
        raise MethodUnavailableError(f"method {method!r} is not available: {module_name} has no {cls_name}") from None


def make_optimizer(method: str, problem: Problem, seed: int = 0, **options: Any) -> Optimizer:
    """``Class.from_problem(problem, seed=seed, **options)`` for the class registered as ``method``.

    Raises UnknownMethodError, MethodUnavailableError, or OptionError (options the method
    does not accept, or invalid option values reported by the method).
    """
    cls = optimizer_class(method)
    if problem is None or not hasattr(problem, "dim") or not hasattr(problem, "evaluate"):
        raise ConfigError(f"make_optimizer({method!r}, ...): problem must be a wingbo Problem (e.g. "
                          f"wingbo.HoverProblem()), got {type(problem).__name__}")
    if getattr(problem, "n_objectives", 1) > 1 and not getattr(cls, "multi_objective", False):
        raise ConfigError(f"method {method!r} optimises one objective; problem {problem.name!r} has "
                          f"{problem.n_objectives} ({', '.join(problem.objective_names)}): choose one of "
                          f"{', '.join(MULTI_OBJECTIVE) or '(none installed)'}")
    seed = as_seed(seed)
    why = missing_dependency(method)
    if why is not None:
        raise MethodUnavailableError(why)
    options = check_options(getattr(cls, "options_source", None) or cls, options, method)
    try:
        return cls.from_problem(problem, seed=seed, **options)
    except TypeError as exc:
        text = str(exc)
        if "unexpected" in text and ("keyword" in text or "option" in text):
            raise OptionError(f"method {method!r}: {text}") from None
        raise


def make_resumed_optimizer(method: str, problem: Problem, seed: int, options: Mapping[str, Any],
                           stored: Mapping[str, Any] | None) -> tuple[Optimizer, dict[str, Any]]:
    """``make_optimizer``, for resuming a run whose stored optimiser settings (``run.json``'s
    ``optimizer``: ``Optimizer.config()``) are ``stored`` (None: a new run). A class with a
    ``migrate_settings(stored)`` first brings them to its format (or refuses them, naming their
    format version).

    Every option not in ``options`` whose stored value differs from the value this version
    would use (its default changed since the run started) is pinned to the stored value; every
    option not in ``options`` that ``stored`` lacks (it did not exist when the run started) and
    that the class's ``options_before_added`` holds is pinned to that value (the one that
    reproduces the behaviour from before the option existed), where this version's differs.
    So the run resumes with the settings it was started with (and the runner's resume check
    passes) instead of being refused; a missing option with no "before" value stays a
    difference, and the runner refuses the run. Returns the optimiser and the pinned
    ``{option: value}``.
    """
    opt = make_optimizer(method, problem, seed=seed, **options)
    if not stored:
        return opt, {}
    cls = optimizer_class(method)
    if callable(getattr(cls, "migrate_settings", None)):
        stored = cls.migrate_settings(stored)
    names = option_types(getattr(cls, "options_source", None) or cls)
    before = getattr(cls, "options_before_added", None) or {}
    now = jsonable(opt.config())
    pinned = {k: stored[k] for k in names
              if k not in options and k in stored and k in now and jsonable(stored[k]) != now[k]}
    pinned.update({k: before[k] for k in names
                   if k not in options and k not in stored and k in before and k in now
                   and jsonable(before[k]) != now[k]})
    if pinned:
        opt = make_optimizer(method, problem, seed=seed, **options, **pinned)
    return opt, pinned
