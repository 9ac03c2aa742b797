"""Shared fixtures of the core acceptance suite (small on purpose).

Reference numbers live in the test files themselves, each with the spec section it comes
from; nothing here reads the specification at run time.
"""

from __future__ import annotations

import pytest
import torch

from wingbo.physics import Resolution, UBETEvaluator
from wingbo.space import PAPER_OPTIMUM


@pytest.fixture(scope="session")
def chi_star() -> torch.Tensor:
    """The paper's Table 2 optimum (spec §1), ``1 x 8`` float64, display units."""
    return torch.tensor([PAPER_OPTIMUM], dtype=torch.float64)


@pytest.fixture(scope="session")
def converged_evaluator() -> UBETEvaluator:
    return UBETEvaluator(Resolution.converged())


@pytest.fixture(scope="session")
def converged_at_optimum(converged_evaluator, chi_star):
    """``UBETResult`` at chi* with ``Resolution.converged()`` (computed once per session)."""
    return converged_evaluator.evaluate(chi_star)
