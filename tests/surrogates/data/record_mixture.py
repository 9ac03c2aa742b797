"""Record mixture weights and predictions (seed 11): ``python record_mixture.py OUT.json``
(``mixture_reference.json``, written with the code before the move; ``MixtureSurrogate(mix).fit(X, y, perm)``
was the old call, ``MixtureSurrogate(mixture=mix).fit(X, y, perm=perm)`` the new one)."""
import json, sys, torch
torch.set_num_threads(1)
from wingbo.surrogates import MixtureSurrogate
g = torch.Generator().manual_seed(11)
out = {}
for m, mix in ((20, "MIX_RcKgM"), (20, "MIX_RcKg"), (60, "MIX_RcKgM")):
    X = torch.rand(m, 3, dtype=torch.float64, generator=g) * torch.tensor([100.0, 30.0, 5.0], dtype=torch.float64)
    y = torch.sin(X[:, 0] / 30) + (X[:, 1] / 30) ** 2 + 0.1 * X[:, 2]
    Xq = torch.rand(50, 3, dtype=torch.float64, generator=g) * torch.tensor([100.0, 30.0, 5.0], dtype=torch.float64)
    perm = torch.randperm(m, generator=g) if m > 50 else None
    s = MixtureSurrogate(mixture=mix).fit(X, y, perm=perm)
    out[f"{mix}-{m}"] = {"X": X.tolist(), "y": y.tolist(), "Xq": Xq.tolist(), "perm": None if perm is None else perm.tolist(),
                          "weights": [float(w).hex() for w in s.weights], "pred": [float(v).hex() for v in s.predict(Xq).mean[:, 0]]}
json.dump(out, open(sys.argv[1], "w"))
