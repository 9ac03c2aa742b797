"""bo's derivative-free cell search (``wingbo.optim.bo.cell_search``, ``BOConfig.local_search_cells``):
the plateau detection, the edge probe, and the search moving a chain into cheaper rounding cells."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from wingbo.optim.base import ObservedData
from wingbo.optim.bo import BOConfig
from wingbo.optim.bo.cell_search import edge_probe, plateaus
from wingbo.optim.bo.local_search import LocalSearch
from wingbo.optim.slsqp import point_key
from wingbo.problems.base import FunctionProblem


def _gauge(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A plate whose cost rounds its thickness x0 to steps of 0.1 (cells [0.1 k - 0.05, 0.1 k + 0.05))
    and whose constraint x1 <= 2 x0 sees it unrounded: cost 0.1 k + 0.3 (1 - x1), so each cell's
    optimum is at its upper edge, 0.27 + 0.04 k (x1 = 0.2 k + 0.1)."""
    t = torch.round(x[:, 0] * 10.0) / 10.0
    return t + 0.3 * (1.0 - x[:, 1]), (x[:, 0] - 0.5 * x[:, 1]).unsqueeze(-1)


PROBLEM = FunctionProblem(_gauge, [0.0, 0.0], [1.0, 1.0], constraint_names=["room"])
START = [0.34, 0.68]  # in cell 3, just inside its best point (0.35, 0.7): 0.396


def _rows(points, values, slacks):
    return {point_key(np.asarray(p, dtype=np.float64)): (f, np.asarray(s, dtype=np.float64))
            for p, f, s in zip(points, values, slacks)}


def test_a_plateau_is_a_one_coordinate_move_with_the_same_objective_and_other_slacks():
    x0 = np.array([0.3, 0.5, 0.7])
    rows = _rows([x0, [0.301, 0.5, 0.7], [0.3, 0.501, 0.7], [0.3, 0.5, 0.701], [0.301, 0.501, 0.7]],
                 [1.0, 1.0, 1.1, 1.0, 1.0],
                 [[0.2, 3.0], [0.21, 3.0], [0.2, 3.0], [0.2, 3.0], [0.3, 3.0]])
    # x0: same objective, the first slack up when it rises: tighter downwards; x1: another objective;
    # x2: the same slacks too (the coordinate enters nothing seen); the last point moves two coordinates
    assert plateaus(rows, x0) == [(0, -1)]
    falling = _rows([x0, [0.3, 0.5, 0.69]], [1.0, 1.0], [[0.2, 3.0], [0.2, 2.5]])
    assert plateaus(falling, x0) == [(2, -1)]  # the slack falls downwards: that is the tighter side
    mixed = _rows([x0, [0.301, 0.5, 0.7]], [1.0, 1.0], [[0.2, 3.0], [0.21, 2.9]])
    assert plateaus(mixed, x0) == []
    assert plateaus({}, x0) == []  # the start untold
    tiny = _rows([x0, [0.3 + 1e-9, 0.5, 0.7]], [1.0, 1.0], [[0.2, 3.0], [0.2 + 1e-12, 3.0]])
    assert plateaus(tiny, x0) == []  # a step below min_step is numerics, not a cell


def test_the_edge_probe_finds_the_next_cells_edge_within_tol_and_only_where_it_is_cheaper():
    def lookup(x):
        return float(_gauge(torch.as_tensor(x).reshape(1, -1))[0][0])

    x0 = np.array(START)
    edge = edge_probe(lookup, x0, 0, -1, h0=1e-3, tol=1e-5)
    assert 0.25 - 1e-5 <= edge[0] <= 0.25 and edge[1] == x0[1]  # cell 2 (0.25 rounds to 0.2: half to even)
    assert lookup(edge) < lookup(x0)
    assert edge_probe(lookup, x0, 0, +1, h0=1e-3, tol=1e-5) is None  # dearer upwards
    assert edge_probe(lookup, x0, 1, -1, h0=1e-3, tol=1e-5) is None  # x1 is no staircase: it changes at once and costs more
    flat = edge_probe(lambda x: 1.0, x0, 0, -1, h0=1e-3, tol=1e-5)
    assert flat is None  # no edge within reach


def _drive(ls: LocalSearch, data: ObservedData, most: int = 400) -> list[dict]:
    ls.tell(data.u, PROBLEM.evaluate(data.u))
    infos = []
    while len(infos) < most:
        pts, info = ls.next_points(1, [], data, len(data), {}, restarts=2)
        if not pts:
            return infos
        u = pts[0].reshape(1, -1)
        out = PROBLEM.evaluate(u)
        data.add(u, out)
        ls.tell(u, out)
        infos += info
    raise AssertionError(f"the chains did not end within {most} points")


def _data() -> ObservedData:
    data = ObservedData(2, 1)
    u = torch.tensor([START, [0.9, 0.1], [0.6, 0.2]], dtype=torch.float64)
    data.add(u, PROBLEM.evaluate(u))
    return data


def test_the_cell_search_moves_the_chain_into_the_cheaper_cells_and_stops_at_its_limit():
    cfg = BOConfig()
    assert (cfg.local_search_cells, cfg.local_search_cell_radius, cfg.local_search_cell_tol) == (2, 0.05, 2e-5)
    ls = LocalSearch(2, 1, cfg)
    data = _data()
    infos = _drive(ls, data)
    cells = [c for c in ls.chains if c.cell >= 0]
    assert [(c.cell, c.direction) for c in cells] == [(0, -1), (0, -1)]  # the limit: two searches
    assert ls.chains[0].reason == "quantised" and all(c.improved for c in cells)
    assert {i["cell"] for i in infos if "cell" in i} == {0}
    i, f = data.best_feasible()
    best = data.u[i]
    # two cells down: cell 1's optimum 0.31 at (0.15, 0.3), reached to the edge's tolerance
    assert 0.15 - 1e-4 < float(best[0]) < 0.15 and f == pytest.approx(0.31, abs=1e-3)
    assert f < 0.31 + 1e-3 and math.isfinite(f)


def test_without_it_the_chain_stays_in_its_cell():
    with pytest.raises(ValueError, match=r"^need local_search_cells >= 0, 0 < local_search_cell_radius < 0.5, "
                                         r"local_search_cell_tol > 0 and local_search_cell_patience >= 1, got -1, 0.05, 2e-05, 6$"):
        BOConfig(local_search_cells=-1)
    ls = LocalSearch(2, 1, BOConfig(local_search_cells=0))
    data = _data()
    _drive(ls, data)
    assert all(c.cell < 0 for c in ls.chains)
    i, f = data.best_feasible()
    assert 0.25 <= float(data.u[i][0]) < 0.35 and f >= 0.39 - 1e-9  # cell 3 at best


def test_a_cell_search_resumes_from_its_state_at_the_same_next_point():
    import copy

    ls = LocalSearch(2, 1, BOConfig())
    data = _data()
    ls.tell(data.u, PROBLEM.evaluate(data.u))
    for _ in range(60):  # into the first cell search's solver steps
        pts, info = ls.next_points(1, [], data, len(data), {}, restarts=2)
        u = pts[0].reshape(1, -1)
        out = PROBLEM.evaluate(u)
        data.add(u, out)
        ls.tell(u, out)
        if "cell" in info[0] and len(data) > 20:
            break
    assert not ls.chains[-1].done and ls.chains[-1].cell == 0
    fresh = LocalSearch(2, 1, BOConfig())
    fresh.load_state_dict(copy.deepcopy(ls.state_dict()), data)
    x, _ = ls.next_points(1, [], data, len(data), {}, restarts=2)
    y, _ = fresh.next_points(1, [], data, len(data), {}, restarts=2)
    assert torch.equal(x[0], y[0]) and fresh.chains == ls.chains
