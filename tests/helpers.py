"""Small helpers shared by test modules (fixtures live in conftest.py)."""

from __future__ import annotations

from typing import Iterable

import pytest
import torch

from wingbo.evaluators import LocalEvaluator
from wingbo.optim.registry import missing_dependency


def method_params(methods: Iterable[str], slow: Iterable[str] = ()) -> list:
    """``pytest.param`` per method: marked slow where it is in ``slow``, skipped with the reason
    where its package is not installed."""
    out = []
    for m in methods:
        marks = [pytest.mark.slow] if m in slow else []
        why = missing_dependency(m)
        if why:
            marks.append(pytest.mark.skip(reason=why))
        out.append(pytest.param(m, id=m, marks=marks))
    return out


class InterruptAfter(LocalEvaluator):
    """Raises KeyboardInterrupt (as Ctrl-C would) on evaluation call number ``k`` (one point per call)."""

    def __init__(self, k: int) -> None:
        super().__init__(chunk_size=1)
        self.k, self.calls = k, 0

    def completions(self, problem, u, with_gradients=False):
        for comp in super().completions(problem, u, with_gradients):
            self.calls += 1
            if self.calls == self.k:
                raise KeyboardInterrupt
            yield comp


def assert_replays_after_load(a, b, problem, pending) -> None:
    """``b`` has just loaded ``a``'s state, taken with ``pending`` asked and not told: tell both that
    point, then their next asks (2 points, then 1) must be equal, each told to both."""
    out = problem.evaluate(pending)
    a.tell(pending, out)
    b.tell(pending, out)
    for n in (2, 1):
        ua, ub = a.ask(n), b.ask(n)
        assert torch.equal(ua, ub)
        o = problem.evaluate(ua)
        a.tell(ua, o)
        b.tell(ub, o)
