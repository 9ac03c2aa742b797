"""Acceptance tests of batching, dtypes and devices of the evaluator."""

from __future__ import annotations

import pytest
import torch

from wingbo.physics import Resolution, UBETEvaluator
from wingbo.problems.hover import HoverProblem
from wingbo.space import PAPER_OPTIMUM, TABLE1_SPACE

F64 = torch.float64
SPACE = TABLE1_SPACE.with_bounds(f=(1.0, 30.0), phi_m=(5.0, 90.0), c_theta=(0.05, 5.0))
FLOAT32_REL = 1e-4  # float32 vs float64: relative, floors 0.1 g and 1 mW (docs/model.md §8)


def designs(n: int, seed: int = 5) -> torch.Tensor:
    u = torch.rand(n, 8, dtype=F64, generator=torch.Generator().manual_seed(seed))
    x = SPACE.from_unit(u)
    x[0] = torch.tensor(PAPER_OPTIMUM, dtype=F64)
    return x


X = designs(12)
FIELDS = ["lift", "lift_translational", "lift_added_mass", "power", "power_aero", "power_inertial",
          "power_flap_trans", "power_flap_rot", "power_flap_added", "power_flap_inertial", "power_pitch_trans",
          "power_pitch_rot", "power_pitch_added", "power_pitch_inertial", "power_inertial_net", "reynolds",
          "aspect_ratio", "area", "r2", "mean_chord", "wing_mass"]


@pytest.mark.parametrize("res", [Resolution(), Resolution(n_span=10, n_time=30, scheme="midpoint")],
                         ids=["gauss", "midpoint"])
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_batch_equals_one_by_one(res):
    ev = UBETEvaluator(res)
    batch = ev.evaluate(X)
    singles = [ev.evaluate(X[i:i + 1]) for i in range(X.shape[0])]
    for name in FIELDS:
        b = getattr(batch, name)
        s = torch.cat([getattr(r, name) for r in singles])
        assert b.shape == (X.shape[0],)
        assert torch.allclose(b, s, rtol=1e-13, atol=0), name
    assert batch.nonconverged.shape == (X.shape[0],)
    assert torch.equal(batch.nonconverged, torch.cat([r.nonconverged for r in singles]))


def test_batch_order_does_not_matter():
    ev = UBETEvaluator()
    perm = torch.randperm(X.shape[0], generator=torch.Generator().manual_seed(0))
    a, b = ev.evaluate(X), ev.evaluate(X[perm])
    for name in FIELDS:
        assert torch.allclose(getattr(a, name)[perm], getattr(b, name), rtol=1e-13, atol=0), name


@pytest.mark.parametrize("shape", [(2, 3), (3, 1, 2), (1,), (6,)])
def test_arbitrary_leading_batch_shapes(shape):
    ev = UBETEvaluator()
    n = 1
    for s in shape:
        n *= s
    x = X[:n]
    flat = ev.evaluate(x)
    shaped = ev.evaluate(x.reshape(*shape, 8))
    for name, v in shaped.tensors().items():
        assert v.shape == shape, name
        assert torch.allclose(v.reshape(-1), getattr(flat, name).reshape(-1).to(v.dtype), rtol=1e-13, atol=0), name
    assert shaped.lift_g.shape == shape
    assert shaped.converged.shape == shape


def test_single_design_without_batch_dimension():
    ev = UBETEvaluator()
    r = ev.evaluate(X[0])
    assert r.lift.shape == ()
    assert float(r.lift) == pytest.approx(float(ev.evaluate(X[:1]).lift), rel=1e-15)


def test_hover_problem_batch_shapes():
    hp = HoverProblem()
    r = hp.evaluate_designs(X[:6].reshape(2, 3, 8))
    for v in (r.p_star, r.slack_lift, r.slack_re, r.feasible, r.penalized):
        assert v.shape == (2, 3)


@pytest.mark.parametrize("res", [Resolution(), Resolution(n_span=10, n_time=30, scheme="midpoint")],
                         ids=["gauss", "midpoint"])
def test_float32_close_to_float64(res):
    """float32 runs the same code in single precision: relative difference below 1e-4
    (with floors 0.1 g of lift and 1 mW of power), no inflow point unconverged."""
    ev = UBETEvaluator(res)
    r64, r32 = ev.evaluate(X), ev.evaluate(X.float())
    assert r32.lift.dtype == torch.float32 and r32.power.dtype == torch.float32
    assert int(r32.nonconverged.sum()) == 0
    for name in FIELDS:
        a, b = getattr(r64, name), getattr(r32, name).double()
        if name.startswith("lift"):
            floor = 1e-4 * 9.8  # 0.1 g in N
        elif name.startswith("power"):
            floor = 1e-3
        else:
            floor = 0.0
        rel = (b - a).abs() / torch.clamp(a.abs(), min=floor if floor else 1e-300)
        assert float(rel.max()) < FLOAT32_REL, name


def test_results_on_cpu_and_float64_by_default():
    r = UBETEvaluator().evaluate(X)
    for name, v in r.tensors().items():
        assert v.device.type == "cpu", name
    assert r.lift.dtype == F64 and r.nonconverged.dtype == torch.int64


def test_histories_float32():
    ev = UBETEvaluator()
    h64, h32 = ev.histories(X[:2], n_time=40), ev.histories(X[:2].float(), n_time=40)
    assert h32.vertical.translational.dtype == torch.float32
    a, b = h64.vertical.translational, h32.vertical.translational.double()
    assert float((a - b).abs().max()) < 1e-4 * float(a.abs().max())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA is not available on this machine")
def test_cuda_matches_cpu():
    ev = UBETEvaluator()
    cpu = ev.evaluate(X)
    gpu = ev.evaluate(X.cuda())
    for name in FIELDS:
        v = getattr(gpu, name)
        assert v.device.type == "cuda", name
        assert torch.allclose(v.cpu(), getattr(cpu, name), rtol=1e-10, atol=0), name
    x_gpu = X[:3].cuda().requires_grad_(True)
    (g_gpu,) = torch.autograd.grad(ev.evaluate(x_gpu).power.sum(), x_gpu)
    x_cpu = X[:3].clone().requires_grad_(True)
    (g_cpu,) = torch.autograd.grad(ev.evaluate(x_cpu).power.sum(), x_cpu)
    assert torch.allclose(g_gpu.cpu(), g_cpu, rtol=1e-8, atol=1e-12)
    hp = HoverProblem(device="cuda")
    r = hp.evaluate_designs(X[:3])
    assert torch.allclose(r.p_star.cpu(), HoverProblem().evaluate_designs(X[:3]).p_star, rtol=1e-10, atol=0)
