"""Functions kept out of ``torch.compile`` graphs, without importing the compiler until it is used.

The data-dependent Newton refinement and the positive-part gathers have shapes that change
with every batch's content; compiled, they would recompile for every batch (measured: a 10^6
dataset 3.5x slower). ``torch.compiler.disable`` keeps them eager, but applying it as a
decorator imports ``torch._dynamo`` (about 1.3 s), which every ``wingbo`` command would pay at
start-up. So ``compile_excluded`` only registers the function, and ``prepare_for_compile()``
(called once by ``UBETEvaluator(compile=True)``) swaps in the disabled version. Until then the
wrapper calls the plain function (one extra Python call).
"""

from __future__ import annotations

import functools
from typing import Any, Callable

__all__ = ["compile_excluded", "prepare_for_compile"]

_SLOTS: list[dict[str, Any]] = []


def compile_excluded(fn: Callable) -> Callable:
    """Decorator: ``fn`` runs eagerly inside ``torch.compile`` graphs (a graph break)."""
    slot: dict[str, Any] = {"fn": fn, "disabled": False}
    _SLOTS.append(slot)

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        return slot["fn"](*args, **kwargs)

    return wrapper


def prepare_for_compile() -> None:
    """Wrap every registered function in ``torch.compiler.disable`` (idempotent)."""
    import torch

    for slot in _SLOTS:
        if not slot["disabled"]:
            slot["fn"] = torch.compiler.disable(slot["fn"])
            slot["disabled"] = True
