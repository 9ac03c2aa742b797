"""The CAND family under the ``Surrogate`` interface gives the results it gave before the move:
mixture weights and predictions (quick), and a recorded CAND run's samples (slow), to rounding.
The reference files were recorded with the code before the move
(``tests/surrogates/data/record_*.py``, same seeds).

To rounding, not bit for bit: on one machine the runs repeat bit for bit, but torch's vectorised
kernels differ in the last bit between CPUs (on 2026-12-18 an AMD EPYC gave a UBET objective one
ulp from the recorded one, and mixture weights 3e-13 apart). A refactoring that changed the
method would move the values by far more than ``RTOL``, and a changed sample choice would move
the designs by far more than ``UTOL``."""

import json
from pathlib import Path

import pytest
import torch

from wingbo.surrogates import MixtureSurrogate

DATA = Path(__file__).parent / "data"


RTOL = 1e-10  # relative, on values: rounding differences between CPUs were at most 3e-13
UTOL = 1e-12  # absolute, on designs in the unit cube: the recorded ones repeat exactly here


def _floats(hexes):
    return [float.fromhex(h) for h in hexes]


def _values(tensor):
    return [float(v) for v in tensor]


def test_mixture_weights_and_predictions_repeat():
    ref = json.loads((DATA / "mixture_reference.json").read_text())
    for key, case in ref.items():
        mixture = key.rsplit("-", 1)[0]
        X, y, Xq = (torch.tensor(case[k], dtype=torch.float64) for k in ("X", "y", "Xq"))
        perm = None if case["perm"] is None else torch.tensor(case["perm"])
        s = MixtureSurrogate(mixture=mixture).fit(X, y, perm=perm)
        assert _values(s.weights) == pytest.approx(_floats(case["weights"]), rel=RTOL), key
        assert _values(s.predict(Xq).mean[:, 0]) == pytest.approx(_floats(case["pred"]), rel=RTOL), key


@pytest.mark.slow
# the first 36 / 40 of the recorded 56 / 60 samples (20 CAND steps each): a CAND step does not
# depend on the budget, and the later steps, with the most data, were most of the test's time
@pytest.mark.parametrize("case, budget", [("hover", 36), ("function", 40)])
def test_cand_run_records_the_same_samples(case, budget):
    import importlib.util

    spec = importlib.util.spec_from_file_location("record_cand", DATA / "record_cand.py")
    rec = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rec)
    ref = json.loads((DATA / "cand_reference.json").read_text())[case]
    got = rec.record_case(case, budget)
    assert len(got["u"]) == budget
    for got_u, ref_u in zip(got["u"], ref["u"][:budget], strict=True):
        assert _floats(got_u) == pytest.approx(_floats(ref_u), abs=UTOL, rel=0)
    assert _floats(got["objective"]) == pytest.approx(_floats(ref["objective"][:budget]), rel=RTOL)
