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
final_lr_factor`` over the planned steps); the validation loss is checked every ``eval_every``
steps (default: once an epoch), each member keeps its best parameters and stops after
``patience`` checks without improvement. Torch runs on ``threads`` (default 1) threads while
training: small networks gain nothing from a second thread, and two threads on two busy cores
spin against each other (3-10 x slower per step; docs/surrogates.md).

Time budget. Every fit plans its whole schedule for a budget (``max_seconds``; None, the
default: ``BUDGET_RULE``, 170 s at n = 3,000 and 520 s at 10^4, recorded in the model card as
``fit_info["budget_seconds"]`` and ``["budget_rule"]``; inf: no budget, the step plan
``min(max_epochs * batches_per_epoch, max_steps)`` alone). Measure, then plan
(``plan_schedule``): the first ``CALIBRATION_STEPS`` AdamW steps are timed, with one validation
pass and one float64 full-batch pass of the finish's loss; of the time left within
``PLAN_MARGIN`` of the budget the finish gets ``FINISH_SHARE`` when that holds at least
``MIN_FINISH_STEPS`` of its steps (else none: AdamW gets the time), and AdamW as many steps as
fit in the rest (never more than the step plan), so that its learning-rate decay completes.
Where the widths are the model's choice (``hidden = None``) and the plan affords fewer than
``MIN_EPOCHS`` epochs, the next smaller of ``PLAN_WIDTHS`` is planned instead. Every
``REPLAN_EVERY`` steps the schedule's length is planned again from the rate measured so far
(a machine that slows down still completes the decay), and the fit stops at the budget in any
case (the finish checks it at every function evaluation). ``fit_info["plan"]`` records the
plan (``TrainingPlan``). ``budget_clock = "cpu"`` counts the process's CPU time instead of wall
time: a fit then does the same work however busy the machine is (a one-thread fit's wall time
on a quiet machine is about its CPU time).
Why a planned budget: with the step plan alone (30,000 steps of an ensemble of 4 on two
threads) a Sobolev fit at n = 3,000 ran for more than 53 minutes; cutting that plan at a
150 s cap stopped AdamW at a high learning rate after a few hundred steps (5 % median error).
Everything random draws from ``config.seed``: the same seed gives the same model, bit for bit,
without a budget (``max_seconds = inf``); with one, the number of steps depends on the
machine's speed (the plan in the card says how many were made).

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
memory stays bounded at any n. The finish runs within the plan's ``finish_seconds``.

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

import dataclasses
import math
import sys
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
#: the clocks a budget may count (``budget_clock``): wall time, or this process's CPU time
_CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
#: ``SobolevConfig``'s defaults by the number of designs (``SobolevConfig`` docstring):
#: ``SOBOLEV_SIZED[n <= SOBOLEV_SMALL_N]`` = (hidden widths, gradient weight)
SOBOLEV_SMALL_N = 3000
SOBOLEV_SIZED = {True: ((256, 256, 256, 256), 3.0), False: ((128, 128, 128), 1.0)}
#: the plain MLP's widths for ``hidden = None`` (the plan's first candidate)
MLP_HIDDEN = (128, 128, 128)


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


#: the default time budget of a fit (``max_seconds = None``): ``BUDGET_BASE_S + BUDGET_PER_DESIGN_S n``
#: seconds for ``n`` designs, at most ``BUDGET_MAX_S`` (module docstring: why these)
BUDGET_BASE_S, BUDGET_PER_DESIGN_S, BUDGET_MAX_S = 20.0, 0.05, 3600.0
BUDGET_RULE = f"min({BUDGET_MAX_S:g}, {BUDGET_BASE_S:g} + {BUDGET_PER_DESIGN_S:g} n) s"
#: training steps timed before the plan is made (the first ``CALIBRATION_WARMUP`` are not timed)
CALIBRATION_STEPS, CALIBRATION_WARMUP = 20, 4
#: the share of the time left after calibration that the finish is planned for; the share of
#: the budget a plan fills (the rest absorbs a slower machine, the range check and saving)
FINISH_SHARE, PLAN_MARGIN = 0.5, 0.9
#: the finish is planned only where its share holds this many L-BFGS steps (it needs about 40
#: to pay off: a shorter finish ends worse than AdamW alone, docs/surrogates.md); a step is
#: costed as ``LBFGS_EVALS_PER_STEP`` loss passes
MIN_FINISH_STEPS, LBFGS_EVALS_PER_STEP = 40, 22
#: with fewer planned epochs than this, the plan tries the next smaller width (``hidden = None``)
MIN_EPOCHS = 100
#: AdamW steps between re-plans of the schedule's length from the measured rate (with a budget)
REPLAN_EVERY = 50
#: the smaller widths a plan may fall back to
PLAN_WIDTHS = ((128, 128, 128), (64, 64, 64))


def budget_seconds(max_seconds: float | None, n: int) -> float | None:
    """The time budget of a fit on ``n`` designs [s]: ``max_seconds``, or the default rule
    (``BUDGET_RULE``) where it is None; None (no budget: the step plan alone) where it is inf."""
    if max_seconds is None:
        return min(BUDGET_MAX_S, BUDGET_BASE_S + BUDGET_PER_DESIGN_S * n)
    return None if math.isinf(max_seconds) else float(max_seconds)


@dataclass(frozen=True)
class TrainingPlan:
    """A fit's schedule: ``adam_steps`` AdamW steps in all (the cosine decay spans them), then
    the finish: at most ``lbfgs_steps`` L-BFGS steps within ``finish_seconds``; AdamW's time
    cap ``adam_seconds`` (the time left less the finish's share: re-plans keep the steps within
    it); the estimated cost of a finish step ``lbfgs_step_seconds``; the measured cost it was made from (``adam_step_seconds`` per step, validation included), the seconds
    ``spent`` before it (calibration), and ``estimated_seconds`` for the whole fit, within
    ``budget_seconds``. Without a budget (None) the step plan alone counts and the time
    fields are None."""

    budget_seconds: float | None
    adam_steps: int
    lbfgs_steps: int
    adam_step_seconds: float | None
    adam_seconds: float | None
    finish_seconds: float | None
    lbfgs_step_seconds: float | None
    spent_seconds: float | None
    estimated_seconds: float | None
    steps_per_epoch: int

    @property
    def epochs(self) -> float:
        return self.adam_steps / self.steps_per_epoch

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "epochs": self.epochs}


def plan_schedule(budget: float | None, spent: float, done_steps: int, step_seconds: float, step_plan: int,
                  lbfgs_steps: int, steps_per_epoch: int, lbfgs_step_seconds: float | None = None,
                  finish_share: float = FINISH_SHARE, margin: float = PLAN_MARGIN) -> TrainingPlan:
    """Plan a fit within ``budget`` seconds (None: the step plan alone), ``spent`` of them gone
    and ``done_steps`` AdamW steps made at ``step_seconds`` each: of what is left within
    ``margin`` of the budget, the finish (where ``lbfgs_steps > 0``) gets ``finish_share`` and
    AdamW as many steps as fit in the rest, never more than ``step_plan`` (``max_epochs``,
    ``max_steps``; time AdamW does not need goes to the finish). Where the finish's share holds
    fewer than ``MIN_FINISH_STEPS`` steps of ``lbfgs_step_seconds`` (an estimate; None: not
    known), there is no finish and AdamW gets its time. The cap itself is enforced while
    training."""
    if budget is None:
        return TrainingPlan(None, step_plan, lbfgs_steps, None, None, None, None, None, None, steps_per_epoch)
    left = max(0.0, margin * budget - spent)
    finish = finish_share * left if lbfgs_steps else 0.0
    if lbfgs_steps and lbfgs_step_seconds is not None and \
            finish < min(MIN_FINISH_STEPS, lbfgs_steps) * lbfgs_step_seconds:
        lbfgs_steps, finish = 0, 0.0  # too few finish steps to pay off: AdamW gets the time
    adam_seconds = left - finish
    fits = step_plan - done_steps if step_seconds <= 0 else int(adam_seconds // step_seconds)
    adam = done_steps + max(0, min(step_plan - done_steps, fits))
    if lbfgs_steps:  # the time AdamW's step plan leaves goes to the finish
        finish = left - (adam - done_steps) * step_seconds
    return TrainingPlan(float(budget), adam, lbfgs_steps, step_seconds, adam_seconds, finish, lbfgs_step_seconds,
                        spent, spent + (adam - done_steps) * step_seconds + finish, steps_per_epoch)


class _TimeUp(Exception):
    """Raised inside the finish's closure when the budget is spent."""


class _AdamState:
    """Each member's shuffled pass over the ``n`` training rows (positions into them), from a
    seeded generator; ``step`` counts the steps made."""

    def __init__(self, generator: torch.Generator, n: int, k: int, device: torch.device) -> None:
        self.g, self.n, self.k, self.device = generator, n, k, device
        self.pos, self.step = n, 0
        self.order: Tensor | None = None

    def next_batch(self, bs: int) -> Tensor:
        if self.order is None or self.pos + bs > self.n:
            self.order = torch.stack([torch.randperm(self.n, generator=self.g) for _ in range(self.k)]).to(self.device)
            self.pos = 0
        out = self.order[:, self.pos:self.pos + bs]
        self.pos += bs
        return out


def _pass_seconds(net: EnsembleMLP, Xt: Tensor, Yt: Tensor, clock=time.perf_counter) -> float:
    """Seconds of one float64 value-loss pass (forward and backward, chunked as the finish's
    closure) of a copy of ``net`` over ``Xt`` (``n x d``), ``Yt`` (``n x k``)."""
    import copy

    probe = copy.deepcopy(net).to(torch.float64)
    t = clock()
    n = Xt.shape[0]
    for lo in range(0, n, LBFGS_CHUNK):
        xb, yb = Xt[lo:lo + LBFGS_CHUNK], Yt[lo:lo + LBFGS_CHUNK]
        ((probe(xb.expand(probe.k, -1, -1)) - yb) ** 2).mean().backward()
    return clock() - t


class _Progress:
    """The fit's progress on stderr (tqdm): AdamW steps with the epoch, the validation error
    (median absolute error of each output in the targets' units: for the hover surrogate's
    log targets, about the median relative error) and the time left; then the finish."""

    def __init__(self, enabled: bool, name: str, n_train: int, n_val: int) -> None:
        self.enabled, self.name, self.n_train, self.n_val = enabled, name, n_train, n_val
        self.bar = None

    @staticmethod
    def _err(err: list[float] | None) -> str:
        return "" if not err else "val |err| " + " / ".join(f"{e:.2e}" for e in err)

    def start_adam(self, total: int, done: int, per_epoch: int, budget: float | None, t0: float) -> None:
        if not self.enabled:
            return
        from tqdm.auto import tqdm

        self.per_epoch, self.total = per_epoch, total
        budget_txt = "no time budget" if budget is None else f"budget {budget:.0f} s"
        self.bar = tqdm(total=total, initial=done, unit="step", desc=f"{self.name} AdamW", dynamic_ncols=True,
                        file=sys.stderr, mininterval=0.5, postfix=budget_txt)

    def adam(self, step: int, err: list[float] | None, close: bool = False) -> None:
        if self.bar is None:
            return
        self.bar.update(step - self.bar.n)
        if err is not None or close:
            self.bar.set_postfix_str(f"epoch {step // self.per_epoch}/{self.total // self.per_epoch} {self._err(err)}",
                                     refresh=False)
        if close:
            self.bar.close()
            self.bar = None

    def replan(self, total: int) -> None:
        if self.bar is not None and total != self.bar.total:
            self.total = total
            self.bar.total = total
            self.bar.refresh()

    def start_finish(self, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, unit="step", desc=f"{self.name} L-BFGS", dynamic_ncols=True, file=sys.stderr,
                        mininterval=0.5)

    def finish(self, step: int, err: list[float] | None, close: bool = False) -> None:
        if self.bar is None:
            return
        self.bar.update(step - self.bar.n)
        if err is not None:
            self.bar.set_postfix_str(self._err(err), refresh=False)
        if close:
            self.bar.close()
            self.bar = None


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
    stopping (none below 10 designs); max_seconds: the fit's time budget, which plans the
    schedule (None: ``BUDGET_RULE`` by n; inf: no budget; module docstring); budget_clock:
    ``wall`` or ``cpu`` (the process's CPU time); dtype: training precision of the AdamW phase
    (``float32`` or ``float64``; predictions are float64); threads: torch threads while
    training (None: leave the global setting); lbfgs_steps: at most this many steps of the
    float64 L-BFGS finish on the value loss (0: none); lbfgs_patience: finish steps without a
    better validation loss before it ends. ``hidden = None``: 3 x 128 (``MLP_HIDDEN``), or a
    smaller width where the budget affords fewer than ``MIN_EPOCHS`` epochs. ``ensemble`` is 1
    by default (the accuracy a budget buys; the spread, and so ``std``, needs 2 or more: with 1
    the predicted std is 0).
    """

    #: whether ``hidden = None`` is allowed (then the model picks the widths by n at fit time)
    sized_by_n: ClassVar[bool] = True

    hidden: tuple[int, ...] | None = None
    activation: str = "silu"
    ensemble: int = 1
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
    threads: int | None = 1
    lbfgs_steps: int = 100
    lbfgs_patience: int = 50
    budget_clock: str = "wall"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.budget_clock not in _CLOCKS:
            raise ConfigError(f"{type(self).__name__}.budget_clock must be one of {sorted(_CLOCKS)}, "
                              f"got {self.budget_clock!r}")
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
        if self.max_seconds is not None and (isinstance(self.max_seconds, bool) or not isinstance(
                self.max_seconds, (int, float)) or not self.max_seconds > 0):
            raise ConfigError(f"{type(self).__name__}.max_seconds must be a number > 0 (inf: no time budget; "
                              f"None: the default budget by n), got {self.max_seconds!r}")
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
        """Settle the settings that may depend on the number of designs ``n`` (``hidden``: the
        plan's first candidate width)."""
        self._hidden = MLP_HIDDEN if self.config.hidden is None else self.config.hidden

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
        clock = _CLOCKS[c.budget_clock]
        t0 = clock()
        budget = budget_seconds(c.max_seconds, n)
        perm = torch.randperm(n, generator=g)
        n_val = int(round(c.val_fraction * n)) if n >= 10 else 0
        val_idx, tr_idx = perm[:n_val], perm[n_val:]
        self.validation_indices = val_idx.clone()
        y_mean = Y[tr_idx].double().mean(0)
        y_std = Y[tr_idx].double().std(0, correction=0) if tr_idx.numel() > 1 else torch.ones(k, dtype=torch.float64)
        y_std = torch.where(y_std > 0, y_std, torch.ones_like(y_std))
        self._y_mean, self._y_std = y_mean, y_std
        Xs = X.to(dev, dt)
        Y_standard = ((Y.double() - y_mean) / y_std).to(dev)  # float64: the finish trains on it
        Ys = Y_standard.to(dt)
        Gs = (dY.double() / y_std[None, :, None]).to(dev, dt) if dY is not None else None
        n_tr = tr_idx.numel()
        bs = min(c.batch_size, n_tr)
        per_epoch = max(1, n_tr // bs)
        step_plan = min(c.max_epochs * per_epoch, c.max_steps)
        eval_every = c.eval_every or per_epoch
        lr_end = c.lr * c.final_lr_factor
        K = c.ensemble
        tr_dev = tr_idx.to(dev)
        Xv, Yv = Xs[val_idx.to(dev)], Ys[val_idx.to(dev)]
        y_std_dev = y_std.to(dev, dt)
        X64 = X.to(dev, torch.float64)
        candidates = self._widths()
        progress = _Progress(self.progress, self.name, n_tr, n_val)
        for i_width, hidden in enumerate(candidates):
            # a smaller candidate (the plan's fallback) starts from a generator of its own, seeded
            gw = torch.Generator().manual_seed(int(c.seed) + 7919 * (i_width + 1))
            net = EnsembleMLP(K, d, k, hidden, c.activation, gw if i_width else g, dt).to(dev)
            opt = torch.optim.AdamW(net.parameters(), lr=c.lr, weight_decay=c.weight_decay)
            order_gen = torch.Generator().manual_seed(int(c.seed) + 1)
            state = _AdamState(order_gen, n_tr, K, dev)
            if budget is None:
                plan = plan_schedule(None, 0.0, 0, 0.0, step_plan, c.lbfgs_steps, per_epoch)
                break
            # calibration: the first steps are training steps at the schedule's initial rate, timed
            # after a warm-up, plus one validation pass and one float64 full-batch pass of the finish
            n_cal = min(CALIBRATION_STEPS, step_plan)
            t_cal = clock()
            for s in range(n_cal):
                if s == CALIBRATION_WARMUP:
                    t_cal = clock()
                self._adam_step(net, opt, state, tr_dev, bs, Xs, Ys, Gs, c.lr)
            step_s = (clock() - t_cal) / max(1, n_cal - min(CALIBRATION_WARMUP, n_cal - 1))
            t_ev = clock()
            if n_val:
                with torch.no_grad():
                    net(Xv.expand(K, -1, -1))
            eval_s = clock() - t_ev
            lbfgs_step_s = None
            if c.lbfgs_steps:
                lbfgs_step_s = LBFGS_EVALS_PER_STEP * _pass_seconds(net, X64[tr_dev], Y_standard[tr_dev], clock) + eval_s
            plan = plan_schedule(budget, clock() - t0, n_cal, step_s + eval_s / eval_every, step_plan,
                                 c.lbfgs_steps, per_epoch, lbfgs_step_s)
            if plan.epochs >= MIN_EPOCHS or i_width == len(candidates) - 1 or plan.adam_steps >= step_plan:
                break
        self._hidden = tuple(hidden)
        planned = plan.adam_steps
        best = [p.detach().clone() for p in net.parameters()]
        best_loss = torch.full((K,), math.inf, dtype=torch.float64)
        since = torch.zeros(K, dtype=torch.long)
        active = torch.ones(K, dtype=torch.bool)
        t_adam = clock()
        adam_cap = None if budget is None else plan.adam_seconds - (t_adam - t0 - plan.spent_seconds)
        step, stop_reason, val_err = state.step, "planned steps done", None
        done_at_start, replans = step, 0
        progress.start_adam(planned, step, per_epoch, budget, t0)
        while step < planned:
            lr = lr_end + 0.5 * (c.lr - lr_end) * (1 + math.cos(math.pi * step / planned))
            self._adam_step(net, opt, state, tr_dev, bs, Xs, Ys, Gs, lr)
            step = state.step  # a stopped member trains on, but its best parameters are what it keeps
            last = step == planned
            if n_val and (step % eval_every == 0 or last):
                with torch.no_grad():
                    z = net(Xv.expand(K, -1, -1))
                    vl = ((z - Yv) ** 2).mean(dim=(1, 2)).double().cpu()
                    val_err = ((z.mean(0) - Yv).abs() * y_std_dev).median(dim=0).values.double().cpu().tolist()
                better = (vl < best_loss) & active
                if bool(better.any()):
                    mask = better.to(dev)
                    for b, p in zip(best, net.parameters()):
                        b[mask] = p.detach()[mask]
                    best_loss = torch.where(better, vl, best_loss)
                since = torch.where(better, torch.zeros_like(since), since + 1)
                active = active & (since < c.patience)
                progress.adam(step, val_err)
                if not bool(active.any()):
                    stop_reason = "early stopping (every member)"
                    break
            elif step % 10 == 0:
                progress.adam(step, None)
            if adam_cap is not None:
                spent = clock() - t_adam
                if spent > adam_cap:
                    stop_reason = "max_seconds"
                    break
                if step - done_at_start >= REPLAN_EVERY and step % REPLAN_EVERY == 0:
                    # re-plan from the rate measured so far, so that the decay completes within the
                    # budget when the machine slows down (or uses the time when it speeds up)
                    rate = (step - done_at_start) / spent
                    planned = max(step + 1, min(step_plan, step + int(rate * (adam_cap - spent))))
                    replans += 1
                    progress.replan(planned)
        progress.adam(step, val_err, close=True)
        if n_val:
            with torch.no_grad():
                for b, p in zip(best, net.parameters()):
                    p.copy_(b)
        else:
            best_loss = torch.full((K,), math.nan, dtype=torch.float64)
        adam_seconds = clock() - t0
        self._info = {"steps": step, "planned_steps": planned, "replans": replans, "epochs": step / per_epoch,
                      "batch_size": bs,
                      "n_train": n_tr, "n_val": n_val, "stop_reason": stop_reason,
                      "val_mse_standardised": best_loss.tolist(), "adam_seconds": adam_seconds,
                      "design_passes": step * bs / n_tr if n_tr else 0.0, "threads": torch.get_num_threads(),
                      "budget_seconds": budget, "budget_clock": c.budget_clock,
                      "budget_rule": BUDGET_RULE if c.max_seconds is None else "max_seconds",
                      "plan": {**plan.to_dict(), "widths_tried": [list(h) for h in candidates[:i_width + 1]]},
                      **self._sized_info()}
        if plan.lbfgs_steps:
            net = net.to(torch.float64)
            val_dev = val_idx.to(dev)
            cap = None if budget is None else max(0.0, PLAN_MARGIN * budget - (clock() - t0))
            self._info.update(self._lbfgs_finish(net, X64[tr_dev], Y_standard[tr_dev], X64[val_dev],
                                                 Y_standard[val_dev], cap, plan.lbfgs_steps, progress, y_std))
        self._info["train_seconds"] = clock() - t0
        self._info["range_excess"] = _range_excess(net, Y_standard[tr_dev], int(c.seed))
        worst = max(self._info["range_excess"])
        if worst > RANGE_WARN:
            warnings.warn(f"{self.name}: on {RANGE_PROBE_N} box inputs a prediction lies {worst:.2g} x the training "
                          f"targets' range outside that range: a spike between the training designs, or an extrapolation "
                          f"to check (fit_info 'range_excess')", stacklevel=2)
        self._net = net.eval()
        self._pred_net: EnsembleMLP | None = None

    def _adam_step(self, net: EnsembleMLP, opt: torch.optim.Optimizer, state: "_AdamState", tr_dev: Tensor, bs: int,
                   Xs: Tensor, Ys: Tensor, Gs: Tensor | None, lr: float) -> None:
        """One AdamW step at learning rate ``lr`` on each member's next mini-batch of ``bs`` designs."""
        idx = tr_dev[state.next_batch(bs)]  # K x bs
        for group in opt.param_groups:
            group["lr"] = lr
        loss = self._loss(net, Xs[idx], Ys[idx], None if Gs is None else Gs[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        state.step += 1

    def _widths(self) -> list[tuple[int, ...]]:
        """The hidden widths the plan may choose from, largest first: the size rule's and, where
        the widths are the model's choice (``hidden = None``), the smaller ``PLAN_WIDTHS``."""
        first = tuple(self._hidden)
        if self.config.hidden is not None:
            return [first]
        size = sum(a * b for a, b in zip((8,) + first, first + (2,)))
        out = [first]
        for h in PLAN_WIDTHS:
            if h not in out and sum(a * b for a, b in zip((8,) + h, h + (2,))) < size:
                out.append(h)
        return out

    def _lbfgs_finish(self, net: EnsembleMLP, Xt: Tensor, Yt: Tensor, Xv: Tensor, Yv: Tensor,
                      max_seconds: float | None, max_steps: int, progress: "_Progress",
                      y_std: Tensor) -> dict[str, Any]:
        """The float64 L-BFGS finish on the value loss (module docstring), in place on ``net``
        (float64): training designs ``Xt`` ``n x d``, standardised targets ``Yt`` ``n x k``;
        validation ``Xv``, ``Yv`` (may be empty: then no early stopping); at most ``max_steps``
        steps and ``max_seconds`` (checked at every function evaluation, so that one long step
        does not overrun the budget); ``y_std`` (``k``) scales the progress line's errors to the
        targets' units. Returns its fit info."""
        c = self.config
        clock = _CLOCKS[c.budget_clock]
        K, n = c.ensemble, Xt.shape[0]
        params = list(net.parameters())
        opt = torch.optim.LBFGS(params, lr=1.0, max_iter=20, history_size=50, line_search_fn="strong_wolfe",
                                tolerance_grad=1e-12, tolerance_change=1e-15)
        t0 = clock()

        def closure() -> Tensor:
            if max_seconds is not None and clock() - t0 > max_seconds:
                raise _TimeUp
            opt.zero_grad(set_to_none=True)
            total = torch.zeros((), dtype=torch.float64, device=Xt.device)
            for lo in range(0, n, LBFGS_CHUNK):
                xb, yb = Xt[lo:lo + LBFGS_CHUNK], Yt[lo:lo + LBFGS_CHUNK]
                part = ((net(xb.expand(K, -1, -1)) - yb) ** 2).mean(dim=(1, 2)).sum() * (xb.shape[0] / n)
                part.backward()
                total = total + part.detach()
            return total

        scale = y_std.to(Xv.device, torch.float64)

        def val_loss() -> tuple[Tensor, list[float]]:  # the mean absolute error (module docstring: why not the MSE)
            with torch.no_grad():
                z = net(Xv.expand(K, -1, -1))
                med = ((z.mean(0) - Yv).abs() * scale).median(dim=0).values.cpu().tolist()
                return (z - Yv).abs().mean(dim=(1, 2)).cpu(), med

        has_val = Xv.shape[0] > 0
        best = [p.detach().clone() for p in params]
        best_loss = val_loss()[0] if has_val else torch.full((K,), math.nan, dtype=torch.float64)
        start_mae = best_loss.clone()
        since, steps, reason = 0, 0, "lbfgs_steps done"
        progress.start_finish(max_steps)
        while steps < max_steps:
            try:
                loss = opt.step(closure)
            except _TimeUp:
                reason = "max_seconds"  # the best parameters are restored below
                break
            steps += 1
            if not torch.isfinite(loss):
                reason = "non-finite loss"
                break
            if has_val:
                vl, med = val_loss()
                progress.finish(steps, med)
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
            else:  # no validation: the last completed step is the best
                progress.finish(steps, None)
                for b, p in zip(best, params):
                    b.copy_(p.detach())
        progress.finish(steps, None, close=True)
        with torch.no_grad():  # also undoes an interrupted step (it stops at a line-search point)
            for b, p in zip(best, params):
                p.copy_(b)
        val_mse = self._info["val_mse_standardised"]  # the AdamW phase's, without a validation split
        if has_val:
            with torch.no_grad():
                val_mse = ((net(Xv.expand(K, -1, -1)) - Yv) ** 2).mean(dim=(1, 2)).cpu().tolist()
        return {"lbfgs_steps": steps, "lbfgs_planned_steps": max_steps, "lbfgs_stop_reason": reason,
                "lbfgs_seconds": clock() - t0,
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
