"""The MLP surrogates' training: the float64 L-BFGS finish after AdamW
(``wingbo.surrogates.neural``, ``lbfgs_steps``)."""

from __future__ import annotations

import pytest
import torch

from wingbo.errors import ConfigError
from wingbo.surrogates import make_surrogate


def _smooth(n: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, 3, dtype=torch.float64, generator=g)
    Y = torch.stack([torch.sin(3 * X[:, 0]) + X[:, 1] ** 2, torch.exp(0.5 * X[:, 2]) - X[:, 0] * X[:, 1]], -1)
    return X, Y


# the Sobolev MLP's case (4 s, the quick tier's slowest) in the full tier; the plain MLP's runs the same code path
@pytest.mark.parametrize("name", ["mlp", pytest.param("mlp-sobolev", marks=pytest.mark.slow)])
def test_lbfgs_finish_lowers_the_test_error(name):
    X, Y = _smooth(200, 0)
    Xq, Yq = _smooth(500, 1)
    dY = None
    if name == "mlp-sobolev":
        Xr = X.clone().requires_grad_(True)
        Yr = torch.stack([torch.sin(3 * Xr[:, 0]) + Xr[:, 1] ** 2, torch.exp(0.5 * Xr[:, 2]) - Xr[:, 0] * Xr[:, 1]], -1)
        dY = torch.stack([torch.autograd.grad(Yr[:, j].sum(), Xr, retain_graph=True)[0] for j in range(2)], 1)
    common = dict(hidden=(16, 16), ensemble=1, max_steps=300, batch_size=32, seed=0)
    rmse = {}
    for steps in (0, 30):
        m = make_surrogate(name, lbfgs_steps=steps, **common).fit(X, Y, dY)
        rmse[steps] = float(((m.predict(Xq).mean - Yq) ** 2).mean().sqrt())
        info = m.card["fit_info"]
        if steps:
            assert 1 <= info["lbfgs_steps"] <= 30
            assert all(p.dtype == torch.float64 for p in m._net.parameters())  # the finish trains in float64
            # each member keeps its best parameters by the validation MAE: the finish never ends worse
            assert all(b <= a for a, b in zip(info["lbfgs_start_val_mae_standardised"],
                                              info["lbfgs_val_mae_standardised"]))
            assert info["lbfgs_val_mae_standardised"] < info["lbfgs_start_val_mae_standardised"]
        else:
            assert "lbfgs_steps" not in info
    assert rmse[30] < 0.5 * rmse[0], rmse


def test_a_finished_model_saves_and_loads_in_float64(tmp_path):
    X, Y = _smooth(60, 2)
    m = make_surrogate("mlp", hidden=(8,), ensemble=2, max_steps=50, batch_size=16, lbfgs_steps=3, seed=4).fit(X, Y)
    path = tmp_path / "m.pt"
    m.save(path)
    from wingbo.surrogates import load_surrogate

    again = load_surrogate(path)
    assert all(p.dtype == torch.float64 for p in again._net.parameters())
    assert torch.equal(again.predict(X).mean, m.predict(X).mean)


def test_lbfgs_settings_are_checked():
    with pytest.raises(ConfigError, match=r"MLPConfig.lbfgs_steps must be an integer >= 0, got -1"):
        make_surrogate("mlp", lbfgs_steps=-1)
    with pytest.raises(ConfigError, match=r"SobolevConfig.lbfgs_patience must be an integer >= 1, got 0"):
        make_surrogate("mlp-sobolev", lbfgs_patience=0)


def test_range_excess_measures_predictions_outside_the_training_range():
    """``_range_excess``: a member whose output is a constant c above a training range [0, 2]
    lies (c - 2) / 2 ranges outside it; one inside the range has excess 0."""
    from wingbo.surrogates.neural import EnsembleMLP, _range_excess

    net = EnsembleMLP(2, 3, 1, (4,), "silu", torch.Generator().manual_seed(0), torch.float64)
    last = net.net[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias[0, 0, 0] = 5.0  # member 0: constant 5
        last.bias[1, 0, 0] = 1.0  # member 1: constant 1, inside
    Y_train = torch.tensor([[0.0], [2.0], [1.0]], dtype=torch.float64)
    assert _range_excess(net, Y_train, seed=0) == pytest.approx([1.5, 0.0])


def test_a_smooth_fit_reports_its_range_excess_without_a_warning():
    import warnings

    X, Y = _smooth(200, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = make_surrogate("mlp", hidden=(16, 16), ensemble=2, max_steps=300, batch_size=32, lbfgs_steps=5,
                           seed=0).fit(X, Y)
    excess = m.card["fit_info"]["range_excess"]
    assert len(excess) == 2 and all(0.0 <= e < 1.0 for e in excess)


def test_a_fit_far_outside_its_training_range_warns(monkeypatch):
    from wingbo.surrogates import neural

    monkeypatch.setattr(neural, "_range_excess", lambda net, Y, seed: [0.2, 2.0])
    X, Y = _smooth(60, 3)
    with pytest.warns(UserWarning, match=r"mlp: on 16384 box inputs a prediction lies 2 x the training targets' "
                                         r"range outside that range"):
        m = make_surrogate("mlp", hidden=(8,), ensemble=2, max_steps=20, batch_size=16, lbfgs_steps=0,
                           seed=0).fit(X, Y)
    assert m.card["fit_info"]["range_excess"] == [0.2, 2.0]


@pytest.mark.parametrize("n, hidden, weight", [(3000, [256, 256, 256, 256], 3.0), (3001, [128, 128, 128], 1.0)])
def test_the_sobolev_mlp_sizes_its_network_by_n(n, hidden, weight, tmp_path):
    """``hidden = None`` and ``grad_weight = None`` (the defaults): 4 x 256 and 3 for n <= 3,000
    designs, 3 x 128 and 1 above (``SobolevConfig``); the choice is stored, so a loaded model
    rebuilds the same network."""
    X, Y = _smooth(n, 5)
    m = make_surrogate("mlp-sobolev", ensemble=1, max_steps=2, lbfgs_steps=0, seed=0).fit(X, Y, torch.zeros(n, 2, 3,
                                                                                                       dtype=torch.float64))
    info = m.card["fit_info"]
    assert (info["hidden"], info["grad_weight"]) == (hidden, weight)
    assert [lin.weight.shape[-1] for lin in m._net.net if hasattr(lin, "weight")] == hidden + [2]
    m.save(tmp_path / "m.pt")
    from wingbo.surrogates import load_surrogate

    again = load_surrogate(tmp_path / "m.pt")
    assert torch.equal(again.predict(X[:50]).mean, m.predict(X[:50]).mean)


def test_explicit_sobolev_settings_hold_at_every_n():
    X, Y = _smooth(40, 6)
    m = make_surrogate("mlp-sobolev", hidden=(8,), grad_weight=0.5, ensemble=1, max_steps=2, lbfgs_steps=0).fit(
        X, Y, torch.zeros(40, 2, 3, dtype=torch.float64))
    assert (m.card["fit_info"]["hidden"], m.card["fit_info"]["grad_weight"]) == ([8], 0.5)


def test_hidden_none_is_the_models_choice_and_an_empty_tuple_an_error():
    assert make_surrogate("mlp").config.hidden is None and make_surrogate("mlp-sobolev").config.hidden is None
    with pytest.raises(ConfigError, match=r"MLPConfig.hidden must be a non-empty tuple of widths >= 1 "
                                          r"\(or None: by n\), got \(\)"):
        make_surrogate("mlp", hidden=())
    with pytest.raises(ConfigError, match=r"SobolevConfig.hidden must be a non-empty tuple of widths >= 1 "
                                          r"\(or None: by n\), got \(\)"):
        make_surrogate("mlp-sobolev", hidden=())
    with pytest.raises(ConfigError, match=r"SobolevConfig.grad_weight must be a finite number > 0, got 0"):
        make_surrogate("mlp-sobolev", grad_weight=0)
