"""Keep freed tensor memory in the process (glibc only): fewer page faults in the evaluator.

Each eager torch op of the batched evaluator allocates a fresh tensor of about 1 MB at
batch 1024, and glibc hands blocks that large to ``mmap`` and returns them to the kernel on
free, so every op pays page faults on fresh pages. Raising ``M_MMAP_THRESHOLD`` to its
maximum (32 MiB on 64-bit) and ``M_TRIM_THRESHOLD`` keeps that memory in the heap for
reuse: measured 1.15-1.7x more designs/s at batch 1024 on the project's 2-core machine. It
is what the ``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_`` environment variables do,
done from Python because a CLI user should not have to know. The ``wingbo`` command calls
``tune_malloc()`` at start-up; the library never does it behind a user's back (call it
yourself in a long-running evaluation script if you like). Memory stays bounded: the heap
keeps at most what the largest chunk needed. Hand-written: no library exposes ``mallopt``.
"""

from __future__ import annotations

import ctypes
import sys

__all__ = ["tune_malloc"]

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc's DEFAULT_MMAP_THRESHOLD_MAX on 64-bit
_TRIM_THRESHOLD = 256 * 1024 * 1024

_done: bool | None = None


def tune_malloc() -> bool:
    """Apply the settings once per process; True where glibc accepted them (Linux/glibc),
    False elsewhere (no effect, no error)."""
    global _done
    if _done is not None:
        return _done
    _done = False
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    _done = bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))
    return _done
