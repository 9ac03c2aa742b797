"""Datasets to training tensors: reading, unit-cube gradients, seeded splits, streaming over parts,
and the hover targets (the derived quantities follow the HoverProblem's definitions)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from wingbo.errors import DatasetError
from wingbo.jobs.dataset import read_dataset
from wingbo.surrogates import HoverSurrogate, HoverTargets, make_surrogate
from wingbo.surrogates.data import (HoverPartsDataset, HoverTensorDataset, read_hover_data, split_indices, split_of,
                                    target_normalisation)


def test_read_matches_the_dataset(tiny_dataset):
    data = read_hover_data(tiny_dataset, gradients=True)
    df = read_dataset(tiny_dataset)
    assert len(data) == 128 and data.u.shape == (128, 8) and data.has_gradients
    assert np.array_equal(data.u.numpy(), df[[f"u{j}" for j in range(8)]].to_numpy())
    assert np.array_equal(data.lift_g.numpy(), df["lift_g"].to_numpy())
    head = read_hover_data(tiny_dataset, n=40)
    assert torch.equal(head.u, data.u[:40]) and not head.has_gradients
    rows = torch.tensor([100, 3, 64, 31])  # across parts, in this order
    some = read_hover_data(tiny_dataset, rows=rows, gradients=True)
    assert torch.equal(some.u, data.u[rows]) and torch.equal(some.grad_power_u, data.grad_power_u[rows])


def test_gradients_are_in_the_unit_cube(tiny_dataset):
    """d power / du from the dataset = the hover problem's own autograd gradient of P* times the mass."""
    data = read_hover_data(tiny_dataset, n=6, gradients=True)
    problem = data.spec.build()
    out = problem.evaluate(data.u, with_gradients=True)
    assert torch.allclose(data.grad_power_u, out.objective_grad * problem.mass_g, rtol=1e-9, atol=1e-12)
    # slack_lift = 2 lift_g / mass_g - 1
    assert torch.allclose(data.grad_lift_u * 2 / problem.mass_g, out.slack_grad[:, 0], rtol=1e-9, atol=1e-12)


def test_targets_and_their_gradients(tiny_dataset):
    data = read_hover_data(tiny_dataset, n=16, gradients=True)
    for targets in (HoverTargets(), HoverTargets(frequency_scaling=False), HoverTargets(lift="none", power="none")):
        X, Y, dY = data.tensors(targets)
        assert X.shape == (16, 8) and Y.shape == (16, 2) and dY.shape == (16, 2, 8)
        hs = HoverSurrogate(make_surrogate("rbf"), data.spec, targets)
        lift, power = targets.decode(Y, hs.frequency(X))
        assert torch.allclose(lift, data.lift_g, rtol=1e-12) and torch.allclose(power, data.power_w, rtol=1e-12)


def test_derived_quantities_follow_the_problem(tiny_dataset):
    """P*, the slacks and the penalised objective from the true lift and power equal the dataset's."""
    data = read_hover_data(tiny_dataset)
    df = read_dataset(tiny_dataset)
    hs = HoverSurrogate(make_surrogate("rbf"), data.spec)
    h = hs.derive(data.u, data.lift_g, data.power_w)
    for name, got in (("p_star_w_per_g", h.p_star), ("slack_lift", h.slack_lift), ("slack_re", h.slack_re),
                      ("penalized_objective", h.penalized), ("reynolds", h.reynolds)):
        assert np.allclose(got.numpy(), df[name].to_numpy(), rtol=1e-10, atol=1e-12), name
    assert np.array_equal(h.feasible.numpy(), df["feasible"].to_numpy())


def test_split_indices_are_seeded_disjoint_and_complete():
    a = split_indices(1000, (0.8, 0.1, 0.1), seed=3)
    b = split_indices(1000, (0.8, 0.1, 0.1), seed=3)
    c = split_indices(1000, (0.8, 0.1, 0.1), seed=4)
    assert [len(x) for x in a] == [800, 100, 100]
    assert all(torch.equal(x, y) for x, y in zip(a, b)) and not torch.equal(a[0], c[0])
    assert torch.equal(torch.sort(torch.cat(a)).values, torch.arange(1000))
    with pytest.raises(DatasetError):
        split_indices(10, (0.5, 0.6))


def test_split_of_is_a_function_of_the_design_index():
    i = np.arange(20000)
    s = split_of(i, (0.8, 0.1, 0.1), seed=0)
    assert np.array_equal(s[5000:6000], split_of(i[5000:6000], (0.8, 0.1, 0.1), seed=0))
    frac = np.bincount(s, minlength=3) / len(i)
    assert np.allclose(frac, [0.8, 0.1, 0.1], atol=0.01)
    assert not np.array_equal(s, split_of(i, (0.8, 0.1, 0.1), seed=1))


def test_streaming_covers_each_split_once(tiny_dataset):
    data = read_hover_data(tiny_dataset, gradients=True)
    X, Y, dY = data.tensors(HoverTargets())
    splits = split_of(data.design_index.numpy(), (0.6, 0.2, 0.2), seed=2)
    seen = []
    for split in ("train", "val", "test"):
        stream = HoverPartsDataset(tiny_dataset, split, (0.6, 0.2, 0.2), seed=2, batch_size=10, gradients=True,
                                   dtype=torch.float64)
        rows = torch.cat([b[0] for b in stream])
        assert all(b[2].shape[1:] == (2, 8) for b in stream)
        want = X[torch.from_numpy(splits == ("train", "val", "test").index(split))]
        assert torch.equal(torch.sort(rows[:, 0]).values, torch.sort(want[:, 0]).values)
        seen.append(rows)
        # another epoch: the same rows in another order
        stream.set_epoch(1)
        again = torch.cat([b[0] for b in stream])
        assert torch.equal(torch.sort(again[:, 0]).values, torch.sort(rows[:, 0]).values)
    assert sum(len(s) for s in seen) == 128
    loader = torch.utils.data.DataLoader(HoverPartsDataset(tiny_dataset, batch_size=16), batch_size=None)
    assert sum(b[0].shape[0] for b in loader) == int((splits_default := split_of(
        data.design_index.numpy(), (0.8, 0.1, 0.1), 0) == 0).sum()) and splits_default.any()


def test_normalisation_in_one_streaming_pass(tiny_dataset):
    stream = HoverPartsDataset(tiny_dataset, "train", seed=0, batch_size=7, dtype=torch.float64)
    norm = target_normalisation(stream)
    data = read_hover_data(tiny_dataset)
    _, Y, _ = data.tensors(HoverTargets())
    Yt = Y[torch.from_numpy(split_of(data.design_index.numpy(), (0.8, 0.1, 0.1), 0) == 0)]
    assert np.allclose(norm.mean, Yt.mean(0).numpy()) and np.allclose(norm.std, Yt.std(0, correction=0).numpy())
    assert torch.allclose(norm.invert(norm.apply(Yt)), Yt)


def test_tensor_dataset(tiny_dataset):
    ds = HoverTensorDataset(read_hover_data(tiny_dataset, gradients=True))
    x, y, dy = ds[3]
    assert len(ds) == 128 and x.shape == (8,) and y.shape == (2,) and dy.shape == (2, 8) and x.dtype == torch.float32


def test_bad_folders(tmp_path, tiny_dataset, tiny_test_dataset):
    with pytest.raises(DatasetError, match="not a wingbo dataset"):
        read_hover_data(tmp_path)
    with pytest.raises(DatasetError, match="no gradient"):
        read_hover_data(tiny_test_dataset, gradients=True)
    with pytest.raises(DatasetError, match="asked for"):
        read_hover_data(tiny_dataset, n=129)
