"""Small helpers shared by test modules (fixtures live in conftest.py)."""

from __future__ import annotations

from wingbo.evaluators import LocalEvaluator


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
