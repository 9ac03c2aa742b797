"""Learned neural surrogates in torch: an MLP deep ensemble, and its gradient-enhanced
(Sobolev-loss) variant that also fits the dataset's autograd gradients.

Model. ``K`` independent MLPs ``u -> y`` (unit-cube inputs mapped to ``[-1, 1]``, SiLU
activations: smooth, so the Sobolev loss and gradient-based optimisers of the surrogate see
a continuous derivative), trained on standardised targets (``(y - mean) / std`` per column,
the normalisation stored with the model). The ensemble's mean is the prediction, the spread
of its members (standard deviation, ``correction=0``) the uncertainty (Lakshminarayanan et
al. 2017, without the adversarial term and with a squared-error loss).

Training. A seeded split holds ``val_fraction`` of the designs out for early stopping; each
member sees its own random mini-batches (AdamW, ``lr`` with a cosine decay to ``lr *
final_lr_factor`` over the planned steps, ``min(max_epochs * batches_per_epoch, max_steps)``);
the validation loss is checked every ``eval_every`` steps (default: once an epoch), each
member keeps its best parameters and stops after ``patience`` checks without improvement.
``max_seconds`` caps the wall time: after 50 steps the planned steps are cut to what fits in
90 % of it (so the learning-rate decay completes), and training stops at the cap in any case.
Everything random draws from ``config.seed``: the same seed gives the same model, bit for bit,
unless ``max_seconds`` is set (then the number of steps depends on the machine's speed).

Finish (``lbfgs_steps > 0``, default 100). After AdamW, the members (their best parameters)
are converted to float64 and trained further by full-batch L-BFGS (``torch.optim.LBFGS``,
strong-Wolfe line search, up to 20 iterations per step) on the value MSE alone, the mean
absolute validation error checked after every step (each member keeps its best parameters;
the finish ends after ``lbfgs_patience`` steps without improvement, after ``lbfgs_steps``
steps, or at the time cap). Why: mini-batch AdamW at batch 256 stalls at a gradient-noise
floor; measured on the hover data (one thread, Sobolev MLP, 3 x 128, one seed),
100 L-BFGS steps after 68 s of AdamW took the median test error at n = 10^4 from 0.52 % /
0.48 % (lift / power) to 0.23 % / 0.27 % (p95 1.9 % -> 1.0 %). Why the value loss alone: the
Sobolev loss is dominated by its gradient term (about 0.05 against a value MSE of 3e-4,
standardised), and L-BFGS on it lowered the gradient error while the value error doubled
(0.45 % -> 1.06 %). Why the mean absolute error and a long patience: the first steps trade
the bulk for the few largest errors (at n = 10^4 the test median rose from 0.53 % to 0.74 %
in 5 steps, fell back below the start by step 40 and reached 0.36 % at 60), and the validation
MSE, which those few errors dominate, rose while the median fell.
The training set is passed in chunks of ``LBFGS_CHUNK`` designs (gradients accumulated), so
memory stays bounded at any n. With ``max_seconds``, AdamW plans for half of it and the finish
stops at the cap.

Range check. After training, the members predict a fixed Sobol probe of ``RANGE_PROBE_N``
inputs over the whole box; ``fit_info["range_excess"]`` is, per member, how far the furthest
prediction lies outside the training targets' range, in units of that range, and a fit whose
excess exceeds ``RANGE_WARN`` warns. It needs no labels, only the box,
and it catches what no validation design sees: a spike between the training designs.
Measured (hover data, Sobolev MLP at n = 3,000 with a Huber delta of 1): predicted log(power / f^3) 15.7 standard units above the largest training value at a
few box designs (true power 0.1 mW, predicted 3.6 W; R^2 of power -354) while the median error
was 0.66 %; its excess is 2.2 ranges. With ``huber_delta = 0.1`` (n = 10^4): 0.03.

Sobolev loss (``SobolevMLPSurrogate``, Czarnecki et al. 2017): ``mean (y_hat - y)^2 +
grad_weight * mean rho(d y_hat/du - dy/du)`` in standardised units, ``rho`` a Huber loss (or
the square), the input gradient by
``torch.autograd.grad(create_graph=True)``; one step costs about three plain steps. The
validation loss is the value error alone.

Why a hand-written ``EnsembleLinear``: torch has no batched ``nn.Linear``; one ``baddbmm``
over ``K x in x out`` weights trains the ``K`` members in one pass instead of ``K`` Python
loops (``torch.func.stack_module_state`` + ``vmap`` would do the same with more machinery).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import torch
from torch import Tensor, nn

from wingbo.errors import ConfigError
from wingbo.surrogates.base import Prediction, Surrogate, SurrogateConfig, check_config_fields

__all__ = ["MLPConfig", "MLPSurrogate", "SobolevConfig", "SobolevMLPSurrogate", "EnsembleMLP"]

_ACTIVATIONS = {"silu": nn.SiLU, "tanh": nn.Tanh, "gelu": nn.GELU, "softplus": nn.Softplus}
#: designs per forward/backward pass of the L-BFGS finish (its loss is accumulated over chunks)
LBFGS_CHUNK = 65536
#: inputs of the range check (a Sobol set of the unit cube, seeded by the config's seed)
RANGE_PROBE_N = 16384
#: a fitted model whose range excess exceeds this (fractions of the training targets' range) warns
RANGE_WARN = 1.0
_DTYPES = {"float32": torch.float32, "float64": torch.float64}
#: ``SobolevConfig``'s defaults by the number of designs (``SobolevConfig`` docstring):
#: ``SOBOLEV_SIZED[n <= SOBOLEV_SMALL_N]`` = (hidden widths, gradient weight)
SOBOLEV_SMALL_N = 3000
SOBOLEV_SIZED = {True: ((256, 256, 256, 256), 3.0), False: ((128, 128, 128), 1.0)}


class EnsembleLinear(nn.Module):
    """``K`` independent affine maps: ``K x B x in`` -> ``K x B x out``."""

    def __init__(self, k: int, n_in: int, n_out: int, generator: torch.Generator, dtype: torch.dtype) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)  # nn.Linear's default (Kaiming uniform with a = sqrt(5))
        self.weight = nn.Parameter((torch.rand(k, n_in, n_out, generator=generator, dtype=torch.float64) * 2 - 1)
                                   .mul(bound).to(dtype))
        self.bias = nn.Parameter((torch.rand(k, 1, n_out, generator=generator, dtype=torch.float64) * 2 - 1)
                                 .mul(bound).to(dtype))

    def forward(self, x: Tensor) -> Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleMLP(nn.Module):
    """``K`` MLPs with hidden widths ``hidden``: ``K x B x d`` (unit cube) -> ``K x B x k``
    (standardised targets)."""

    def __init__(self, k: int, d: int, n_out: int, hidden: tuple[int, ...], activation: str,
                 generator: torch.Generator, dtype: torch.dtype) -> None:
        super().__init__()
        self.k, self.dim = k, d
        widths = (d,) + tuple(hidden) + (n_out,)
        layers: list[nn.Module] = []
        for i in range(len(widths) - 1):
            layers.append(EnsembleLinear(k, widths[i], widths[i + 1], generator, dtype))
            if i < len(widths) - 2:
                layers.append(_ACTIVATIONS[activation]())
        self.net = nn.Sequential(*layers)

    def forward(self, u: Tensor) -> Tensor:
        return self.net(2.0 * u - 1.0)


def _range_excess(net: EnsembleMLP, Y_train: Tensor, seed: int) -> list[float]:
    """Per member: how far its furthest prediction on a Sobol probe of the box lies outside the
    range of the standardised training targets ``Y_train`` (``n x k``), in units of that range
    (the largest over the outputs; 0 inside it)."""
    from wingbo.sampling import sobol  # lazily: scipy's qmc

    p = next(net.parameters())
    lo, hi = Y_train.min(0).values.to(p.device, p.dtype), Y_train.max(0).values.to(p.device, p.dtype)
    span = torch.where(hi > lo, hi - lo, torch.ones_like(hi))
    probe = sobol(RANGE_PROBE_N, net.dim, seed=seed).to(p.device, p.dtype)
    with torch.no_grad():
        z = net(probe.expand(net.k, -1, -1))  # K x P x k
        excess = ((z - hi).clamp(min=0) + (lo - z).clamp(min=0)) / span
    return excess.amax(dim=(1, 2)).double().cpu().tolist()


@dataclass(frozen=True)
class MLPConfig(SurrogateConfig):
    """Settings of ``MLPSurrogate`` (see the module docstring).

    hidden: hidden-layer widths; activation: ``silu``, ``tanh``, ``gelu`` or ``softplus``;
    ensemble: members ``K``; lr, weight_decay: AdamW's; final_lr_factor: the cosine decay's
    end; batch_size: designs per step and member; max_epochs, max_steps: the planned length;
    eval_every: steps between validation checks (None: once an epoch); patience: checks
    without improvement before a member stops; val_fraction: designs held out for early
    stopping (none below 10 designs); max_seconds: wall-time cap (None: none); dtype:
    training precision of the AdamW phase (``float32`` or ``float64``; predictions are
    float64); threads: torch threads while training (None: leave the global setting);
    lbfgs_steps: steps of the float64 L-BFGS finish on the value loss (0: none);
    lbfgs_patience: finish steps without a better validation loss before it ends.
    """

    #: whether ``hidden = None`` is allowed (then the model picks the widths by n at fit time)
    sized_by_n: ClassVar[bool] = False

    hidden: tuple[int, ...] | None = (128, 128, 128)
    activation: str = "silu"
    ensemble: int = 4
    lr: float = 3e-3
    weight_decay: float = 0.0
    final_lr_factor: float = 0.01
    batch_size: int = 256
    max_epochs: int = 3000
    max_steps: int = 30_000
    eval_every: int | None = None
    patience: int = 1000
    val_fraction: float = 0.1
    max_seconds: float | None = None
    dtype: str = "float32"
    threads: int | None = None
    lbfgs_steps: int = 100
    lbfgs_patience: int = 50

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (self.hidden is None and self.sized_by_n) and (
                not isinstance(self.hidden, tuple) or not self.hidden or not all(
                    isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in self.hidden)):
            none = " (or None: by n)" if self.sized_by_n else ""
            raise ConfigError(f"{type(self).__name__}.hidden must be a non-empty tuple of widths >= 1{none}, "
                              f"got {self.hidden!r}")
        if self.activation not in _ACTIVATIONS:
            raise ConfigError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {self.activation!r}")
        if self.dtype not in _DTYPES:
            raise ConfigError(f"dtype must be one of {sorted(_DTYPES)}, got {self.dtype!r}")
        check_config_fields(self, positive_ints=("ensemble", "batch_size", "max_epochs", "max_steps", "patience",
                                                 "lbfgs_patience"),
                            positive_floats=("lr", "final_lr_factor"), nonneg_floats=("weight_decay",))
        if isinstance(self.lbfgs_steps, bool) or not isinstance(self.lbfgs_steps, int) or self.lbfgs_steps < 0:
            raise ConfigError(f"{type(self).__name__}.lbfgs_steps must be an integer >= 0, got {self.lbfgs_steps!r}")
        if self.eval_every is not None:
            check_config_fields(self, positive_ints=("eval_every",))
        if self.max_seconds is not None:
            check_config_fields(self, positive_floats=("max_seconds",))
        if self.threads is not None:
            check_config_fields(self, positive_ints=("threads",))
        if not (isinstance(self.val_fraction, (int, float)) and 0 <= self.val_fraction < 1):
            raise ConfigError(f"val_fraction must be in [0, 1), got {self.val_fraction!r}")


class MLPSurrogate(Surrogate):
    """MLP deep ensemble (mean and spread), early stopping on a validation split."""

    name = "mlp"
    config_class = MLPConfig
    has_std = True
    cuda = True
    max_n = None

    # ------------------------------------------------------------------ fitting
    def _loss(self, net: EnsembleMLP, xb: Tensor, yb: Tensor, gb: Tensor | None) -> Tensor:
        """Summed over members (they share no parameters, so each gets its own gradient)."""
        return ((net(xb) - yb) ** 2).mean(dim=(1, 2)).sum()

    def _sized(self, n: int) -> None:
        """Settle the settings that may depend on the number of designs ``n`` (``hidden``)."""
        self._hidden = self.config.hidden

    def _fit(self, X: Tensor, Y: Tensor, dY: Tensor | None) -> None:
        c = self.config
        self._sized(X.shape[0])
        dev, dt = self.device, _DTYPES[c.dtype]
        threads_before = torch.get_num_threads()
        if c.threads is not None:
            torch.set_num_threads(c.threads)
        try:
            self._train(X, Y, dY, dev, dt)
        finally:
            torch.set_num_threads(threads_before)

    def _train(self, X: Tensor, Y: Tensor, dY: Tensor | None, dev: torch.device, dt: torch.dtype) -> None:
        c = self.config
        g = torch.Generator().manual_seed(int(c.seed))
        n, d = X.shape
        k = Y.shape[1]
        perm = torch.randperm(n, generator=g)
        n_val = int(round(c.val_fraction * n)) if n >= 10 else 0
        val_idx, tr_idx = perm[:n_val], perm[n_val:]
        y_mean = Y[tr_idx].double().mean(0)
        y_std = Y[tr_idx].double().std(0, correction=0) if tr_idx.numel() > 1 else torch.ones(k, dtype=torch.float64)
        y_std = torch.where(y_std > 0, y_std, torch.ones_like(y_std))
        self._y_mean, self._y_std = y_mean, y_std
        Xs = X.to(dev, dt)
        Y_standard = ((Y.double() - y_mean) / y_std).to(dev)  # float64: the finish trains on it
        Ys = Y_standard.to(dt)
        Gs = (dY.double() / y_std[None, :, None]).to(dev, dt) if dY is not None else None
        net = EnsembleMLP(c.ensemble, d, k, self._hidden, c.activation, g, dt).to(dev)
        opt = torch.optim.AdamW(net.parameters(), lr=c.lr, weight_decay=c.weight_decay)
        n_tr = tr_idx.numel()
        bs = min(c.batch_size, n_tr)
        per_epoch = max(1, n_tr // bs)
        planned = min(c.max_epochs * per_epoch, c.max_steps)
        eval_every = c.eval_every or per_epoch
        lr_end = c.lr * c.final_lr_factor
        K = c.ensemble
        tr_dev = tr_idx.to(dev)
        Xv, Yv = Xs[val_idx.to(dev)], Ys[val_idx.to(dev)]
        best = [p.detach().clone() for p in net.parameters()]
        best_loss = torch.full((K,), math.inf, dtype=torch.float64)
        since = torch.zeros(K, dtype=torch.long)
        active = torch.ones(K, dtype=torch.bool)
        t0 = time.perf_counter()
        # with a finish, AdamW plans for half the time cap (the finish runs until the cap)
        adam_cap = None if c.max_seconds is None else (0.5 * c.max_seconds if c.lbfgs_steps else c.max_seconds)
        order = torch.stack([torch.randperm(n_tr, generator=g) for _ in range(K)]).to(dev)  # K x n_tr
        pos, step, stop_reason = 0, 0, "planned steps done"
        while step < planned:
            if pos + bs > n_tr:
                order = torch.stack([torch.randperm(n_tr, generator=g) for _ in range(K)]).to(dev)
                pos = 0
            idx = tr_dev[order[:, pos:pos + bs]]  # K x bs
            pos += bs
            for group in opt.param_groups:
                group["lr"] = lr_end + 0.5 * (c.lr - lr_end) * (1 + math.cos(math.pi * step / planned))
            loss = self._loss(net, Xs[idx], Ys[idx], None if Gs is None else Gs[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()  # a stopped member trains on, but its best parameters are what it keeps
            step += 1
            if adam_cap is not None and step == 50:
                # re-plan within the time cap, so that the cosine decay completes (a schedule cut
                # off at a high learning rate leaves a much worse model)
                rate = step / max(time.perf_counter() - t0, 1e-9)
                planned = max(step + 1, min(planned, int(0.9 * rate * adam_cap)))
            last = step == planned
            if n_val and (step % eval_every == 0 or last):
                with torch.no_grad():
                    vl = ((net(Xv.expand(K, -1, -1)) - Yv) ** 2).mean(dim=(1, 2)).double().cpu()
                better = (vl < best_loss) & active
                if bool(better.any()):
                    mask = better.to(dev)
                    for b, p in zip(best, net.parameters()):
                        b[mask] = p.detach()[mask]
                    best_loss = torch.where(better, vl, best_loss)
                since = torch.where(better, torch.zeros_like(since), since + 1)
                active = active & (since < c.patience)
                if not bool(active.any()):
                    stop_reason = "early stopping (every member)"
                    break
            if adam_cap is not None and time.perf_counter() - t0 > adam_cap:
                stop_reason = "max_seconds"
                break
        if n_val:
            with torch.no_grad():
                for b, p in zip(best, net.parameters()):
                    p.copy_(b)
        else:
            best_loss = torch.full((K,), math.nan, dtype=torch.float64)
        adam_seconds = time.perf_counter() - t0
        self._info = {"steps": step, "planned_steps": planned, "epochs": step / per_epoch, "batch_size": bs,
                      "n_train": n_tr, "n_val": n_val, "stop_reason": stop_reason,
                      "val_mse_standardised": best_loss.tolist(), "adam_seconds": adam_seconds,
                      "design_passes": step * bs / n_tr if n_tr else 0.0, **self._sized_info()}
        if c.lbfgs_steps:
            net = net.to(torch.float64)
            X64, val_dev = X.to(dev, torch.float64), val_idx.to(dev)
            cap = None if c.max_seconds is None else max(0.0, c.max_seconds - adam_seconds)
            self._info.update(self._lbfgs_finish(net, X64[tr_dev], Y_standard[tr_dev], X64[val_dev],
                                                 Y_standard[val_dev], cap))
        self._info["train_seconds"] = time.perf_counter() - t0
        self._info["range_excess"] = _range_excess(net, Y_standard[tr_dev], int(c.seed))
        worst = max(self._info["range_excess"])
        if worst > RANGE_WARN:
            warnings.warn(f"{self.name}: on {RANGE_PROBE_N} box inputs a prediction lies {worst:.2g} x the training "
                          f"targets' range outside that range: a spike between the training designs, or an extrapolation "
                          f"to check (fit_info 'range_excess')", stacklevel=2)
        self._net = net.eval()
        self._pred_net: EnsembleMLP | None = None

    def _lbfgs_finish(self, net: EnsembleMLP, Xt: Tensor, Yt: Tensor, Xv: Tensor, Yv: Tensor,
                      max_seconds: float | None) -> dict[str, Any]:
        """The float64 L-BFGS finish on the value loss (module docstring), in place on ``net``
        (float64): training designs ``Xt`` ``n x d``, standardised targets ``Yt`` ``n x k``;
        validation ``Xv``, ``Yv`` (may be empty: then no early stopping). Returns its fit info."""
        c = self.config
        K, n = c.ensemble, Xt.shape[0]
        params = list(net.parameters())
        opt = torch.optim.LBFGS(params, lr=1.0, max_iter=20, history_size=50, line_search_fn="strong_wolfe",
                                tolerance_grad=1e-12, tolerance_change=1e-15)

        def closure() -> Tensor:
            opt.zero_grad(set_to_none=True)
            total = torch.zeros((), dtype=torch.float64, device=Xt.device)
            for lo in range(0, n, LBFGS_CHUNK):
                xb, yb = Xt[lo:lo + LBFGS_CHUNK], Yt[lo:lo + LBFGS_CHUNK]
                part = ((net(xb.expand(K, -1, -1)) - yb) ** 2).mean(dim=(1, 2)).sum() * (xb.shape[0] / n)
                part.backward()
                total = total + part.detach()
            return total

        def val_loss() -> Tensor:  # the mean absolute error (see the module docstring: why not the MSE)
            with torch.no_grad():
                return (net(Xv.expand(K, -1, -1)) - Yv).abs().mean(dim=(1, 2)).cpu()

        has_val = Xv.shape[0] > 0
        best = [p.detach().clone() for p in params]
        best_loss = val_loss() if has_val else torch.full((K,), math.nan, dtype=torch.float64)
        start_mae = best_loss.clone()
        since, t0, steps, reason = 0, time.perf_counter(), 0, "lbfgs_steps done"
        while steps < c.lbfgs_steps:
            if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
                reason = "max_seconds"
                break
            loss = opt.step(closure)
            steps += 1
            if not torch.isfinite(loss):
                reason = "non-finite loss"  # the best parameters are restored below
                break
            if has_val:
                vl = val_loss()
                better = vl < best_loss
                if bool(better.any()):
                    mask = better.to(Xt.device)
                    for b, p in zip(best, params):
                        b[mask] = p.detach()[mask]
                    best_loss = torch.where(better, vl, best_loss)
                    since = 0
                else:
                    since += 1
                if since >= c.lbfgs_patience:
                    reason = "early stopping"
                    break
        if has_val or reason == "non-finite loss":
            with torch.no_grad():
                for b, p in zip(best, params):
                    p.copy_(b)
        val_mse = self._info["val_mse_standardised"]  # the AdamW phase's, without a validation split
        if has_val:
            with torch.no_grad():
                val_mse = ((net(Xv.expand(K, -1, -1)) - Yv) ** 2).mean(dim=(1, 2)).cpu().tolist()
        return {"lbfgs_steps": steps, "lbfgs_stop_reason": reason, "lbfgs_seconds": time.perf_counter() - t0,
                "lbfgs_start_val_mae_standardised": start_mae.tolist() if has_val else None,
                "lbfgs_val_mae_standardised": best_loss.tolist() if has_val else None,
                "adam_val_mse_standardised": self._info["val_mse_standardised"],
                "val_mse_standardised": val_mse}

    def _fit_info(self) -> dict[str, Any]:
        return dict(self._info)

    # ------------------------------------------------------------------ prediction
    def _predict_net(self) -> EnsembleMLP:
        """The trained members in float64 (on the training device): predictions are a smooth
        float64 function of the inputs (the weights themselves keep the training precision)."""
        if self._pred_net is None:
            import copy

            self._pred_net = copy.deepcopy(self._net).to(torch.float64).eval()
            for p in self._pred_net.parameters():
                p.requires_grad_(False)
        return self._pred_net

    def _predict(self, X: Tensor) -> Prediction:
        net = self._predict_net()
        dev = next(net.parameters()).device
        out_dev = X.device
        means, stds = [], []
        chunk = 65536
        for lo in range(0, X.shape[0], chunk):
            xb = X[lo:lo + chunk].to(dev, torch.float64)
            z = net(xb.expand(self.config.ensemble, -1, -1))  # K x q x k, standardised
            mean = z.mean(0) * self._y_std.to(dev) + self._y_mean.to(dev)
            std = z.std(0, correction=0) * self._y_std.to(dev) if self.config.ensemble > 1 else torch.zeros_like(mean)
            means.append(mean.to(out_dev))
            stds.append(std.to(out_dev))
        return Prediction(torch.cat(means), torch.cat(stds))

    # ------------------------------------------------------------------ state
    def _sized_info(self) -> dict[str, Any]:
        """The settings ``_sized`` settled (fit info and model state)."""
        return {"hidden": list(self._hidden)}

    def _load_sized(self, state: Mapping[str, Any]) -> None:
        """``_sized``'s settings from a model state (``hidden``; files written before they were
        stored have the config's)."""
        self._hidden = tuple(state.get("hidden") or self.config.hidden)

    def _model_state(self) -> dict[str, Any]:
        return {"net": {k: v.detach().cpu() for k, v in self._net.state_dict().items()}, "y_mean": self._y_mean,
                "y_std": self._y_std, "info": self._info, **self._sized_info()}

    def _load_model_state(self, state: Mapping[str, Any]) -> None:
        c = self.config
        self._load_sized(state)
        net = EnsembleMLP(c.ensemble, self.dim, self.n_outputs, self._hidden, c.activation, torch.Generator(),
                          torch.float64 if c.lbfgs_steps else _DTYPES[c.dtype])  # the finish trains in float64
        net.load_state_dict(state["net"])
        self._net = net.to(self.device).eval()
        self._y_mean, self._y_std = state["y_mean"], state["y_std"]
        self._info = dict(state.get("info") or {})
        self._pred_net = None


@dataclass(frozen=True)
class SobolevConfig(MLPConfig):
    """``MLPConfig`` plus the gradient term of the Sobolev loss: ``grad_weight``, and
    ``grad_loss`` ``"huber"`` (default: twice the Huber loss with ``huber_delta``, standardised
    units) or ``"mse"``. Why Huber: the hover data's gradients have heavy tails (near f = 0 the
    scaled targets' frequency derivative reaches 10^3 standard deviations per unit, at the
    99.9th percentile ~70), and a squared gradient error lets those few designs dominate the fit:
    with ``"mse"`` the n = 10,000 model was worse than the n = 300 one. Why ``huber_delta = 0.1``:
    beyond delta the loss is linear, and with delta = 1 the few designs at f -> 0
    (a training gradient of 976 standard units per unit at f = 0.004 Hz) still pulled the
    network into spikes between the designs: at n = 3,000, a predicted power 3.6 W for a true
    0.1 mW, R^2 of power -354 and a median error of 0.66 %. Measured (one seed, one thread,
    400 s): median lift / power error 0.12 % / 0.14 % at n = 3,000 and 0.10 % / 0.13 %
    at 10^4 with delta = 0.1, against 0.32 % / 0.38 % and 0.20 % / 0.24 % with delta = 1.
    Excluding the gradients above 30 standard units instead gave 0.17 % / 0.18 % at 3,000.

    ``hidden = None`` and ``grad_weight = None`` (the defaults) are chosen by the number of
    designs ``n`` given to ``fit``: for ``n <= SOBOLEV_SMALL_N`` 4 x 256 and a gradient weight of 3,
    above it 3 x 128 and 1 (``SOBOLEV_SIZED``). An explicit value is used at every n. Why:
    measured (hover data, one network, one thread, 400 s, the box test set, median
    lift / power error), 4 x 256 with weight 3 against 3 x 128 with weight 1: n = 100 1.20 / 1.31 %
    against 1.49 / 1.50 %, 300 0.51 / 0.52 % against 0.78 / 0.84 %, 1,000 0.191 / 0.219 % against
    0.44 / 0.47 %, 3,000 0.103 / 0.130 % against 0.11 / 0.14 %, but at 10^4 0.144 / 0.162 %
    against 0.100 / 0.126 %: the larger network there is compute-bound within the time cap
    (11,757 AdamW steps, 37 of 100 L-BFGS steps). The weight alone (3, 10 or 30 at 3 x 128)
    helped at 1,000 only.
    """

    sized_by_n: ClassVar[bool] = True

    hidden: tuple[int, ...] | None = None
    grad_weight: float | None = None
    grad_loss: str = "huber"
    huber_delta: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        check_config_fields(self, positive_floats=("huber_delta",) + (() if self.grad_weight is None else
                                                                       ("grad_weight",)))
        if self.grad_loss not in ("huber", "mse"):
            raise ConfigError(f"SobolevConfig.grad_loss must be 'huber' or 'mse', got {self.grad_loss!r}")


class SobolevMLPSurrogate(MLPSurrogate):
    """Gradient-enhanced MLP ensemble: fitted on values and on ``dY`` (``n x k x d``)."""

    name = "mlp-sobolev"
    config_class = SobolevConfig
    uses_gradients = True

    def _sized(self, n: int) -> None:
        hidden, weight = SOBOLEV_SIZED[n <= SOBOLEV_SMALL_N]
        c = self.config
        self._hidden = hidden if c.hidden is None else c.hidden
        self._grad_weight = weight if c.grad_weight is None else float(c.grad_weight)

    def _sized_info(self) -> dict[str, Any]:
        return {**super()._sized_info(), "grad_weight": self._grad_weight}

    def _load_sized(self, state: Mapping[str, Any]) -> None:
        super()._load_sized(state)  # files from before the size rule have both in their config
        self._grad_weight = float(state.get("grad_weight", self.config.grad_weight))

    def _loss(self, net: EnsembleMLP, xb: Tensor, yb: Tensor, gb: Tensor | None) -> Tensor:
        xb = xb.detach().requires_grad_(True)
        pred = net(xb)  # K x B x k
        grads = torch.stack([torch.autograd.grad(pred[..., j].sum(), xb, create_graph=True)[0]
                             for j in range(pred.shape[-1])], dim=2)  # K x B x k x d
        value = ((pred - yb) ** 2).mean(dim=(1, 2))
        if self.config.grad_loss == "huber":  # 2 x Huber: the squared error below delta, linear above
            grad = 2.0 * torch.nn.functional.huber_loss(grads, gb, reduction="none",
                                                        delta=self.config.huber_delta).mean(dim=(1, 2, 3))
        else:
            grad = ((grads - gb) ** 2).mean(dim=(1, 2, 3))
        return (value + self._grad_weight * grad).sum()
