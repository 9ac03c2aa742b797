"""``BOConfig``: the options of ``BayesianOptimizer`` and ``GradientBayesianOptimizer``, validated
in ``__post_init__`` (see ``wingbo.optim.bo.optimizer`` for what each phase does)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["BOConfig", "ACQUISITIONS", "INIT_DESIGNS", "LEGACY_DEFAULTS", "OPTIONS_BEFORE_ADDED"]

#: acquisition functions of the BO phase
ACQUISITIONS = ("qlogei", "qlognei", "logei", "ts")
#: transforms of the modelled slacks (``wingbo.optim.bo.model.training_data``)
CONSTRAINT_TRANSFORMS = ("bilog", "bilog-scaled", "none")
#: kinds of initial design (``wingbo.sampling.sample_unit`` and ``wingbo.optim.design.slhd``)
INIT_DESIGNS = ("sobol", "lhs", "slhd", "uniform")
#: when BO's GPs infer their noise instead of using ``fixed_noise`` (``BOConfig.infer_noise``)
NOISE_INFERENCE = ("never", "always", "endgame", "slacks")
#: the GPs' prior mean (``BOConfig.gp_mean``)
GP_MEANS = ("constant", "linear")
#: how the modelled constraints enter the BO phase's acquisition (``BOConfig.constraint_infill``)
CONSTRAINT_INFILLS = ("probability", "mean")
#: what the trust region does when its side falls below ``tr_length_min`` (``trust_region``)
TR_RESTARTS = ("reset", "hold", "relocate", "relocate-always")
#: bo's derivative-free local search after the trust region's restarts (``BOConfig.local_search``)
LOCAL_SEARCHES = ("none", "cobyqa", "cobyla")


#: BOConfig's defaults before the suite screens (2026-12-16): ``BOConfig(**LEGACY_DEFAULTS)``
LEGACY_DEFAULTS: dict = {"acquisition": "qlogei", "objective_tail": None, "constraint_transform": "bilog",
                         "known_elimination": False, "warm_fit_ftol": None, "tr_infeasible": False,
                         "polish_min_step": None, "tr_duplicate_tol": None,
                         "log_objective_floor": False, "polish_nudge": 0.0,
                         "polish_off_init": False, "polish_quantised": False, "exploit_every": 0,
                         "exploit_tr_length": None, "feasibility_exploit_every": 0, "local_search": "none"}

#: For resuming a run started before an option existed (its ``run.json`` ``optimizer`` lacks the
#: key): the value of each option, added since BO's runs were first recorded, under which the
#: code does what it did before the option was added (the option's "off"). Resume pins it
#: (``wingbo.optim.registry.make_resumed_optimizer``) and the runner accepts the missing key when
#: the value now equals it (``Optimizer.options_before_added``). An option with no such value is
#: left out, so that such a run is refused: converge_kkt_tol, converge_active_tol and
#: converge_tr_length (2026-12-16, 6075bc6: with the polish on, no value turns the confirmation
#: of a KKT point off). Options older than BO's first version (c61511b) are never missing.
#: Each entry: the commit that added the option (``git log -S``).
OPTIONS_BEFORE_ADDED: dict[str, Any] = {
    # a86c408 (2026-12-16): the suite options, each added off
    "objective_tail": None, "known_handling": "indicator", "known_elimination": False,
    "warm_fit_ftol": None, "tr_infeasible": False, "polish_infeasible_start": False,
    "polish_min_step": None,            # 47ea1a8: no chain ended on a small step before
    "tr_duplicate_tol": None,           # 39f8e2c
    "tr_restart_explore": 0,            # 8659fa9
    "tr_tabu_radius": 0.2,              # 41324d0 (used only with tr_restart = "relocate...")
    "converge_restart": "reset",        # f74c00c: the region reopened around the KKT point
    "polish_restore": False,            # f74c00c: no restoration step
    "log_objective_floor": False,       # 08b33cb: a value <= 0 turned the log off
    "polish_nudge": 0.0,                # 19ee850: no chain start was moved
    "polish_off_init": False,           # 3f99147: bo-grad's design never grew
    "polish_quantised": False,          # 13fc244: no chain ran on a quantised objective
    "constraint_scale_init": False,     # 9888286
    "exploit_tr_length": None,          # 50e9b5a: the exploitation step on every exploit_every-th ask
    "endgame_noise": None,              # 9718feb
    "infer_noise": "never",             # 91311ed: the noise was fixed_noise
    "inferred_noise_min": 1e-10,        # (used only with infer_noise)
    # 0203347 (2026-12-17): no feasibility step before (the step and margin then do nothing)
    "endgame_local_points": None, "feasibility_exploit_every": 0, "feasibility_step": "most-feasible",
    "feasibility_margin": 0.1,
    "feasibility_exploit_after": 0,     # 631f93f: the step, when on, ran from the first BO ask
    "gp_mean": "constant",              # 7907684: BoTorch's ConstantMean
    "global_exploit_every": 0,          # 02ca43f: no whole-box model step
    "global_exploit_after_restarts": 1, # 02ca43f (used only with global_exploit_every)
    "explore_every": 0,                 # b4076d3: every trust-region ask in the region
    "constraint_infill": "probability", # 5e6da68: LogCEI's probability of feasibility
    "local_search": "none",             # e6fe107: no local chain
    # (used only with local_search)
    "local_search_after": 1, "local_search_radius": 1e-3, "local_search_max_evals": 60,
    "local_search_patience": 60, "local_search_margin": 1e-12,
    "local_search_rechain": 1e-12,      # 7a39cca: a chain that gained > 1e-12 was followed at once
    "local_search_length": None,        # 2fe8ec0: no descent chain before the restarts
    "local_search_wide_radius": None,   # ebec28d: every restart's chain at local_search_radius
    "local_search_cells": 0,            # 217f18c: no cell search in bo (bo-grad's polish_quantised is its own)
    # (used only with local_search_cells)
    "local_search_cell_radius": 0.05, "local_search_cell_tol": 2e-5, "local_search_cell_patience": 6,
    "local_search_wide_max_evals": None,  # 84e1365: a wide chain took local_search_max_evals
    "local_search_rugged_noise": None,  # d7e53f3: no ruggedness test
    # (used only with local_search_rugged_noise)
    "local_search_rugged_after": 70, "local_search_rugged_radius": 0.2,
    # (used only with local_search_length)
    "local_search_length_radius": 0.25, "local_search_length_solver": None,
    "tr_infeasible_length_min": None,   # e2d6e7e: the feasibility region shrank to tr_length_min
    "ts_candidates": 1000,              # d2c2fb4 (used only with acquisition = "ts", new then)
}


@dataclass(frozen=True)
class BOConfig:
    """Options of ``BayesianOptimizer``. The defaults are the settings that did best or level on
    every problem of the suite (hover, PressureVessel, WeldedBeamSO, TensionCompressionString,
    SpeedReducer, Ackley-10; screens ``experiments/configs/bo_screen1.toml`` to
    ``bo_screen33.toml``, 3 or 5 seeds x 100 evaluations, ``experiments/bo_suite.py``;
    ``docs/bo.md``): the analytic LogEI on the cached posterior, warm fits to ftol 1e-7,
    the scaled bilog of the modelled slacks, the SCBO trust region while nothing is feasible,
    known-constraint elimination, the compressed low tail of the objective (with values <= 0
    at infeasible points floored before the log; screen 7), the trust region halved at
    once after a non-improving proposal within 1e-4 of an earlier point, and, in bo only (not
    bo-grad), the GP's constrained mean optimum on every second ask once the trust region's
    side is <= 0.1 (screen 17) and on every second feasibility ask after 10 that found nothing
    feasible (screen 28), and the ruggedness test (``local_search_rugged_noise``, screen 74:
    Ackley-10 only). One default is a trade instead: the cell search (``local_search_cells``,
    screen 73c) takes pressure-vessel's median and share within 1 % far past the defaults before
    it but its share within 0.1 % from 9 to 7 of 20 (it changes no other problem).
    ``LEGACY_DEFAULTS`` holds the defaults before the screens (qLogEI, bilog, none of the
    others), to reproduce figures measured with them (``--option`` each); a run started with
    them resumes with them by itself (``wingbo.optim.registry.make_resumed_optimizer``).

    acquisition: 'qlogei', 'qlognei' or 'logei' (the analytic LogEI / LogCEI / log PoF for one
        point at a time, on ``model.FastPosterior``; qLogEI for greedy batches), or 'ts': SCBO's
        constrained Thompson sampling in the trust region (or the box without one; one joint
        posterior sample over ``ts_candidates`` perturbed candidates, ``acquisition.thompson_point``;
        the feasibility, explore and relocation phases keep 'logei'). ts_candidates: 1000 (SCBO's
        tutorial takes min(5000, max(2000, 200 d)); 1000 keeps the joint sample's Cholesky of
        1000 x 1000 per output cheap on speed-reducer's 12 outputs).
    log_objective: model log(objective) (only while every observed objective is > 0, unless
        log_objective_floor).
    log_objective_floor: keep the log when only infeasible points have objective values <= 0,
        flooring those at 1e-3 x the smallest positive value (``model.training_data``). Without
        it one such point turns the log off for the rest of the run: measured on the suite
        (2026-12-16), Ts = 0 on pressure-vessel (cost 0) and f = 0 on hover (P* = 0) did so in
        every bo-grad run on pressure-vessel and in 3 of 5 on hover.
    objective_tail: None, or log-compress the modelled objective's values more than this many
        robust standard deviations below the best feasible one (``model.compress_low_tail``:
        infeasible points far "better" than anything feasible, e.g. log P* at f = 0, would
        otherwise dominate the GP's standardisation and lengthscales).
    constraint_transform: 'bilog', 'bilog-scaled' (bilog of each slack over its median |slack|
        over the usable told points, ``model.slack_scale``: unit-free) or 'none' for the
        modelled slacks.
    constraint_scale_init: with 'bilog-scaled', that median over the initial design's points
        only (fixed units). Opt-in: screen 14 (2026-12-16) took bo on hover from 0.247 % to
        0.0045 % at 100 but pressure-vessel from 0.363 % to 4.5 % and tension-compression-string
        from 0.015 % to 0.066 % (docs/results_log.md).
    use_known_constraints: use the problem's closed-form constraints instead of GPs.
    known_handling: 'indicator' (a smoothed indicator weights the acquisition) or 'hard' (the
        acquisition is maximised subject to them by SLSQP, so proposals can lie on them).
    known_elimination: solve one known constraint that is monotone in a coordinate for that
        coordinate, so that BO's search cube satisfies it by construction
        (``wingbo.optim.bo.elimination``).
    n_init, init_design: size (None: 2 (d + 1)) and kind ('sobol', 'lhs', 'slhd', 'uniform').
        Scrambled Sobol, not 'lhs' (screen 57, 5 seeds x 100, the six problems: the Latin
        hypercube moved seeds across basins both ways, pressure-vessel 3.11 % against 0.363 % at
        100 and the share of pairs within 1 % at 25 4 of 25 against 7; its better Ackley-10 on 5
        seeds, 2.57 against 3.00, was the seeds' spread: on 20, screen 58, 2.99 against 2.75).
    eta: sigmoid temperature of the feasibility indicators, in units of each slack's std.
    known_eta: the same for the known constraints (None: ``eta``); their slack is exact, so a
        sharper indicator lets the proposals sit closer to an active known constraint.
    mc_samples, num_restarts, raw_samples, acq_maxiter, acq_maxls: acquisition settings
        (L-BFGS-B iterations and line-search steps per iteration of its optimisation).
    fixed_noise: None to infer the GP noise, else a fixed noise variance (in standardised
        units) for a deterministic objective. Values below 1e-6 take effect since 2026-12-16
        (GPyTorch rounded them up to 1e-6 before; ``model.fit_gp``). 1e-8 is a documented
        trade, not the default (screen 20, bo, 5 seeds x 100, six problems): lower medians at
        100 on five problems (hover 0.0014 % against 0.247 %, speed-reducer 6.0e-6 % against
        8.0e-5 %), but slower and less sure early progress (the share of problem-seed pairs
        within 1 % after 50 / 100 evaluations 0.43 / 0.73 against 0.57 / 0.77).
    fit_jitters: Cholesky jitters for the retries after a failed fit (cold starts).
    fit_maxiter, warm_fit_maxiter: L-BFGS-B iterations of a cold / warm-started fit;
        warm_fit_ftol: None, or the relative tolerance that ends a warm-started fit early.
    refit_every: optimise the hyperparameters at every this-many BO asks; in between the
        GP keeps the last hyperparameters and is only conditioned on the new data (cheaper).
    warm_start: start each fit from the previous fit's hyperparameters (kept in the state,
        so resume stays exact); the first fit and the retries start from the defaults.
    trust_region and tr_*: the trust region (``wingbo.optim.bo.trust_region``); tr_failure_tol
        None: ceil(max(4, d) / q). The region's restarts pay (screen 30, 5 seeds x 100): once
        the regret is below 0.1 % every ask is a failure and it restarts every 10-15
        evaluations on speed-reducer, but staying at the minimum (``tr_restart = "hold"``)
        left the string at 0.031 % and speed-reducer at 1e-4 % (0.0086 %, 3.4e-5 %), and
        counting every improvement a success (``tr_success_threshold = 0``) was worse on both.
    tr_local_points: fit the GP on the nearest this-many points to the TR centre (None: all).
    tr_lengthscale_weights: scale the TR's sides by the objective GP's lengthscales (TuRBO);
        False: a cube of side ``length``.
    tr_infeasible: while nothing is feasible, keep a trust region around the least-violating
        point and count its successes by the total violation (SCBO).
    tr_infeasible_length_min: None, or, while nothing is feasible (``tr_infeasible``), restart
        the region as soon as its side falls below this (or ``tr_length_min``, the larger; at or
        above ``tr_length_init``, after every halving). Why: a region that has shrunk this far
        around the least-violating point without finding a feasible one is stuck at a point
        that cannot be made feasible, and halving it further only spends asks there. In 110 runs of the screens' defaults (welded-beam and the string 20
        seeds each, speed-reducer 5, pressure-vessel 20, hover 5, hover-60g 20, Ackley-10 20),
        every first feasible point came at a side >= 0.1 but one: welded-beam seed 17, whose
        region shrank to 0.0125 around a point it never made feasible, spent asks 21-40
        there, and found a feasible point 12 asks after its restart at 0.8. With 0.1 (the
        default, screen 71) it does so at ask 29 and ends at 17 % at 100 against 26.5 %; no other
        run changes (four checked sample for sample: welded-beam seed 1, the string's seeds 8
        and 12, Ackley-10 seed 0).
    tr_duplicate_tol: None, or halve the trust region at once after a told batch that does
        not improve and holds a region point within this max-norm distance (problem cube) of
        an earlier point (``trust_region``).
    tr_restart_explore: after each restart of the trust region, this many BO asks search the
        whole box (``trust_region``; 0: none).
    tr_restart: at a restart, "reset" the region around the incumbent, "hold" it at its
        minimum, or "relocate" it (after an epoch that did not improve the run's best;
        "relocate-always": after every epoch) to the acquisition's maximiser outside the
        exhausted centres' max-norm balls of radius ``tr_tabu_radius`` (unit search cube),
        with its own best (``trust_region``).
    polish and polish_*: the gradient-aware local phase (see ``wingbo.optim.bo.polish``):
        polish_after: evaluations before the first chain; polish_gap: BO evaluations
        between chains; polish_max_evals: points per chain; polish_ftol, polish_maxiter,
        polish_margin: SLSQP settings (margin: slack >= margin, so the end point is
        strictly feasible); polish_patience: end a chain after this many points without
        a better feasible point; polish_restore: when a chain ends, one more point, the
        Newton step onto the violated constraints from the chains' best nearly feasible point
        (``Polish.restoration_point``); polish_min_step: end a chain when SLSQP asks for a point
        within this max-norm distance of one it visited (a stalled line search;
        ``wingbo.optim.slsqp.SLSQPChain``); polish_infeasible_start: start the first chain
        from the least-violating point when no point is feasible yet; polish_nudge: move a
        chain's start this far (unit cube, towards the centre) in each coordinate in which the
        objective's and every slack's partial are exactly 0 there (a symmetry plane, e.g.
        C_theta = 0 on the wing: SLSQP never leaves it; ``polish`` module; 0: never);
        polish_off_init: when the first ``n_init`` told points show that no chain can run (the
        objective's gradient exactly 0 in a coordinate at each), continue the initial design
        to BO's 2 (d + 1) points (``BayesianOptimizer._resolve_n_init``); polish_quantised:
        where the objective's gradient is exactly 0 in some coordinates at every told point
        (rounded there), run the cell search of ``wingbo.optim.quantised`` once BO's trust
        region has restarted (False: no chain runs on such a problem).
    converge_*: when bo-grad declares convergence (``Optimizer.convergence``; the runner's
        ``Converged`` stop rule): a polish chain ended at the best feasible point and that point
        satisfies the KKT conditions (stationarity residual, relative to the objective's
        gradient, <= converge_kkt_tol, with the constraints whose slack <= converge_active_tol
        and the bounds it touches active, multipliers >= 0); then the trust region restarts
        around it at side converge_tr_length and is halved after every BO proposal that does
        not improve the best feasible objective; when it falls below tr_length_min without an
        improvement, the optimiser is converged. A local optimum, verified; not a proof that no
        better basin exists.
    converge_restart: what the region does when a run goes on after convergence (bo-grad,
        ``--stop budget``; bo-grad's default "relocate", screens 41 and 43): "reset" it around
        the KKT point, or "relocate" it (the KKT point
        goes tabu, as ``tr_restart = "relocate"``); in a relocated epoch the polish chains start
        from the epoch's best point, and a chain that ends there at a KKT point relocates again
        (a multi-start on the gradients, each start chosen by the acquisition away from the
        local optima found).
    exploit_every: every this-many BO asks (0: never) the first point is the GP's own
        constrained optimum instead of an acquisition maximiser: argmin of the posterior mean
        of the objective subject to mean - exploit_beta * std >= 0 for the modelled slacks and
        the exact known constraints, by SLSQP inside the trust region (the whole box
        without one), from the best feasible points. Falls back to the acquisition when the
        model optimum is already a sample. ``last_ask_info["step"]`` says which.
    exploit_tr_length: take exploit_every's steps only on trust-region asks whose side is <=
        this (None: on every ask): the trust region's local end-game, where the GP is dense
        around the incumbent and its constrained mean optimum is a model-based local step
        (the role a quadratic model plays in COBYQA). bo's default, every second ask at sides
        <= 0.1 (screen 17, 5 seeds x 100, six problems, against no exploitation step): median
        regret at 100 hover 0.068 % against 0.247 %, the string 0.0086 % against 0.015 %,
        speed-reducer 3.4e-5 % against 8.0e-5 %, Ackley 3.59 against 3.90, welded-beam and
        pressure-vessel level; the share of pairs within 1 % at 50 / 75 / 100 unchanged (0.57 /
        0.73 / 0.77: the step acts only late), within 0.1 % at 100 0.63 against 0.57. Every
        ask (X1) or sides <= 0.4 were worse on some problem. bo-grad has it off
        (``_GRAD_DEFAULTS``: on welded-beam one seed ended at 29 %, screen 19).
    endgame_noise: None, or the GP's fixed noise (as ``fixed_noise``) on the asks in that
        end-game (trust-region side <= exploit_tr_length): a smaller noise there resolves the
        optimum more finely without making the early, global fits interpolate. Opt-in, a trade
        (screen 57, 1e-8 on today's defaults, 5 seeds x 100, median regret at 100): hover 0.0046 %
        against 0.068 %, welded-beam 0.00098 % against 0.0053 %, the string 0.0025 % against
        0.0086 %, speed-reducer 6.5e-6 % against 3.4e-5 %, Ackley level, but pressure-vessel 0.366 %
        against 0.363 % and pairs within 0.1 % at 50 / 75 / 100 10 / 14 / 18 of 25 against 12 / 16 / 19.
    infer_noise: "never" (the noise is ``fixed_noise``), "always", or "endgame" (on the asks of
        the end-game only, trust-region side <= exploit_tr_length, as endgame_noise): each GP
        output's noise variance (standardised units) is then fitted by the marginal likelihood
        with the other hyperparameters, bounded below by ``inferred_noise_min`` and with no
        prior (BoTorch's own default bounds it at 1e-4). A deterministic smooth output takes
        the floor and is interpolated (the precision a fixed 1e-8 gave speed-reducer), a rough
        one (Ackley's ripples, a rounded objective) a larger noise and a smoother fit.
        "slacks": on every ask, the modelled slacks' noise only; the objective's stays
        ``fixed_noise``. Opt-in, a trade (screens 31-33, 5 seeds x 100, the six problems;
        median regret at 100): "always" with the floor 1e-10 took hover from 0.068 % to
        0.00044 %, the string from 0.0086 % to 0.00037 % and speed-reducer from 3.4e-5 % to
        1.1e-6 %, but pressure-vessel from 0.363 % to 4.0 %, welded-beam from 0.0053 % to
        0.015 % and Ackley from 3.00 to 3.23; no form (floor 1e-8 or 1e-6, the end-game only,
        the slacks only) was level on every problem.
    gp_mean: the GPs' prior mean: "constant" (BoTorch's default) or "linear" (GPyTorch's
        ``LinearMean``, weights fitted by the marginal likelihood with the other
        hyperparameters, started at 0; universal Kriging with a linear trend, as DACE).
        A linear trend extrapolates a slack beyond the data along its gradient instead of
        reverting to the constant, so the model's constrained optimum can step further along
        an active constraint. Opt-in, worse on the suite (screen 44, 5 seeds x 100, median
        regret at 100): hover 0.031 % against 0.068 % and hover-60g 40 % against 54 % (per
        seed 2 better, 3 worse), but welded-beam 0.010 % against 0.0053 %, the string 0.045 %
        against 0.0086 %, speed-reducer 5.2e-5 % against 3.4e-5 %, Ackley 4.59 against 3.00
        (one seed never feasible), the share of pairs within 1 % at 100 0.67 against 0.77.
    global_exploit_every: every this-many BO asks of the trust-region phase (0: never) the first
        point is the GP's constrained mean optimum over the whole search cube, not the region
        (``last_ask_info["step"]``: "global-exploit"; an ask that takes exploit_every's step does
        not take this one). SLSQP starts from the incumbent and the two lowest-mean points of
        ``raw_samples`` Sobol points over the box whose predicted slacks are >= 0; falls back to
        the acquisition when the optimum is already a sample. The trust region finds the optimum
        of the basin it starts in; a model of the whole box that predicts a better, feasible
        point elsewhere (pressure-vessel's rounded cost: its runs stop at other rounding cells'
        local optima while the GP, fitted on all points, predicts the optimum's cell lower) is
        the way out that its restarts around the same incumbent do not give. Opt-in: it did not
        give it (pressure-vessel, 20 seeds x 100, seeds within 1 % at 100: 10 of 20 with the
        step after the first restart, screen 47, as with the defaults; egobox 19 of 20).
    global_exploit_after_restarts: that step only once the trust region has restarted this many
        times (its local search has converged where it started); 0: from the first
        trust-region ask (screen 46b: then it took pressure-vessel's runs out of the optimum's
        cell early, 3 of 15 seeds within 1 % at 100 against the defaults' 7).
    explore_every: every this-many BO asks of the trust-region phase (0: never) search the whole
        box (phase "explore", as the asks after a restart with ``tr_restart_explore``: the
        acquisition maximised over the box, its points counting neither as the region's
        successes nor as its failures; a better point becomes the region's centre). EGO's
        global search alternating with the region's local one. Opt-in: with k = 3 worse on
        pressure-vessel (screen 48, 20 seeds x 100: 6 of 20 within 1 % at 100 against the
        defaults' 10).
    constraint_infill: how the modelled constraints enter the acquisition once a feasible point
        is known: "probability" (LogCEI: log EI + the log probability that each slack is >= 0)
        or "mean" (egobox's default "mean constraint" strategy: log EI of the objective alone,
        maximised subject to each slack's posterior mean >= 0 by SLSQP, as known_handling =
        "hard" does with the known constraints; BoTorch's LogCEI has no such form). The
        probability of feasibility is 1/2 on the predicted boundary and pulls the maximiser
        inside it; with the mean as a hard constraint the proposal can sit on an active
        constraint. When no raw candidate is predicted feasible the ask falls back to
        "probability". Opt-in, worse (pressure-vessel, where egobox leads, 100 evaluations):
        seeds 0, 1, 3 and 4 ended at 10.1, 6.7, 8.6 and 3.2 % against the defaults' 0.36, 0.22,
        3.1 and 3.5 %; with egobox's d + 1 initial points and no trust region as well (screen
        50, seeds 0-8) at 3.6-35 %, none within 1 % (the defaults: 3 of those 9). Speed-reducer's
        seeds 0 and 1: 5.8e-3 % and 1.6e-4 % against 4.1e-5 % and 1.4e-5 % (with 11 slacks the
        predicted-feasible set in the region is often empty, and the fallback took 15-26 asks).
        With raw slacks as well (constraint_transform = "none"; screen 55, pressure-vessel seeds
        0-8): none within 1 % at 100 (3.1-643 %), many proposals a hair outside the predicted
        boundary. egobox itself loses the optimum's cell with the probability factor (screen 54:
        0 of 20 seeds within 1 % against 19), so the "mean" form needs slack models more precise
        near the boundary than bo's are there.
    endgame_local_points: None, or on the asks in that end-game (none while exploit_tr_length
        is None) the GP is fitted on the nearest this-many told points to the trust region's
        centre (as ``tr_local_points``, which applies to every trust-region ask): the outputs
        are standardised over the neighbourhood, so the fixed noise, relative to their
        variance, shrinks with their local spread and the GP resolves the active constraints
        more finely near the incumbent.
    feasibility_exploit_every: while no feasible point is known, every this-many BO asks (0:
        never; default 2, from ``feasibility_exploit_after`` on) the first point is a model step
        instead of the probability of feasibility's maximiser (``last_ask_info["step"]`` says
        which: "feasibility-exploit"). The probability of feasibility rewards a large
        posterior std, which in 10-D sends points to the region's corners; the mean walks the
        violation down.
    feasibility_step: what that step proposes. ``"optimum"`` (the default): the GP's
        constrained optimum as in the end-game (``posterior_mean_optimum`` from the three
        least-violating points), so the first feasible point lies where the model expects a
        good objective; the most feasible point only when the posterior-mean feasible set in
        the region is empty to SLSQP. ``"most-feasible"``: always the most feasible point,
        argmax of the smallest posterior-mean slack in units of its spread, capped at
        feasibility_margin, in the (feasibility) trust region, by SLSQP from the three
        least-violating points (``posterior_mean_most_feasible``).
    feasibility_exploit_after: the step joins only after this many BO asks have found no
        feasible point (0: from the first; default 10), then every
        feasibility_exploit_every-th ask. The probability of feasibility keeps the short
        feasibility phases to itself (on the defaults 0-9 asks on hover, welded-beam,
        pressure-vessel and speed-reducer, 0-14 on the string), and the step helps where it
        fails long (Ackley-10: 29-46 asks). Screens 26-28 (5 seeds x 100, the six problems):
        from the first ask the step took Ackley from 3.59 to 2.66 at 100, but welded-beam's
        seed 0 from 0.0053 % to 6.0 % and the share within 1 % at 50 from 0.57 to 0.43; after
        10 asks Ackley goes to 3.00 (first feasible point at 34-53 against 51-68) and every
        other run of the suite is unchanged but the string's seed 4, level at 100. 10 sits
        just above welded-beam's longest feasibility phase (9), where the early step did harm:
        it is chosen on this suite. bo-grad has the step off (``_GRAD_DEFAULTS``; screen 29:
        Ackley 3.05 against 2.61 at 100).
    local_search: "cobyla" (the default), "cobyqa" or "none": after the trust region's
        ``local_search_after``-th restart, a chain of that scipy solver from the best feasible
        point takes the asks (phase "local") until it ends, then BO resumes
        (``wingbo.optim.bo.local_search``: why, and the scaling). No chain runs without a trust
        region (its restarts start them). local_search_radius: the solver's initial radius
        (unit cube); local_search_max_evals, local_search_patience: a chain ends after that many
        points, or that many without a better feasible point after the solver's first d + 1
        (COBYLA) or 2 d + 1 (COBYQA) points (its interpolation set); a chain that improved the
        best by more than local_search_rechain (relative) is followed at once by another from
        its best; local_search_margin: the chain's constraints
        are slack / spread >= this (the solvers approach an active constraint from outside by
        ~1e-17, which counts as infeasible). The defaults (screen 64, 5 seeds, median regret
        at 100 against "none"): the first chain after the second restart, patience 60 (none in
        effect: a chain ends when COBYLA does or after 60 points), a chain followed at once by
        another only after a gain of more than 1e-3: speed-reducer from 3.4e-5 % to the optimum
        on every seed, welded-beam from 0.0053 % to 4.4e-9 %, the string from 0.0086 % to
        0.0069 %, pressure-vessel from 0.36 % to 0.14 %, hover and Ackley-10 unchanged at 100
        (their regions restart twice only later, or never); the shares within 1 % unchanged and
        within 0.1 % level or higher; hover to 200 0.00031 % against 0.00076 % (but one seed at
        0.21 %). The first chain after the first restart (screens 60, 63) was better at 100
        (pressure-vessel 0.049 %, the string 0.0011 %) but worse on hover to 200 (0.013 %: its
        chains took the asks of bo's own end-game). With patience 20 the string's chains were
        cut in plateaus that COBYLA crosses; "cobyqa" left the string at 0.048 % (its iterates
        stay outside the steep deflection constraint). bo-grad has it off (``_GRAD_DEFAULTS``).
    local_search_length: None (the default: off) or a side of the trust region (unit cube): a
        *descent chain* also starts, before the ``local_search_after``-th restart, once the
        region's side is at most this, with solver ``local_search_length_solver`` (None: the
        ``local_search`` one) from an initial radius ``local_search_length_radius`` x the side
        (at most 0.49); it ends, and is followed by another, as the chains above. For rugged
        objectives whose GP cannot resolve their ripples at the budget's sampling density: on
        Ackley-10 (``experiments/configs/benchmark_ackley20.toml``, 20 seeds x 100)
        ``local_search_length = 0.4``, ``local_search_length_radius = 0.5``,
        ``local_search_length_solver = "cobyqa"`` (COBYQA at radius 0.2 once the region has
        halved; its quadratic models see the bowl through the ripples) ends at a median 0.62
        against the defaults' 2.84 and the cobyqa peer's 2.20, better than both on 19 seeds of
        20 (before the ruggedness test below; with it, the defaults end at 1.08). Off by
        default: the same chain is far worse on the smooth problems of the suite
        (5 seeds, median at 100: hover 8.8 % against 0.068 %, welded-beam 8.7 % against 4.4e-9 %,
        the string 80 % against 0.0069 %), where BO's GP descends faster than the chain.
    local_search_wide_radius: None (the default) or an initial radius (unit cube) for the first
        chain after each restart; when such a *wide* chain ends, one at ``local_search_radius``
        starts at once from the best feasible point (improved or not), and it is followed as the
        chains above. The wide chain moves along weak partials that a chain at 1e-3 cannot
        (hover's seed 4 at 200: C_theta on its bound, 0.07 of the cube from the optimum's); the
        fine one refines the active set as before. Off by default (screen 70, docs/results_log.md
        2026-12-18): at 0.05 the wide chain takes its full ``local_search_max_evals`` points, so
        the runs equal every chain at 0.05 to 100 and 200 evaluations: hover to 200 0.00022 %
        against 0.00031 %, but welded-beam's 20-seed median at 100 6.5e-5 % against 8.4e-8 %.
    local_search_wide_max_evals: None (``local_search_max_evals``) or the points a wide chain
        takes at most, so that its fine follow-up has budget left. Opt-in (screen 72, radius
        0.05): with 30, hover to 200 0.00015 % against 0.00031 % (5 seeds, every one better), but
        welded-beam's 20-seed median at 100 6.5e-5 % against 8.4e-8 % (12 seeds worse, 2 better);
        with 15 the same on welded-beam and less on hover.
    local_search_cells, local_search_cell_radius, local_search_cell_tol, local_search_cell_patience:
        bo's *cell search* (``wingbo.optim.bo.cell_search``) for objectives that round some
        coordinates (quantised:
        a staircase in them, the constraints seeing them unrounded). When a chain's first points
        show such a coordinate (its start moved in it alone, the same objective exactly, other
        slacks), the chain ends and a cell search starts from the best feasible point: the
        first point of the next cell on the coordinate's tighter side (doubling steps from
        ``local_search_radius``, bisection to ``local_search_cell_tol``), where the objective is
        lower, then COBYLA from there in the other coordinates, the quantised one held, at
        initial radius ``local_search_cell_radius``, ended when ``local_search_cell_patience``
        points beyond its first model have neither found a better feasible point nor halved the
        edge point's total violation (screen 73: the moves that paid did both within 5; those
        that did not, into a cell with no feasible point in reach, never); a search that improved
        the best is followed at once by the next cell, one that did not by a chain at
        ``local_search_radius`` from the best point. At most ``local_search_cells`` searches per
        run, each only after one that improved the best (0: none). No other problem of the suite
        has such a coordinate, and there nothing changes (screen 73: welded-beam, the string,
        speed-reducer and hover to 200 sample for sample; no plateau of a step >= 1e-6 in the
        records of 95 runs of the other problems).
        Measured on pressure-vessel (screen 73c, 20 seeds x 100, against screen 62's defaults):
        median regret at 100 0.179 % against 2.96 % (egobox 0.362 %), 14 seeds within 1 %
        against 10 (egobox 19); but 7 within 0.1 % against 9: the runs already in the optimum's
        cell spend about 20 points on a move of the head thickness that finds no feasible point
        before their chain refines the cell.
    local_search_rugged_noise, local_search_rugged_after, local_search_rugged_radius: bo's
        *ruggedness test* (``wingbo.optim.bo.ruggedness``; only with ``local_search`` on). From
        ``local_search_rugged_after`` told points on, every 5th told point, while no chain runs
        and before the ``local_search_after``-th restart: when a GP fitted to the objective with
        an inferred noise puts at least ``local_search_rugged_noise`` of the objective's
        variance into that noise, a COBYQA chain starts from the best feasible point at initial
        radius ``local_search_rugged_radius`` (unit cube), and ends and is followed as the
        chains above (None: no test). Why COBYQA at a large radius: its quadratic models see a
        bowl through ripples that bo's GP cannot resolve at that density (Ackley-10). Measured
        (screen 74, 20 seeds x 100): Ackley-10's median at 100 from 2.84 to 1.08, better on every
        seed (the cobyqa peer 2.20); replayed on bo's records, the chain with COBYLA ended at 3.09,
        and COBYQA started at 80 at 3.56 (its 2 d + 1 interpolation points leave it no model step
        by 100). Screens 74, 74b, 74c: on every other problem the test never fired. Why the
        test and 70: on smooth objectives the same chain costs far more than it gives
        (``local_search_length``); the noise share separates them only from about 70 points.
    """

    acquisition: str = "logei"
    ts_candidates: int = 1000
    log_objective: bool = True
    log_objective_floor: bool = True
    objective_tail: float | None = 2.0
    constraint_transform: str = "bilog-scaled"
    use_known_constraints: bool = True
    known_handling: str = "indicator"
    known_elimination: bool = True
    n_init: int | None = None
    init_design: str = "sobol"
    eta: float = 1e-3
    known_eta: float | None = 1e-5
    mc_samples: int = 64
    num_restarts: int = 4
    raw_samples: int = 256
    acq_maxiter: int = 40
    acq_maxls: int = 10
    fixed_noise: float | None = 1e-6
    fit_jitters: tuple[float, ...] = (1e-6, 1e-4)
    fit_maxiter: int = 200
    warm_start: bool = True
    warm_fit_maxiter: int = 30
    warm_fit_ftol: float | None = 1e-7
    refit_every: int = 1
    trust_region: bool = True
    tr_length_init: float = 0.8
    tr_length_min: float = 0.5 ** 7
    tr_length_max: float = 1.6
    tr_success_tol: int = 3
    tr_failure_tol: int | None = None
    tr_success_threshold: float = 1e-3
    tr_restart: str = "reset"
    tr_local_points: int | None = None
    tr_lengthscale_weights: bool = True
    tr_infeasible: bool = True
    tr_infeasible_length_min: float | None = 0.1
    tr_duplicate_tol: float | None = 1e-4
    tr_restart_explore: int = 0
    tr_tabu_radius: float = 0.2
    polish: bool = False
    polish_after: int = 0
    polish_gap: int = 10
    polish_max_evals: int = 100
    polish_maxiter: int = 200
    polish_ftol: float = 1e-10
    polish_margin: float = 1e-9
    polish_patience: int | None = 30
    polish_restore: bool = False
    polish_min_step: float | None = 1e-8
    polish_infeasible_start: bool = False
    polish_nudge: float = 0.01
    polish_off_init: bool = True
    polish_quantised: bool = True
    constraint_scale_init: bool = False
    converge_kkt_tol: float = 1e-4
    converge_active_tol: float = 1e-6
    converge_tr_length: float = 0.0625
    converge_restart: str = "reset"
    exploit_every: int = 2
    exploit_beta: float = 0.0
    exploit_tr_length: float | None = 0.1
    endgame_noise: float | None = None
    infer_noise: str = "never"
    inferred_noise_min: float = 1e-10
    endgame_local_points: int | None = None
    gp_mean: str = "constant"
    global_exploit_every: int = 0
    global_exploit_after_restarts: int = 1
    explore_every: int = 0
    constraint_infill: str = "probability"
    feasibility_exploit_every: int = 2
    feasibility_margin: float = 0.1
    feasibility_step: str = "optimum"
    feasibility_exploit_after: int = 10
    local_search: str = "cobyla"
    local_search_after: int = 2
    local_search_radius: float = 1e-3
    local_search_max_evals: int = 60
    local_search_patience: int = 60
    local_search_margin: float = 1e-12
    local_search_rechain: float = 1e-3
    local_search_length: float | None = None
    local_search_length_radius: float = 0.25
    local_search_length_solver: str | None = None
    local_search_wide_radius: float | None = None
    local_search_wide_max_evals: int | None = None
    local_search_cells: int = 2
    local_search_cell_radius: float = 0.05
    local_search_cell_tol: float = 2e-5
    local_search_cell_patience: int = 6
    local_search_rugged_noise: float | None = 2e-3
    local_search_rugged_after: int = 70
    local_search_rugged_radius: float = 0.2

    def __post_init__(self) -> None:
        if self.ts_candidates < 1:
            raise ValueError(f"need ts_candidates >= 1, got {self.ts_candidates}")
        if self.acquisition not in ACQUISITIONS:
            raise ValueError(f"acquisition must be one of {ACQUISITIONS}, got {self.acquisition!r}")
        if self.constraint_transform not in CONSTRAINT_TRANSFORMS:
            raise ValueError(f"constraint_transform must be one of {CONSTRAINT_TRANSFORMS}, "
                             f"got {self.constraint_transform!r}")
        if self.known_handling not in ("indicator", "hard"):
            raise ValueError(f"known_handling must be 'indicator' or 'hard', got {self.known_handling!r}")
        if self.init_design not in INIT_DESIGNS:
            raise ValueError(f"init_design must be one of {INIT_DESIGNS}, got {self.init_design!r}")
        if self.n_init is not None and self.n_init < 1:
            raise ValueError(f"n_init must be >= 1 (or None), got {self.n_init}")
        if not self.eta > 0 or (self.known_eta is not None and not self.known_eta > 0):
            raise ValueError(f"eta and known_eta must be > 0, got {self.eta}, {self.known_eta}")
        for name in ("mc_samples", "num_restarts", "raw_samples", "acq_maxiter", "acq_maxls", "fit_maxiter",
                     "warm_fit_maxiter", "refit_every", "tr_success_tol", "polish_max_evals", "polish_maxiter"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.tr_failure_tol is not None and self.tr_failure_tol < 1:
            raise ValueError(f"tr_failure_tol must be >= 1 (or None), got {self.tr_failure_tol}")
        if not (0 < self.tr_length_min <= self.tr_length_init <= self.tr_length_max):
            raise ValueError("need 0 < tr_length_min <= tr_length_init <= tr_length_max")
        lm = self.tr_infeasible_length_min
        if lm is not None and not lm > 0:
            raise ValueError(f"need tr_infeasible_length_min > 0 or None, got {lm}")
        if self.tr_restart not in TR_RESTARTS:
            raise ValueError(f"tr_restart must be one of {TR_RESTARTS}, got {self.tr_restart!r}")
        if not 0 < self.tr_tabu_radius < 1:
            raise ValueError(f"tr_tabu_radius must be in (0, 1), got {self.tr_tabu_radius}")
        if self.tr_local_points is not None and self.tr_local_points < 4:
            raise ValueError(f"tr_local_points must be >= 4 (or None), got {self.tr_local_points}")
        if self.endgame_local_points is not None and self.endgame_local_points < 4:
            raise ValueError(f"endgame_local_points must be >= 4 (or None), got {self.endgame_local_points}")
        if self.feasibility_exploit_every < 0:
            raise ValueError(f"feasibility_exploit_every must be >= 0, got {self.feasibility_exploit_every}")
        if self.global_exploit_every < 0 or self.global_exploit_after_restarts < 0:
            raise ValueError("global_exploit_every and global_exploit_after_restarts must be >= 0, got "
                             f"{self.global_exploit_every}, {self.global_exploit_after_restarts}")
        if self.explore_every < 0:
            raise ValueError(f"explore_every must be >= 0, got {self.explore_every}")
        if self.feasibility_exploit_after < 0:
            raise ValueError(f"feasibility_exploit_after must be >= 0, got {self.feasibility_exploit_after}")
        if self.feasibility_step not in ("most-feasible", "optimum"):
            raise ValueError(f"feasibility_step must be 'most-feasible' or 'optimum', got {self.feasibility_step!r}")
        if not self.feasibility_margin > 0:
            raise ValueError(f"feasibility_margin must be > 0, got {self.feasibility_margin}")
        if self.objective_tail is not None and not self.objective_tail >= 0:
            raise ValueError(f"objective_tail must be >= 0 (or None), got {self.objective_tail}")
        if self.exploit_tr_length is not None and not self.exploit_tr_length > 0:
            raise ValueError(f"exploit_tr_length must be > 0 (or None), got {self.exploit_tr_length}")
        if self.endgame_noise is not None and not self.endgame_noise > 0:
            raise ValueError(f"endgame_noise must be > 0 (or None), got {self.endgame_noise}")
        if self.constraint_infill not in CONSTRAINT_INFILLS:
            raise ValueError(f"constraint_infill must be one of {CONSTRAINT_INFILLS}, "
                             f"got {self.constraint_infill!r}")
        if self.gp_mean not in GP_MEANS:
            raise ValueError(f"gp_mean must be one of {GP_MEANS}, got {self.gp_mean!r}")
        if self.infer_noise not in NOISE_INFERENCE:
            raise ValueError(f"infer_noise must be one of {NOISE_INFERENCE}, got {self.infer_noise!r}")
        if not self.inferred_noise_min > 0:
            raise ValueError(f"inferred_noise_min must be > 0, got {self.inferred_noise_min}")
        if self.infer_noise != "never" and self.endgame_noise is not None:
            raise ValueError("endgame_noise fixes the noise that infer_noise infers: give one of them")
        if self.tr_restart_explore < 0:
            raise ValueError(f"tr_restart_explore must be >= 0, got {self.tr_restart_explore}")
        if self.tr_duplicate_tol is not None and not self.tr_duplicate_tol > 0:
            raise ValueError(f"tr_duplicate_tol must be > 0 (or None), got {self.tr_duplicate_tol}")
        if self.warm_fit_ftol is not None and not self.warm_fit_ftol > 0:
            raise ValueError(f"warm_fit_ftol must be > 0 (or None), got {self.warm_fit_ftol}")
        if self.fixed_noise is not None and not self.fixed_noise > 0:
            raise ValueError(f"fixed_noise must be > 0 (or None), got {self.fixed_noise}")
        if self.polish_after < 0 or self.polish_gap < 0 or self.tr_success_threshold < 0:
            raise ValueError("polish_after, polish_gap and tr_success_threshold must be >= 0")
        if self.polish_min_step is not None and not self.polish_min_step > 0:
            raise ValueError(f"polish_min_step must be > 0 (or None), got {self.polish_min_step}")
        if not 0 <= self.polish_nudge < 0.5:
            raise ValueError(f"polish_nudge must be in [0, 0.5), got {self.polish_nudge}")
        if not (self.polish_ftol > 0 and self.polish_margin >= 0):
            raise ValueError("need polish_ftol > 0 and polish_margin >= 0")
        if not (self.converge_kkt_tol > 0 and self.converge_active_tol >= 0):
            raise ValueError("need converge_kkt_tol > 0 and converge_active_tol >= 0")
        if self.converge_restart not in ("reset", "relocate"):
            raise ValueError(f"converge_restart must be 'reset' or 'relocate', got {self.converge_restart!r}")
        if not (self.tr_length_min < self.converge_tr_length <= self.tr_length_max):
            raise ValueError("need tr_length_min < converge_tr_length <= tr_length_max")
        if self.local_search not in LOCAL_SEARCHES:
            raise ValueError(f"local_search must be one of {LOCAL_SEARCHES}, got {self.local_search!r}")
        if self.local_search_after < 0 or self.local_search_max_evals < 1 or self.local_search_patience < 1:
            raise ValueError("need local_search_after >= 0, local_search_max_evals >= 1 and local_search_patience >= 1")
        if not (0 < self.local_search_radius < 0.5 and self.local_search_margin >= 0 and self.local_search_rechain >= 0):
            raise ValueError("need 0 < local_search_radius < 0.5, local_search_margin >= 0 and local_search_rechain >= 0")
        if self.local_search_length is not None and (self.local_search == "none" or not self.trust_region):
            raise ValueError("local_search_length needs local_search ('cobyla' or 'cobyqa') and the trust region")
        if self.local_search_length is not None and not 0 < self.local_search_length <= self.tr_length_max:
            raise ValueError(f"need 0 < local_search_length <= tr_length_max or None, got {self.local_search_length!r}")
        if self.local_search_length_solver not in (None, "cobyqa", "cobyla"):
            raise ValueError("local_search_length_solver must be None, 'cobyqa' or 'cobyla', got "
                             f"{self.local_search_length_solver!r}")
        if not 0 < self.local_search_length_radius <= 1:
            raise ValueError(f"need 0 < local_search_length_radius <= 1, got {self.local_search_length_radius!r}")
        if self.local_search_wide_radius is not None and not 0 < self.local_search_wide_radius < 0.5:
            raise ValueError(f"need 0 < local_search_wide_radius < 0.5 or None, got {self.local_search_wide_radius!r}")
        if (self.local_search_cells < 0 or not 0 < self.local_search_cell_radius < 0.5
                or not self.local_search_cell_tol > 0 or self.local_search_cell_patience < 1):
            raise ValueError("need local_search_cells >= 0, 0 < local_search_cell_radius < 0.5, "
                             "local_search_cell_tol > 0 and local_search_cell_patience >= 1, got "
                             f"{self.local_search_cells!r}, {self.local_search_cell_radius!r}, "
                             f"{self.local_search_cell_tol!r}, {self.local_search_cell_patience!r}")
        if self.local_search_rugged_noise is not None and not 0 < self.local_search_rugged_noise < 1:
            raise ValueError(f"need 0 < local_search_rugged_noise < 1 or None, got {self.local_search_rugged_noise!r}")
        if self.local_search_rugged_after < 3 or not 0 < self.local_search_rugged_radius < 0.5:
            raise ValueError("need local_search_rugged_after >= 3 and 0 < local_search_rugged_radius < 0.5, got "
                             f"{self.local_search_rugged_after!r}, {self.local_search_rugged_radius!r}")
        if self.local_search_wide_max_evals is not None and self.local_search_wide_max_evals < 1:
            raise ValueError(f"need local_search_wide_max_evals >= 1 or None, got {self.local_search_wide_max_evals!r}")
        object.__setattr__(self, "fit_jitters", tuple(float(j) for j in self.fit_jitters))
