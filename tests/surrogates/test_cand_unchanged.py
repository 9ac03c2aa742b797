"""The CAND family under the ``Surrogate`` interface gives the results it gave before the move:
mixture weights and predictions bit for bit (quick), and a recorded CAND run's samples bit
for bit (slow). The reference files were recorded with the code before the move
(``tests/surrogates/data/record_*.py``, same seeds)."""

import json
from pathlib import Path

import pytest
import torch

from wingbo.surrogates import MixtureSurrogate

DATA = Path(__file__).parent / "data"


def _hex(values):
    return [float(v).hex() for v in values]


def test_mixture_weights_and_predictions_are_bit_identical():
    ref = json.loads((DATA / "mixture_reference.json").read_text())
    for key, case in ref.items():
        mixture = key.rsplit("-", 1)[0]
        X, y, Xq = (torch.tensor(case[k], dtype=torch.float64) for k in ("X", "y", "Xq"))
        perm = None if case["perm"] is None else torch.tensor(case["perm"])
        s = MixtureSurrogate(mixture=mixture).fit(X, y, perm=perm)
        assert _hex(s.weights) == case["weights"], key
        assert _hex(s.predict(Xq).mean[:, 0]) == case["pred"], key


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
    assert got["u"] == ref["u"][:budget]
    assert got["objective"] == ref["objective"][:budget]
