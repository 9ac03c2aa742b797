"""The surrogate contract (``wingbo.surrogates.base.Surrogate``), checked for every registered model.

Like the optimiser contract (tests/optim/test_contract.py): one cheap case per name of
``SURROGATES``; ``fit`` / ``predict`` shapes, ``std`` exactly where ``has_std``, a save / load
round trip (one file) that predicts the same, ``state_dict`` / ``load_state_dict``, the same
seed giving the same model, autograd gradients where ``differentiable``, a model card, and
the errors of misuse. The SMT peers are skipped with the reason where SMT is not installed.
"""

from __future__ import annotations

import json

import pytest
import torch

from wingbo.errors import ConfigError, DatasetError
from wingbo.surrogates import SURROGATES, load_surrogate, make_surrogate, unavailable_reason
from wingbo.surrogates.base import FILE_FORMAT, Prediction

#: cheap settings per model (the contract, not accuracy)
CHEAP = {
    # a few L-BFGS finish steps exercise that path; the default 100 took 5-9 s per fit here
    "mlp": {"hidden": (16, 16), "ensemble": 2, "max_steps": 60, "batch_size": 16, "lbfgs_steps": 3},
    "mlp-sobolev": {"hidden": (16, 16), "ensemble": 2, "max_steps": 40, "batch_size": 16, "lbfgs_steps": 3},
    "gp": {"fit_maxiter": 15},
    "gp-grad": {"fit_maxiter": 5},
    "kriging": {"max_iter": 20},
    "smt-krg": {"n_start": 1},
    "smt-kpls": {"n_start": 1},
    "smt-genn": {"num_iterations": 20, "hidden_layer_sizes": (8,)},
}
#: exact round trips, except where a refit or GPyTorch's caches round differently in the last bits
TOLERANCE = {"gp": 1e-9, "gp-grad": 1e-9, "smt-krg": 1e-9, "smt-kpls": 1e-9, "smt-genn": 1e-9}


def _make(name, **kw):
    why = unavailable_reason(name)
    if why:
        pytest.skip(why)
    return make_surrogate(name, **{**CHEAP.get(name, {}), **kw})


def _data(synthetic, name):
    X, Y, dY, Xq, _ = synthetic
    n = 20 if name in ("gp-grad", "mixture") else 40
    return X[:n], Y[:n], dY[:n], Xq


@pytest.fixture(scope="module")
def fitted(synthetic):
    cache = {}

    def get(name):
        if name not in cache:
            X, Y, dY, Xq = _data(synthetic, name)
            torch.manual_seed(123)  # the models must not depend on the global RNG: see test_same_seed
            cache[name] = _make(name, seed=1).fit(X, Y, dY)
        return cache[name]

    return get


#: the SMT peers take seconds even on tiny data: the full tier only
NAMES = [pytest.param(n, marks=pytest.mark.slow) if n.startswith("smt") else n for n in SURROGATES]


@pytest.mark.parametrize("name", NAMES)
def test_fit_predict_shapes_and_std(name, fitted, synthetic):
    m = fitted(name)
    Xq = synthetic[3]
    p = m.predict(Xq)
    assert isinstance(p, Prediction) and p.mean.shape == (25, 2) and p.mean.dtype == torch.float64
    assert torch.isfinite(p.mean).all()
    assert (p.std is not None) == m.has_std
    if p.std is not None:
        assert p.std.shape == (25, 2) and (p.std >= 0).all()
    assert m.predict(Xq[:0]).mean.shape == (0, 2)


@pytest.mark.parametrize("name", NAMES)
def test_card(name, fitted):
    card = fitted(name).card
    assert card["model"] == name and card["data"]["n"] in (20, 40) and card["data"]["d"] == 3
    assert card["fit_seconds"] >= 0 and "torch" in card["package_versions"]
    json.dumps(card, default=str)


@pytest.mark.parametrize("name", NAMES)
def test_save_load_round_trip(name, fitted, synthetic, tmp_path):
    m = fitted(name)
    Xq = synthetic[3]
    path = m.save(tmp_path / "model.pt", metrics={"rmse": 0.5})
    state = torch.load(path, weights_only=True)
    assert state["format"] == FILE_FORMAT and state["card"]["metrics"]["rmse"] == 0.5
    back = load_surrogate(path)
    assert type(back) is type(m) and back.config == m.config
    a, b = m.predict(Xq), back.predict(Xq)
    tol = TOLERANCE.get(name, 0.0)
    assert torch.allclose(a.mean, b.mean, rtol=tol, atol=tol)
    if a.std is not None:
        assert torch.allclose(a.std, b.std, rtol=1e-6 if tol else 0.0, atol=1e-9 if tol else 0.0)
    other = type(m)().load_state_dict(m.state_dict())
    assert torch.allclose(other.predict(Xq).mean, a.mean, rtol=tol, atol=tol)


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_model(name, fitted, synthetic):
    X, Y, dY, Xq = _data(synthetic, name)
    torch.manual_seed(999)  # another global RNG state: the model's own seed decides
    again = _make(name, seed=1).fit(X, Y, dY)
    tol = TOLERANCE.get(name, 0.0)
    assert torch.allclose(again.predict(Xq).mean, fitted(name).predict(Xq).mean, rtol=tol, atol=tol)


@pytest.mark.parametrize("name", ["mlp", "mlp-sobolev"])
def test_another_seed_another_model(name, fitted, synthetic):
    X, Y, dY, Xq = _data(synthetic, name)
    other = _make(name, seed=2).fit(X, Y, dY)
    assert not torch.equal(other.predict(Xq).mean, fitted(name).predict(Xq).mean)


@pytest.mark.parametrize("name", NAMES)
def test_autograd_where_differentiable(name, fitted, synthetic):
    m = fitted(name)
    if not m.differentiable:
        pytest.skip(f"{name} predicts through NumPy (not differentiable by autograd)")
    x = synthetic[3][:4].clone().requires_grad_(True)
    m.predict(x).mean.sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    # central differences on one point, one output
    h = 1e-5
    x0 = synthetic[3][:1]
    g = torch.autograd.functional.jacobian(lambda z: m.predict(z).mean[:, 0].sum(), x0.clone())[0]
    with torch.no_grad():
        fd = torch.stack([(m.predict(x0 + h * e).mean[0, 0] - m.predict(x0 - h * e).mean[0, 0]) / (2 * h)
                          for e in torch.eye(3, dtype=torch.float64)])
    assert torch.allclose(g, fd, rtol=1e-3, atol=1e-4 * max(1.0, float(fd.abs().max())))


@pytest.mark.parametrize("name", NAMES)
def test_misuse(name, synthetic):
    X, Y, dY, Xq = _data(synthetic, name)
    m = _make(name)
    with pytest.raises(ConfigError):
        m.predict(Xq)
    with pytest.raises(ConfigError):
        m.state_dict()
    if m.uses_gradients:
        with pytest.raises(DatasetError, match="gradients"):
            m.fit(X, Y)
    bad = Y.clone()
    bad[0, 0] = float("nan")
    with pytest.raises(DatasetError, match="non-finite"):
        m.fit(X, bad, dY)
    with pytest.raises(ConfigError):
        make_surrogate(name, not_an_option=1)


def test_registry_and_configs():
    with pytest.raises(ConfigError, match="registered"):
        make_surrogate("nope")
    for name, cls in SURROGATES.items():
        cfg = cls.config_class()
        assert cls.config_class.from_dict(cfg.to_dict()) == cfg
        assert cls.name == name
    with pytest.raises(ConfigError):
        make_surrogate("mlp", hidden=())
    with pytest.raises(ConfigError):
        make_surrogate("mlp", ensemble=0)
    with pytest.raises(ConfigError):
        make_surrogate("gp", kernel="cubic")


def test_device_cuda_without_cuda_is_one_clear_error(synthetic):
    from wingbo.errors import DeviceError

    if torch.cuda.is_available():
        pytest.skip("CUDA is available here")
    X, Y, dY, _ = _data(synthetic, "mlp")
    with pytest.raises(DeviceError, match="CUDA is not available"):
        make_surrogate("mlp", device="cuda", **CHEAP["mlp"]).fit(X, Y)
