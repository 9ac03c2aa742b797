"""The glibc allocator tuning used by the wingbo command."""

from __future__ import annotations

import ctypes
import sys

import pytest

from wingbo._util.malloc_tuning import tune_malloc


def test_tune_malloc_is_idempotent_and_reports_what_it_did():
    first = tune_malloc()
    assert tune_malloc() is first
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6").mallopt
        except (OSError, AttributeError):
            pytest.skip("not glibc")
        assert first is True  # glibc accepts both settings (values within its limits)
    else:
        assert first is False
