"""From a wingbo dataset folder (``wingbo dataset``, format 2) to training tensors.

    >>> data = read_hover_data("datasets/sobol-1000000-seed0-grad", n=10_000, gradients=True)  # doctest: +SKIP
    >>> train, val, test = split_indices(len(data), (0.8, 0.1, 0.1), seed=0)                   # doctest: +SKIP
    >>> X, Y, dY = data.subset(train).tensors(HoverTargets())     # n x 8, n x 2, n x 2 x 8    # doctest: +SKIP

* ``read_hover_data``: the first ``n`` rows (or given rows) as a ``HoverData``: unit-cube
  inputs ``u0 .. u7`` (the dataset's sampled box, the optimiser's coordinates), lift and
  power, and with ``gradients`` their derivatives converted to the unit cube (the dataset
  stores ``d lift_g / d x`` per display unit; ``d/du_j = d/dx_j * (upper_j - lower_j)``).
* ``split_indices``: seeded train / validation / test index sets of an in-memory dataset;
  ``split_of``: the same idea by design index, for data streamed part by part (a keyed
  hash of each ``design_index``, so a design's split does not depend on how it is read).
* ``HoverTensorDataset`` (in memory) and ``HoverPartsDataset`` (an ``IterableDataset`` that
  streams over the Parquet parts: for datasets larger than memory) feed a
  ``torch.utils.data.DataLoader``; ``target_normalisation`` computes the target means and
  standard deviations in one streaming pass (``Normalisation``, stored with a model).

The surrogate layer sits below ``wingbo.jobs`` (which writes datasets), so this module reads
the folder itself, with pyarrow, and checks what ``read_dataset`` checks that matters here:
the card's format version and status, and that every part carries this dataset's settings
hash (footers only).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
import torch
from torch import Tensor

from wingbo.errors import DatasetError
from wingbo.problems.hover_spec import HoverSpec
from wingbo.space import TABLE1_SPACE
from wingbo.surrogates.hover import HoverTargets, frequency_hz

__all__ = ["HoverData", "read_hover_data", "dataset_parts", "split_indices", "split_of", "SPLITS",
           "HoverTensorDataset", "HoverPartsDataset", "Normalisation", "target_normalisation", "read_card_light"]

CARD = "dataset_card.json"
_PART = re.compile(r"^part-(\d{6})\.parquet$")
INPUT_COLUMNS = TABLE1_SPACE.columns
UNIT_COLUMNS = tuple(f"u{j}" for j in range(len(INPUT_COLUMNS)))
SPLITS = ("train", "val", "test")


def read_card_light(path: str | os.PathLike) -> dict[str, Any]:
    """The card of a dataset folder; ``DatasetError`` unless it is a complete format-2 dataset."""
    path = Path(path)
    card_path = path / CARD
    if not card_path.is_file():
        raise DatasetError(f"{path}: not a wingbo dataset (no {CARD}); make one with `wingbo dataset`")
    try:
        card = json.loads(card_path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{card_path}: cannot read the dataset card: {exc}") from None
    if not isinstance(card, dict) or card.get("format_version") != 2:
        raise DatasetError(f"{path}: this dataset is in format {card.get('format_version')!r}; the surrogate loader "
                           "reads format 2 (regenerate it with `wingbo dataset`)")
    if card.get("status") != "complete":
        raise DatasetError(f"{path}: the dataset is {card.get('status')} ({card.get('rows')} of "
                           f"{card['settings']['n']} rows); rerun the same `wingbo dataset` command to complete it")
    return card


def dataset_parts(path: str | os.PathLike, card: dict[str, Any] | None = None) -> list[tuple[Path, int, int]]:
    """``(part, first row, rows)`` of every part in order, each checked against the card."""
    import pyarrow.parquet as pq

    path = Path(path)
    card = card or read_card_light(path)
    size, n = card["settings"]["chunk_size"], card["settings"]["n"]
    out = []
    for p in sorted(path.glob("part-*.parquet")):
        m = _PART.match(p.name)
        if not m:
            continue
        k = int(m.group(1))
        try:
            meta = json.loads((pq.read_metadata(p).metadata or {}).get(b"wingbo.dataset", b"{}"))
        except Exception as exc:  # noqa: BLE001 - an unreadable part is named
            raise DatasetError(f"{p}: cannot be read as Parquet ({exc})") from None
        if meta.get("settings_hash") != card["settings_hash"] or meta.get("chunk") != k:
            raise DatasetError(f"{p}: not chunk {k} of this dataset (settings hash or chunk differ); "
                               "rerun the same `wingbo dataset` command to recompute it")
        out.append((p, k * size, min(n, (k + 1) * size) - k * size))
    if sum(r for _, _, r in out) != n:
        raise DatasetError(f"{path}: parts hold {sum(r for _, _, r in out)} of {n} rows")
    return out


@dataclass(frozen=True)
class HoverData:
    """Designs and outputs of a dataset (rows in dataset order unless subset).

    u: ``n x 8`` unit-cube inputs (float64); lift_g, power_w: ``n``; grad_lift_u,
    grad_power_u: ``n x 8`` derivatives w.r.t. ``u`` [g, W per unit] or None; slack_lift,
    slack_re: ``n`` (the dataset's own, for checks and test metrics); design_index: ``n``;
    spec: the dataset's ``HoverSpec`` (its box is the sampled box); source: the folder.
    """

    u: Tensor
    lift_g: Tensor
    power_w: Tensor
    slack_lift: Tensor
    slack_re: Tensor
    design_index: Tensor
    spec: HoverSpec
    source: str = ""
    grad_lift_u: Tensor | None = None
    grad_power_u: Tensor | None = None

    def __len__(self) -> int:
        return int(self.u.shape[0])

    @property
    def has_gradients(self) -> bool:
        return self.grad_lift_u is not None

    @property
    def feasible(self) -> Tensor:
        return (self.slack_lift >= 0) & (self.slack_re >= 0)

    def subset(self, index: Tensor | Sequence[int] | slice) -> "HoverData":
        """The rows ``index`` (a tensor of indices, a boolean mask or a slice)."""
        sel = lambda t: None if t is None else t[index]  # noqa: E731
        return HoverData(self.u[index], self.lift_g[index], self.power_w[index], self.slack_lift[index],
                         self.slack_re[index], self.design_index[index], self.spec, self.source,
                         sel(self.grad_lift_u), sel(self.grad_power_u))

    def head(self, n: int) -> "HoverData":
        return self.subset(slice(0, n))

    def tensors(self, targets: HoverTargets, gradients: bool | None = None) -> tuple[Tensor, Tensor, Tensor | None]:
        """``(X n x 8, Y n x 2, dY n x 2 x 8 or None)`` for ``targets`` (``gradients``: default
        whether the data has them)."""
        use = self.has_gradients if gradients is None else gradients
        if use and not self.has_gradients:
            raise DatasetError(f"{self.source}: no gradient columns (make the dataset with `wingbo dataset --gradients`)")
        space = self.spec.parameter_space()
        f_hz = frequency_hz(space, self.u)
        Y = targets.encode(self.lift_g, self.power_w, f_hz)
        dY = None
        if use:
            df_du = torch.zeros(self.u.shape[1], dtype=torch.float64)
            j = space.columns.index("f_hz")
            df_du[j] = space.parameters[j].upper - space.parameters[j].lower
            dY = targets.encode_grad(self.lift_g, self.power_w, self.grad_lift_u, self.grad_power_u, f_hz, df_du)
        return self.u, Y, dY


def read_hover_data(path: str | os.PathLike, n: int | None = None, gradients: bool = False,
                    rows: Tensor | np.ndarray | None = None) -> HoverData:
    """Read a dataset folder into a ``HoverData``: the first ``n`` rows (default all), or the
    row indices ``rows`` (sorted or not; returned in that order). Only the parts holding those
    rows are read. ``gradients``: also the gradient columns (``DatasetError`` if absent)."""
    import pyarrow.parquet as pq

    path = Path(path)
    card = read_card_light(path)
    total = int(card["settings"]["n"])
    if gradients and not card["settings"].get("gradients"):
        raise DatasetError(f"{path}: the dataset has no gradient columns (make it with `wingbo dataset --gradients`)")
    if n is not None and not 1 <= n <= total:
        raise DatasetError(f"{path}: asked for {n} rows, the dataset has {total}")
    spec = HoverSpec.from_dict(card["settings"]["problem"], source=f"{path} settings.problem")
    cols = list(UNIT_COLUMNS) + ["design_index", "lift_g", "power_w", "slack_lift", "slack_re"]
    if gradients:
        cols += [f"dlift_g_d_{c}" for c in INPUT_COLUMNS] + [f"dpower_w_d_{c}" for c in INPUT_COLUMNS]
    wanted = np.arange(n if n is not None else total) if rows is None else np.asarray(rows, dtype=np.int64)
    if wanted.size and (wanted.min() < 0 or wanted.max() >= total):
        raise DatasetError(f"{path}: row indices outside 0..{total - 1}")
    pieces = []
    for part, start, count in dataset_parts(path, card):
        inside = wanted[(wanted >= start) & (wanted < start + count)]
        if not inside.size:
            continue
        t = pq.read_table(part, columns=cols)
        arr = {c: t.column(c).to_numpy() for c in cols}
        local = inside - start
        pieces.append((inside, {c: v[local] for c, v in arr.items()}))
    allrows = np.concatenate([p[0] for p in pieces])
    order = np.argsort(allrows, kind="stable")
    back = np.searchsorted(allrows[order], wanted)
    take = order[back]
    col = lambda c: torch.from_numpy(np.ascontiguousarray(np.concatenate([p[1][c] for p in pieces])[take]))  # noqa: E731
    u = torch.stack([col(c) for c in UNIT_COLUMNS], dim=1).double()
    gl = gp = None
    if gradients:
        b = card["settings"]["bounds"]
        span = torch.tensor([b[c][1] - b[c][0] for c in INPUT_COLUMNS], dtype=torch.float64)
        gl = torch.stack([col(f"dlift_g_d_{c}") for c in INPUT_COLUMNS], dim=1) * span
        gp = torch.stack([col(f"dpower_w_d_{c}") for c in INPUT_COLUMNS], dim=1) * span
    return HoverData(u, col("lift_g").double(), col("power_w").double(), col("slack_lift").double(),
                     col("slack_re").double(), col("design_index"), spec, str(path), gl, gp)


# ---------------------------------------------------------------------------------------- splits
def _check_fractions(fractions: Sequence[float]) -> tuple[float, ...]:
    f = tuple(float(x) for x in fractions)
    if not f or any(x < 0 for x in f) or not math.isclose(sum(f), 1.0, abs_tol=1e-9):
        raise DatasetError(f"split fractions must be >= 0 and sum to 1, got {fractions}")
    return f


def split_indices(n: int, fractions: Sequence[float] = (0.8, 0.1, 0.1), seed: int = 0) -> tuple[Tensor, ...]:
    """Disjoint index sets covering ``0..n-1`` in the given proportions (a seeded permutation,
    cut in order; the last set takes the rounding remainder)."""
    f = _check_fractions(fractions)
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(int(seed)))
    cuts = [int(round(sum(f[:i + 1]) * n)) for i in range(len(f) - 1)] + [n]
    out, lo = [], 0
    for c in cuts:
        out.append(perm[lo:c])
        lo = c
    return tuple(out)


def split_of(design_index: np.ndarray | Tensor, fractions: Sequence[float] = (0.8, 0.1, 0.1),
             seed: int = 0) -> np.ndarray:
    """The split (0, 1, ...) of each design by a keyed hash of its ``design_index`` (SplitMix64):
    the same design lands in the same split however the data is read."""
    f = _check_fractions(fractions)
    i = np.asarray(design_index, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = i + np.uint64((int(seed) * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019) % 2**64)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    r = (z >> np.uint64(11)).astype(np.float64) * 2.0**-53
    return np.searchsorted(np.cumsum(f)[:-1], r, side="right")


# ---------------------------------------------------------------------------------------- torch datasets
class HoverTensorDataset(torch.utils.data.Dataset):
    """In-memory ``(x 8, y 2[, dy 2 x 8])`` items of a ``HoverData`` for ``targets``, as ``dtype``."""

    def __init__(self, data: HoverData, targets: HoverTargets | None = None, gradients: bool | None = None,
                 dtype: torch.dtype = torch.float32) -> None:
        X, Y, dY = data.tensors(targets or HoverTargets(), gradients)
        self.X, self.Y = X.to(dtype), Y.to(dtype)
        self.dY = None if dY is None else dY.to(dtype)

    def __len__(self) -> int:
        return self.X.shape[0]

    def __getitem__(self, i):
        return (self.X[i], self.Y[i]) if self.dY is None else (self.X[i], self.Y[i], self.dY[i])


class HoverPartsDataset(torch.utils.data.IterableDataset):
    """Streams a dataset part by part: batches ``(X B x 8, Y B x 2[, dY B x 2 x 8])`` of the
    designs in ``split`` (``split_of`` with ``fractions`` and ``seed``), parts and rows
    shuffled by ``seed + epoch`` (``set_epoch``). Memory: one part at a time. With several
    ``DataLoader`` workers each reads its own share of the parts."""

    def __init__(self, path: str | os.PathLike, split: str = "train", fractions: Sequence[float] = (0.8, 0.1, 0.1),
                 seed: int = 0, batch_size: int = 1024, targets: HoverTargets | None = None, gradients: bool = False,
                 shuffle: bool = True, dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        if split not in SPLITS[:len(fractions)]:
            raise DatasetError(f"split must be one of {SPLITS[:len(fractions)]}, got {split!r}")
        self.path, self.split, self.fractions, self.seed = Path(path), SPLITS.index(split), tuple(fractions), seed
        self.batch_size, self.targets, self.gradients, self.shuffle, self.dtype = (
            batch_size, targets or HoverTargets(), gradients, shuffle, dtype)
        self.card = read_card_light(self.path)
        self.parts = dataset_parts(self.path, self.card)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __iter__(self) -> Iterator[tuple[Tensor, ...]]:
        g = np.random.default_rng([self.seed, self.epoch])
        order = g.permutation(len(self.parts)) if self.shuffle else np.arange(len(self.parts))
        info = torch.utils.data.get_worker_info()
        if info is not None:
            order = order[info.id::info.num_workers]
        for k in order:
            _, start, count = self.parts[k]
            idx = np.arange(start, start + count)
            idx = idx[split_of(idx, self.fractions, self.seed) == self.split]
            if not idx.size:
                continue
            data = read_hover_data(self.path, rows=idx, gradients=self.gradients)
            X, Y, dY = data.tensors(self.targets, self.gradients)
            perm = torch.from_numpy(g.permutation(len(data))) if self.shuffle else torch.arange(len(data))
            for lo in range(0, len(data), self.batch_size):
                b = perm[lo:lo + self.batch_size]
                yield ((X[b].to(self.dtype), Y[b].to(self.dtype)) if dY is None
                       else (X[b].to(self.dtype), Y[b].to(self.dtype), dY[b].to(self.dtype)))


@dataclass(frozen=True)
class Normalisation:
    """Per-target ``mean`` and ``std`` (``k`` each) of a training split: ``(y - mean) / std``."""

    mean: tuple[float, ...]
    std: tuple[float, ...]

    def apply(self, Y: Tensor) -> Tensor:
        return (Y - torch.tensor(self.mean, dtype=Y.dtype)) / torch.tensor(self.std, dtype=Y.dtype)

    def invert(self, Z: Tensor) -> Tensor:
        return Z * torch.tensor(self.std, dtype=Z.dtype) + torch.tensor(self.mean, dtype=Z.dtype)

    def to_dict(self) -> dict[str, list[float]]:
        return {"mean": list(self.mean), "std": list(self.std)}


def target_normalisation(stream: HoverPartsDataset) -> Normalisation:
    """Means and standard deviations of the targets over one pass of ``stream`` (float64 sums)."""
    n, s, ss = 0, None, None
    for batch in stream:
        y = batch[1].double()
        n += y.shape[0]
        s = y.sum(0) if s is None else s + y.sum(0)
        ss = (y * y).sum(0) if ss is None else ss + (y * y).sum(0)
    if not n:
        raise DatasetError(f"{stream.path}: the {SPLITS[stream.split]} split is empty")
    mean = s / n
    std = (ss / n - mean * mean).clamp_min(0).sqrt()
    return Normalisation(tuple(mean.tolist()), tuple(std.tolist()))
