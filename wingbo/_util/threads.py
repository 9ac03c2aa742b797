"""Thread-count control for a block of work: ``torch_threads(n)``.

Used wherever the package pins torch's intra-op threads for a while: the CAND surrogates
(thousands of tiny batched solves, where extra threads cost more than they give), the local
dataset backend (one thread by default: robust on shared cores) and every comparison run
(one thread, so that a run's samples do not depend on the machine).
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import torch

__all__ = ["torch_threads"]


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads (``None``: leave the setting alone).

    Also a workaround: with torch 2.13's CPU build (MKL), batched LU (``torch.linalg.solve``,
    ``lu_factor``) of batch >= 2 and size >= 160 deadlocks with 2 threads ("Intel oneMKL
    ERROR: Parameter 6 was incorrect on entry to DLASWP"), which CAND's RBF refits hit at
    m ~ 200; single-threaded it is fine.
    """
    old = torch.get_num_threads()
    if n is None or n == old:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)
