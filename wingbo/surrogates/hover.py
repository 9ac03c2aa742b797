"""Surrogates of the hover problem: lift and power learned, everything else derived.

A ``HoverSurrogate`` is a fitted ``Surrogate`` of two targets (``HoverTargets``: ``log(lift_g
/ f^2)`` and ``log(power_w / f^3)`` by default; lift and power are > 0 over the box) plus the
``HoverSpec`` of its dataset (whose box, the sampled box, defines the unit cube). From the
predicted lift and power it derives the problem's quantities with the ``HoverProblem``'s own
definitions (docs/model.md §7), so predicted feasibility is consistent with predicted lift:

    P*         = power_w / mass_g                                  [W/g]
    slack_lift = 2 F / (m g) - 1,  F = lift_g g / 1000             (P43)
    slack_re   = 1 - Re / Re_max   (closed form, ``HoverProblem.reynolds_slack_unit``: exact)
    penalized  = P* + r min(slack_lift, 0)^2 + s (Re_max / Re - 1)^2 [Re > Re_max]   (P51)

The Reynolds number depends on r0, L, C_R, f and phi_m only, in closed form, so it is never
learned. Uncertainty (where the model has one) is carried to lift and power by the delta
method (``std_lift = lift * std_log_lift``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import Tensor

from wingbo.errors import ConfigError
from wingbo.problems.hover_spec import HoverSpec
from wingbo.surrogates.base import Surrogate

__all__ = ["HoverTargets", "HoverSurrogate", "HoverPrediction", "TRANSFORMS", "PREDICTED_COLUMNS", "frequency_hz"]

TRANSFORMS = ("log", "none")
#: the ``wingbo evaluate`` output columns a hover surrogate predicts
PREDICTED_COLUMNS = ("lift_g", "lift_total_g", "weight_g", "power_w", "reynolds", "p_star_w_per_g", "slack_lift",
                     "slack_re", "penalized_objective", "feasible")


def frequency_hz(space, u: Tensor) -> Tensor:
    """``f`` [Hz] of unit-cube points ``... x 8`` in ``space`` (the column ``f_hz``)."""
    j = space.columns.index("f_hz")
    p = space.parameters[j]
    return p.lower + (p.upper - p.lower) * u[..., j]


@dataclass(frozen=True)
class HoverTargets:
    """What a hover surrogate learns: ``lift_g`` and ``power_w``, each ``log``-transformed
    (default) or as is (``"none"``), and (``frequency_scaling``, default on) divided first by
    ``f^2`` and ``f^3`` respectively (``f`` in Hz).

    Why the frequency scaling: every velocity of the quasi-steady model scales with the
    flapping frequency, so forces go nearly as ``f^2`` and powers as ``f^3`` (within ~6 % over
    1-30 Hz at fixed other variables, by direct evaluation); the box reaches down to f = 0,
    where lift and power vanish and their logarithms diverge, while ``lift / f^2`` stays
    smooth and bounded. Dividing it out leaves the models a smooth, bounded target (it
    helps every model equally; ``frequency_scaling=False`` learns the plain logarithms).

    ``encode(lift, power, f_hz)`` -> ``n x 2``; ``decode(Y, f_hz)`` inverts it.
    """

    lift: str = "log"
    power: str = "log"
    frequency_scaling: bool = True

    def __post_init__(self) -> None:
        for name in ("lift", "power"):
            if getattr(self, name) not in TRANSFORMS:
                raise ConfigError(f"HoverTargets.{name} must be one of {TRANSFORMS}, got {getattr(self, name)!r}")
        if not isinstance(self.frequency_scaling, bool):
            raise ConfigError(f"HoverTargets.frequency_scaling must be true or false, got {self.frequency_scaling!r}")

    @property
    def names(self) -> tuple[str, str]:
        lift, power = ("lift_g/f^2", "power_w/f^3") if self.frequency_scaling else ("lift_g", "power_w")
        return (("log " if self.lift == "log" else "") + lift, ("log " if self.power == "log" else "") + power)

    def _scales(self, f_hz: Tensor | None, like: Tensor) -> tuple[Tensor, Tensor]:
        if not self.frequency_scaling:
            one = torch.ones_like(like)
            return one, one
        if f_hz is None:
            raise ValueError("HoverTargets with frequency_scaling needs f_hz")
        return f_hz ** 2, f_hz ** 3

    def encode(self, lift_g: Tensor, power_w: Tensor, f_hz: Tensor | None = None) -> Tensor:
        """``n`` lift [g], power [W] (and frequency [Hz]) -> ``n x 2`` targets."""
        sl, sp = self._scales(f_hz, lift_g)
        lift, power = lift_g / sl, power_w / sp
        return torch.stack([torch.log(lift) if self.lift == "log" else lift,
                            torch.log(power) if self.power == "log" else power], dim=-1)

    def encode_grad(self, lift_g: Tensor, power_w: Tensor, dlift: Tensor, dpower: Tensor,
                    f_hz: Tensor | None = None, df_du: Tensor | None = None) -> Tensor:
        """Derivatives of lift and power (``n x d`` each; ``df_du``: ``d`` derivative of the
        frequency w.r.t. the inputs) -> ``n x 2 x d`` derivatives of the targets."""
        sl, sp = self._scales(f_hz, lift_g)
        if self.frequency_scaling:
            dsl = (2.0 * f_hz)[:, None] * df_du  # d f^2 / du
            dsp = (3.0 * f_hz ** 2)[:, None] * df_du
            dl = dlift / sl[:, None] - (lift_g / sl ** 2)[:, None] * dsl
            dp = dpower / sp[:, None] - (power_w / sp ** 2)[:, None] * dsp
            lift, power = lift_g / sl, power_w / sp
        else:
            dl, dp, lift, power = dlift, dpower, lift_g, power_w
        gl = dl / lift[:, None] if self.lift == "log" else dl
        gp = dp / power[:, None] if self.power == "log" else dp
        return torch.stack([gl, gp], dim=1)

    def decode(self, Y: Tensor, f_hz: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """``n x 2`` targets (and frequency [Hz]) -> ``(lift_g n, power_w n)``."""
        lift = torch.exp(Y[:, 0]) if self.lift == "log" else Y[:, 0]
        power = torch.exp(Y[:, 1]) if self.power == "log" else Y[:, 1]
        sl, sp = self._scales(f_hz, lift)
        return lift * sl, power * sp

    def decode_std(self, Y: Tensor, std: Tensor, f_hz: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Standard deviations of the targets -> of lift [g] and power [W] (delta method)."""
        lift, power = self.decode(Y, f_hz)
        sl, sp = self._scales(f_hz, lift)
        return (lift * std[:, 0] if self.lift == "log" else std[:, 0] * sl,
                power * std[:, 1] if self.power == "log" else std[:, 1] * sp)

    def to_dict(self) -> dict[str, Any]:
        return {"lift": self.lift, "power": self.power, "frequency_scaling": self.frequency_scaling}


@dataclass(frozen=True)
class HoverPrediction:
    """Predicted problem quantities of ``q`` designs (float64 tensors ``q``; differentiable
    where the model is). ``lift_std_g`` / ``power_std_w``: None without a model uncertainty."""

    lift_g: Tensor
    power_w: Tensor
    p_star: Tensor
    slack_lift: Tensor
    slack_re: Tensor
    penalized: Tensor
    reynolds: Tensor
    lift_std_g: Tensor | None = None
    power_std_w: Tensor | None = None

    @property
    def feasible(self) -> Tensor:
        return (self.slack_lift >= 0) & (self.slack_re >= 0)


class HoverSurrogate:
    """A ``Surrogate`` of lift and power on the unit cube of ``spec``'s box.

    Args:
        model: a ``Surrogate`` (fitted, or fitted here by ``fit``).
        spec: the hover problem (mass, Re limit, box: the dataset's ``HoverSpec``).
        targets: the learned targets (``HoverTargets()``).
    """

    def __init__(self, model: Surrogate, spec: HoverSpec | None = None, targets: HoverTargets | None = None) -> None:
        self.model = model
        self.spec = spec or HoverSpec()
        self.targets = targets or HoverTargets()

    @cached_property
    def problem(self):
        """The ``HoverProblem`` of ``spec`` (for its definitions; never evaluated here)."""
        return self.spec.build("cpu")

    @property
    def space(self):
        return self.problem.space

    def frequency(self, u: Tensor) -> Tensor:
        """The flapping frequency [Hz] of unit-cube designs ``q x 8`` (differentiable)."""
        return frequency_hz(self.space, u)

    def fit(self, data, gradients: bool | None = None, progress: bool = False) -> "HoverSurrogate":
        """Fit on a ``wingbo.surrogates.data.HoverData`` (gradients when the model uses them;
        ``progress``: the model's progress bar on stderr)."""
        use = self.model.uses_gradients if gradients is None else gradients
        X, Y, dY = data.tensors(self.targets, gradients=use)
        self.model.fit(X, Y, dY, progress=progress)
        self.model.card["hover"] = {"targets": self.targets.to_dict(), "source": data.source}
        return self

    def predict(self, u: Tensor) -> HoverPrediction:
        """Unit-cube designs ``q x 8`` -> ``HoverPrediction``."""
        u = torch.as_tensor(u, dtype=torch.float64)
        pred = self.model.predict(u)
        mean = pred.mean.to(torch.float64)
        f_hz = self.frequency(u)
        lift, power = self.targets.decode(mean, f_hz)
        lstd = pstd = None
        if pred.std is not None:
            lstd, pstd = self.targets.decode_std(mean, pred.std.to(torch.float64), f_hz)
        return self.derive(u, lift, power, lstd, pstd)

    def derive(self, u: Tensor, lift_g: Tensor, power_w: Tensor, lift_std_g: Tensor | None = None,
               power_std_w: Tensor | None = None) -> HoverPrediction:
        """The problem's quantities from lift [g] and power [W] at ``u`` (``HoverProblem.from_result``'s
        definitions; the Re slack exactly, from the closed form)."""
        p = self.problem
        gravity = p.constants.gravity
        p_star = power_w / p.mass_g
        slack_lift = 2.0 * (lift_g * gravity / 1e3) / p.weight - 1.0
        slack_re = p.reynolds_slack_unit(u.to(torch.float64))
        re = p.re_max * (1.0 - slack_re)
        re_term = torch.where(re > p.re_max, p.re_max / torch.clamp(re, min=p.re_max) - 1.0, torch.zeros_like(re))
        penalized = p_star + p.penalty_lift * torch.clamp(slack_lift, max=0.0) ** 2 + p.penalty_re * re_term ** 2
        return HoverPrediction(lift_g, power_w, p_star, slack_lift, slack_re, penalized, re, lift_std_g, power_std_w)

    def columns(self, u: Tensor) -> dict[str, np.ndarray]:
        """The predicted ``wingbo evaluate`` columns (``PREDICTED_COLUMNS``) plus ``lift_std_g``,
        ``power_std_w`` where the model has an uncertainty, as numpy arrays."""
        with torch.no_grad():
            h = self.predict(u)
        g = lambda t: t.detach().double().cpu().numpy()  # noqa: E731
        out = {"lift_g": g(h.lift_g), "lift_total_g": 2.0 * g(h.lift_g),
               "weight_g": np.full(len(h.lift_g), self.problem.mass_g), "power_w": g(h.power_w),
               "reynolds": g(h.reynolds), "p_star_w_per_g": g(h.p_star), "slack_lift": g(h.slack_lift),
               "slack_re": g(h.slack_re), "penalized_objective": g(h.penalized), "feasible": g(h.feasible).astype(bool)}
        if h.lift_std_g is not None:
            out["lift_std_g"] = g(h.lift_std_g)
            out["power_std_w"] = g(h.power_std_w)
        return out

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike, metrics: Mapping[str, Any] | None = None) -> Path:
        """One file: the model, its card, the targets and the problem spec."""
        return self.model.save(path, metrics, extra={"hover": {"targets": self.targets.to_dict(),
                                                               "spec": self.spec.to_dict()}})

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | None = None) -> "HoverSurrogate":
        """A ``HoverSurrogate`` saved with ``save`` (``DatasetError`` for another kind of file)."""
        from wingbo.errors import DatasetError
        from wingbo.surrogates.registry import load_surrogate, read_surrogate_file

        state = read_surrogate_file(path)
        hover = (state.get("extra") or {}).get("hover")
        if not hover:
            raise DatasetError(f"{path}: a surrogate file without a hover problem (saved with Surrogate.save, not "
                               "HoverSurrogate.save / wingbo surrogates fit)")
        model = load_surrogate(path, device)
        return cls(model, HoverSpec.from_dict(hover["spec"], source=f"{path} spec"), HoverTargets(**hover["targets"]))

    def describe(self) -> dict[str, Any]:
        """Model name, data fingerprint and targets (for run metadata)."""
        card = self.model.card
        return {"model": self.model.name, "data": card.get("data"), "targets": self.targets.to_dict(),
                "config": card.get("config"), "source": (card.get("hover") or {}).get("source")}
