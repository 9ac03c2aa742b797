"""Small helpers shared by test modules (fixtures live in conftest.py)."""

from __future__ import annotations

from typing import Iterable

import pytest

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
