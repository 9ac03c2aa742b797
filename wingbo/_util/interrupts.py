"""Defer Ctrl-C (SIGINT) over a block that must not be cut in half (a file write)."""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Any, Iterator

__all__ = ["deferred_interrupt"]


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[None]:
    """Defer SIGINT (Ctrl-C) until the block has finished (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[Any] = []
    try:
        previous = signal.signal(signal.SIGINT, lambda s, f: got.append((s, f)))
    except (ValueError, OSError):  # pragma: no cover - not in the main interpreter thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if got and callable(previous):
            previous(*got[0])
        elif got and previous != signal.SIG_IGN:
            raise KeyboardInterrupt
