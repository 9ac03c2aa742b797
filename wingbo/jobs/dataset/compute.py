"""Evaluate one chunk of a dataset -> an Arrow table with the dataset's schema.

Chunk ``k`` holds rows ``[k C, min((k+1) C, n))`` (C = ``chunk_size``) and is evaluated in
the same sub-batches of ``batch_size`` rows on every backend, so the floating-point work,
and so every value, is the same whatever the backend, the number of workers or the order in
which chunks finish. Memory is bounded by the chunk (and the evaluator sub-batch).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import torch

from wingbo.jobs.dataset.sampling import sample_chunk
from wingbo.jobs.dataset.schema import arrow_schema, unit_column

if TYPE_CHECKING:
    from wingbo.jobs.dataset.config import DatasetConfig
    from wingbo.problems.hover import HoverProblem

__all__ = ["compute_chunk"]


def compute_chunk(config: "DatasetConfig", k: int, problem: "HoverProblem | None" = None) -> pa.Table:
    """Evaluate chunk ``k`` -> an Arrow table with the dataset's schema (rows in order).

    ``problem``: a prebuilt ``config.build_problem()`` (built here when None).
    """
    problem = problem or config.build_problem()
    space = problem.space
    start, stop = config.chunk_range(k)
    rows = stop - start
    u = sample_chunk(config, k)
    x64 = space.from_unit(torch.from_numpy(u))
    x_eval = x64.to(device=problem.device, dtype=problem.dtype)
    schema = arrow_schema(config)
    cols: dict[str, np.ndarray] = {}

    def put(name: str, lo: int, values: np.ndarray) -> None:
        if name not in cols:
            cols[name] = np.empty((rows, *values.shape[1:]), dtype=values.dtype)
        cols[name][lo:lo + len(values)] = values

    for lo in range(0, rows, config.batch_size):
        xb = x_eval[lo:lo + config.batch_size]
        if config.gradients:
            xb = xb.detach().clone().requires_grad_(True)
            with torch.enable_grad():
                res = problem.evaluate_designs(xb)
                to_g = 1e3 / problem.constants.gravity
                g_lift = torch.autograd.grad(res.ubet.lift.sum() * to_g, xb, retain_graph=True)[0]
                g_power = torch.autograd.grad(res.ubet.power.sum(), xb)[0]
            for out, g in (("lift_g", g_lift), ("power_w", g_power)):
                g = g.detach().double().cpu().numpy()
                for j, c in enumerate(space.columns):
                    put(f"d{out}_d_{c}", lo, g[:, j])
        else:
            with torch.no_grad():
                res = problem.evaluate_designs(xb)
        for name, values in problem.output_columns(res).items():
            put(name, lo, values)
        if config.histories is not None:
            with torch.no_grad():
                for name, values in _histories_numpy(problem, xb.detach(), config.histories).items():
                    put(name, lo, values)
        del res

    x_stored = x_eval.detach().double().cpu().numpy()
    unit_index = {unit_column(j): j for j in range(space.dim)}
    arrays: list[pa.Array] = []
    for f_ in schema:
        name = f_.name
        if name == "design_index":
            arrays.append(pa.array(np.arange(start, stop, dtype=np.int64)))
        elif name in space.columns:
            arrays.append(pa.array(np.ascontiguousarray(x_stored[:, space.columns.index(name)])))
        elif name in unit_index:
            arrays.append(pa.array(np.ascontiguousarray(u[:, unit_index[name]])))
        elif pa.types.is_fixed_size_list(f_.type):
            flat = pa.array(np.ascontiguousarray(cols[name]).reshape(-1))
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, config.histories))
        else:
            arrays.append(pa.array(cols[name], type=f_.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def _histories_numpy(problem: "HoverProblem", x: torch.Tensor, n: int) -> dict[str, np.ndarray]:
    """The ``hist_*`` columns of designs ``x`` (``rows x 8``, display units): ``rows x n`` each."""
    h = problem.evaluator.histories(x, n_time=n)
    rad_to_deg = 180.0 / math.pi
    to_g = 1e3 / problem.constants.gravity
    f = lambda t, s=1.0: (t[..., :n].detach().double().cpu().numpy() * s)  # noqa: E731 - drop t = T
    out = {"hist_phi_deg": f(h.phi, rad_to_deg), "hist_theta_root_deg": f(h.theta_r_root, rad_to_deg),
           "hist_theta_tip_deg": f(h.theta_r_tip, rad_to_deg)}
    for prefix, comps in (("hist_lift", h.vertical), ("hist_horizontal", h.horizontal)):
        out[f"{prefix}_g"] = f(comps.total(), to_g)
        for name, t in comps.items():
            out[f"{prefix}_{name}_g"] = f(t, to_g)
    short = {"translational": "trans", "rotational": "rot", "added_mass": "added", "inertial": "inertial"}
    for prefix, comps in (("hist_power_flap", h.flap_power), ("hist_power_pitch", h.pitch_power)):
        for name, t in comps.items():
            out[f"{prefix}_{short[name]}_w"] = f(t)
    out["hist_power_aero_w"] = f(h.power_aero)
    out["hist_power_inertial_w"] = f(h.power_inertial)
    out["hist_power_w"] = f(h.power_total)
    return out
