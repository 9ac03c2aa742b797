"""Fixtures of the surrogate tests: tiny wingbo datasets (coarse resolution, gradients) made
once per session with the dataset job, and small synthetic data."""

from __future__ import annotations

import pytest
import torch

from wingbo.jobs.dataset import DatasetConfig, make_dataset
from wingbo.problems.hover_spec import HoverSpec

#: a coarse problem: the tests check plumbing and consistency, not accuracy
COARSE = HoverSpec(n_span=4, n_time=8)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """128 Sobol designs with gradients, in 4 parts of 32 rows."""
    out = tmp_path_factory.mktemp("surrogate-data") / "train"
    make_dataset(DatasetConfig(n=128, chunk_size=32, batch_size=32, gradients=True, problem=COARSE), out,
                 progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_test_dataset(tmp_path_factory):
    """256 uniform designs (another sampler and seed), no gradients."""
    out = tmp_path_factory.mktemp("surrogate-data") / "test"
    make_dataset(DatasetConfig(n=256, sampler="uniform", seed=5, chunk_size=128, problem=COARSE), out, progress=False)
    return out


@pytest.fixture(scope="session")
def synthetic():
    """``X 40 x 3`` in the unit cube, two smooth targets ``Y 40 x 2`` and their gradients
    ``dY 40 x 2 x 3``; and 25 query points."""
    g = torch.Generator().manual_seed(3)
    X = torch.rand(40, 3, dtype=torch.float64, generator=g)
    Xq = torch.rand(25, 3, dtype=torch.float64, generator=g)

    def f(x):
        return torch.stack([torch.sin(3 * x[:, 0]) + x[:, 1] ** 2, torch.exp(0.5 * x[:, 2]) - x[:, 0] * x[:, 1]], -1)

    Xr = X.clone().requires_grad_(True)
    Y = f(Xr)
    dY = torch.stack([torch.autograd.grad(Y[:, j].sum(), Xr, retain_graph=True)[0] for j in range(2)], dim=1)
    return X, Y.detach(), dY.detach(), Xq, f
