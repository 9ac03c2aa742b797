"""The opt-in torch.compile path: the same numbers as eager, to rounding.

Compiling takes 10-90 s the first time in a process (inductor builds C++ kernels, cached on
disk afterwards), so this file holds one evaluation of a small batch.
"""

from __future__ import annotations

import shutil

import pytest
import torch

from wingbo import TABLE1_SPACE, UBETEvaluator
from wingbo.jobs.dataset import DatasetConfig
from wingbo.problems.hover_spec import HoverSpec
from wingbo.sampling import sobol

pytestmark = pytest.mark.slow  # torch.compile compiles for seconds to a minute: the full tier only


@pytest.mark.skipif(shutil.which("g++") is None and shutil.which("c++") is None,
                    reason="torch.compile on the CPU needs a C++ compiler")
def test_compiled_evaluator_equals_eager():
    x = TABLE1_SPACE.from_unit(sobol(64, 8, seed=3))
    eager = UBETEvaluator().evaluate(x)
    compiled = UBETEvaluator(compile=True).evaluate(x)
    for name, a in eager.tensors().items():
        b = getattr(compiled, name)
        if a.is_floating_point():  # rounding-level differences, relative to the field's size
            assert bool(((a - b).abs() <= 1e-12 * max(float(a.abs().max()), 1e-3)).all()), name
        else:
            assert torch.equal(a, b), name


def test_compile_is_part_of_a_datasets_identity_only_when_on():
    plain = DatasetConfig(n=16)
    assert "compile" not in plain.identity()["problem"]  # only non-default extras enter the spec's identity
    on = DatasetConfig(n=16, problem=HoverSpec(compile=True))
    assert on.identity()["problem"]["compile"] is True
    assert on.settings_hash() != plain.settings_hash()
    assert on.build_problem().evaluator.compile and not plain.build_problem().evaluator.compile
