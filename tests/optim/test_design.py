"""Symmetric Latin hypercube design (spec CAND_BASELINE.md, "Initial design: SLHD")."""

import pytest
import torch

from wingbo.optim.design import slhd, slhd_levels


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize("m,d", [(30, 8), (31, 8), (12, 3), (7, 1)])
def test_midpoint_levels_one_per_column(m, d):
    u = slhd(m, d, _gen(0))
    assert u.shape == (m, d) and u.dtype == torch.float64
    levels = (2 * torch.arange(1, m + 1, dtype=torch.float64) - 1) / (2 * m)  # (2i - 1) / (2m)
    for j in range(d):
        assert torch.allclose(torch.sort(u[:, j]).values, levels, rtol=0, atol=1e-15), f"column {j}"
    assert (u > 0).all() and (u < 1).all()  # no point on a bound


def test_first_column_in_order_and_middle_row():
    u = slhd(31, 8, _gen(3))
    assert torch.equal(u[:, 0], (2 * torch.arange(1, 32, dtype=torch.float64) - 1) / 62)
    # odd m: row k+1 (k = 15) takes level k+1 = 16 in every column, i.e. the centre 0.5
    assert torch.allclose(u[15], torch.full((8,), 0.5, dtype=torch.float64), atol=1e-15)


@pytest.mark.parametrize("m", [30, 31])
def test_mirrored_pairs(m):
    u = slhd(m, 8, _gen(1))
    # every point has its mirror image through the centre: row i and row m+1-i
    assert torch.allclose(u + u.flip(0), torch.ones_like(u), rtol=0, atol=1e-14)


def test_coin_flip_uses_both_orientations():
    lv = slhd_levels(30, 8, _gen(2))
    top = lv[:15, 1:]  # first k rows of the random columns
    assert (top <= 15).any() and (top > 15).any()  # some pairs kept, some swapped
    # without the flip the first k rows would hold a permutation of 1..k in every column
    assert not all(sorted(top[:, j].tolist()) == list(range(1, 16)) for j in range(7))


def test_full_rank_and_redraw():
    # [S, 1] must have rank d + 1; with m = 4, d = 2 some raw draws are collinear
    collinear = 0
    g = _gen(0)
    for _ in range(60):
        lv = slhd_levels(4, 2, g).double()
        collinear += int(torch.linalg.matrix_rank(torch.cat([lv, torch.ones(4, 1)], 1)) < 3)
    assert collinear > 0  # so the redraw loop is exercised
    for seed in range(20):
        u = slhd(4, 2, _gen(seed))
        assert int(torch.linalg.matrix_rank(torch.cat([u, torch.ones(4, 1, dtype=torch.float64)], 1))) == 3
    u = slhd(30, 8, _gen(0))
    assert int(torch.linalg.matrix_rank(torch.cat([u, torch.ones(30, 1, dtype=torch.float64)], 1))) == 9


def test_impossible_rank_raises():
    # mirrored pairs span at most floor(m/2) directions: full rank needs m >= 2d
    with pytest.raises(ValueError):
        slhd(15, 8, _gen(0))
    with pytest.raises(ValueError):  # m = 3, d = 2: every SLHD is collinear (through the centre)
        slhd(3, 2, _gen(0))
    lv = slhd_levels(15, 8, _gen(0)).double()
    assert int(torch.linalg.matrix_rank(torch.cat([lv, torch.ones(15, 1)], 1))) <= 1 + 15 // 2


def test_determinism_by_seed_only():
    a = slhd(30, 8, _gen(7))
    torch.manual_seed(123)  # the global RNG must not matter
    b = slhd(30, 8, _gen(7))
    torch.manual_seed(456)
    c = slhd(30, 8, _gen(8))
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
