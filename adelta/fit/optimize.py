"""One restart of a fit: Adam on range-normalised parameters over the
multi-scale loss schedule (paper section 8.2; the defaults of the paper's
reference implementation: Adam beta 0.9/0.999, eps 1e-8, learning rate
0.01 on range-normalised parameters).

Variables and ranges
    Each free parameter component i is optimised as
    ``x_i = (theta_i - lo_i) / w_i`` with ``w_i = hi_i - lo_i`` (``lo = 0``,
    ``w = 1`` for an unbounded component or a zero-width range).  A range
    is a constraint of the fit: after every step each bounded component is
    projected back into [lo, hi] (``Problem.clamp_vars``; a finite
    difference at a bound is one-sided), and a starting value outside its
    range is first clipped into it.  Frozen components are held as given.

Random variables (paper section 7.2)
    With ``random_vars`` (the default) every free Dirac component becomes
    ``theta_i + scale_i * u_i(pixel)``, u uniform in [-0.5, 0.5), a fresh
    draw per iteration (``EvalInputs.iteration``) from the restart's noise
    seed.  The scales are extra Adam variables, normalised the same way
    (``scale_i / w_i``), start at ``Problem.initial_scales(theta0)``
    (``adelta.sampling``, at each restart's starting values: 5% of the
    range where the image grid samples the component's edges, enough to
    reach a flip where it does not, such as a depth order; ``rv_scale`` /
    ``rv_overrides`` replace that) and are kept >= 0 after each step.
    They decay (paper 7.2: "at convergence ... so small that the random
    noise is not perceived"): each scale is kept under a ceiling, its
    start times ``max(0, 1 - p / NOISE_END)`` with p the fraction of the
    run done (iterations, or of the time to the deadline when that is
    further), so from ``NOISE_END`` (80%) on the fit is noise-free; a
    restart that meets the "converged" rule while noise is still on
    switches the noise off instead of stopping (the noise-free polish), and
    stops when it converges again.  A
    free Dirac component whose gradient was exactly 0 at every iteration of
    the first stage is named in ``RestartResult.no_gradient`` (``fit``
    warns).  Along a component the grid does not sample (``plateau``) the
    noiseless loss is flat until a flip: while a restart has one, a stage
    runs its whole budget (no stage patience), and at a stage's end the
    plateau components' moves are carried into the best point when they
    do not raise its L2 (a move of at least ``lr`` counts as progress for
    "converged").  Frozen Dirac components get
    scale 0 (no noise).  The logged loss never has noise.  The draws are
    the same on the numpy and OpenCL backends.

The flip search (``adelta.fit.flips``)
    Once the noise is off (the schedule's end, or the polish), a
    discontinuity that no pixel pair straddles (a depth order wrong over a
    whole overlap) has no edge on the grid, and no gradient moves it.  With
    ``--method adelta`` and random variables, at the start of the first
    stage of each cycle (and of each further full stage's cycle) that runs
    noise-free, and before a noise-free "converged" stop, the best point is
    searched for flips: each component the grid does not sample there
    (``adelta.sampling.sampled_components``) is moved alone along a ladder
    of fractions of its range, both ways, and the move with the lowest L2
    is kept when it lowers the best L2 by more than ``IMPROVE_TOL`` (a row
    of its own in the log; a flip found before a "converged" stop lets the
    restart go on).  Each point is searched once; ``RestartResult.flips``
    names the components moved.  ``FitConfig.flip_search=False``
    (``--no-flip-search``) turns it off.

Steps that know the image's scale
    Adam's step is about ``lr`` (1% of the range) per variable, whatever
    the image.  At the start of a restart and of every cycle of stages,
    each free Dirac component is rendered moved by one such step, and its
    step is capped so that the image's edges move at most about a pixel
    (``adelta.fit.stepscale``; a scale gets its parameter's cap).  A step
    that raises the stage objective (of the noiseless render) by more than
    ``REJECT_RISE`` (25%) is taken back and later steps are halved,
    growing back by 1.25x per kept step (to the full step at most).  A
    taken-back step still counts as an iteration: its row in the log is the
    point kept.  The best point is always a logged one, iteration 0
    included, so a fit never ends worse than where it started.

Pruning during the fit
    For a shader with ``@prunable`` blocks the programs are built
    ``switchable`` (``adelta.sema.lower.PRUNED_UNIFORM``: a block runs
    where its uniform is 0), so dropping a block builds nothing.  At the
    start of every cycle of stages after the first, ``Problem.prune``
    drops, best first, the blocks whose removal raises neither the
    noiseless L2 at the best point nor the whole multi-scale loss (all
    nine terms, the last stage's objective; ``adelta.fit.prune``); the rest of the restart fits without them,
    their Dirac components lose their noise, and
    ``RestartResult.pruned`` names them (the restart's loss is the pruned
    shader's).

Schedule
    ``--loss multiscale``: cycles of the 9 stages of ``PyramidLoss``, 5 of
    them (45 stages) when every stage gets at least ``MIN_STAGE_ITERS`` (8)
    iterations, fewer whole cycles otherwise, and below one cycle an evenly
    spread subset ending at the full stage (40 iterations: stages 0, 2, 4,
    6, 8).  Each stage gets the iterations left spread evenly over the
    stages left (``stage_budget``), so a stage that ends early passes its
    iterations on, and iterations left after the last planned stage go to
    further full stages.  Each stage starts from the best parameters so far
    (and their scales) with fresh Adam moments, and ends early after
    ``ceil(0.25 * budget)`` iterations in a row (at least 5) that did not
    improve its own objective.  ``--loss l2``: one stage of N iterations
    with the same patience (and further stages after it).

Stopping
    A restart runs its N = ``iters`` gradient steps ("iterations") unless
    its best L2 fell by less than ``IMPROVE_TOL`` (0.1%) over the last
    ``stale_window(N) = max(50, 20% of N)`` iterations, or has been below
    ``EXACT_L2`` (1e-10, an exact fit) for as long ("converged"), a
    time budget ends ("time budget"), Ctrl-C ("interrupted") or a
    non-finite value ("non-finite").  Without ``iters`` (None, the
    iterations follow the time budget) N is the restart's own estimate of
    its length, ``planned_iterations``: the steps so far plus those that
    fit in the rest of its share at the rate so far, recomputed at every
    stage (the stage plan and the "converged" window with it), so that a
    restart still improving over the last 20% of its share runs on.  ``RestartResult.stop_rule`` says
    which, in words.  ``FitConfig.early_stop=False`` (``--no-early-stop``)
    turns off the stage patience and "converged": exactly N steps run.

Time budget
    ``FitConfig.time_budget`` seconds count from the end of this process's
    kernel builds (``Problem.warm_up``: the noiseless and noisy renders and
    the gradient, built once) and of the first restart's random-variable
    analysis (``Problem.initial_scales``, which builds unit-seed gradient
    programs of its own), so compilation is never part of it;
    ``FitConfig.deadline`` is an absolute ``time.monotonic()`` limit.
    With ``iters`` the budget only stops a restart; without, restart k of
    ``FitConfig.restarts`` (run by ``FitConfig.jobs`` processes in index
    order) runs until ``budget_share``: the time its process has left
    spread evenly over the rounds of restarts still to come there, this
    one included, so time that a converged restart leaves goes to the
    later ones; its noise decays over that share.

Iterations
    One iteration is one gradient step followed by a noiseless render at
    the new parameters whose full-resolution L2 is logged.  The log of a
    restart has a row for iteration 0 (the starting point, no step) and
    one per step, and a further row at the same iteration where pruning
    or the plateau carry replaced the best point between stages, or the
    flip search did (its L2); "best" is always the lowest logged L2.

Gradient methods
    ``adelta`` / ``ad``: one gradient program over every free component
    (and scale), evaluated with ``reduce=True`` and seeded by the loss's
    adjoint dL/d(render): the whole gradient in one pass.
    ``fd``: central differences of the stage loss per Adam variable,
    ``+-step`` in normalised units (default 1e-3), with the same noise draw
    on both sides.  ``spsa``: one simultaneous +-1 perturbation of all Adam
    variables per iteration, step in normalised units (default 1e-2).

Non-finite values
    A NaN or infinity in any render or gradient raises ``NonFiniteError``
    naming the restart, iteration, what was non-finite and the parameter
    values; nothing is ever stepped with it.  (A calibration render that is
    non-finite only leaves that component's step uncapped.)
"""

from __future__ import annotations

import math
import time as _time

import numpy as np

from adelta.diagnostics import OptionError
from adelta.fit.config import (DEFAULT_LR, DEFAULT_STEPS, METHODS, FitConfig, NonFiniteError,  # noqa: F401
                               RestartResult, restart_seeds)
from adelta.fit.flips import flip_search
from adelta.fit.loss import l2
from adelta.fit.problem import Problem
from adelta.fit.schedule import (BUDGET_PLAN_ITERS, CYCLES, EXACT_L2, GROW, IMPROVE_TOL, NOISE_END,  # noqa: F401
                                 REJECT_RISE, SHRINK, Adam, budget_share, patience, planned_iterations,
                                 stage_budget, stage_plan, stage_schedule, stale_window)


# ------------------------------------------------------------------ one restart

class Control:
    """How a restart learns it should stop and reports progress.  The base
    class never stops early and reports nothing."""

    def should_stop(self) -> bool:
        return False

    def report(self, restart: int, iteration: int, seconds: float, loss: float, best: float,
               done: bool = False) -> None:
        pass


def optimise_restart(problem: Problem, restart: int, theta0: np.ndarray,
                     control: Control | None = None) -> RestartResult:
    """Run one restart from ``theta0`` (free components outside their
    range are first projected into it); never raises for Ctrl-C, a time
    budget or a non-finite value: the result says why it stopped and holds
    the best parameters found before that."""
    cfg = problem.config
    control = control or Control()
    t0 = _time.perf_counter()
    noise_seed, rng = restart_seeds(cfg.seed, restart)
    theta0 = problem.project(np.asarray(theta0, dtype=np.float64))
    log_it: list[int] = []
    log_s: list[float] = []
    log_l: list[float] = []
    state = {"theta": theta0, "scales": problem.scales0.copy(), "loss": math.inf, "image": None}
    silent = np.ones(problem.dirac_free.size, dtype=bool)   # no gradient yet, in the first stage
    no_gradient: tuple = ()
    steps = 0
    stages_run = 0
    stopped, rule = "iterations", f"iterations: all {cfg.iters} done"
    error = None
    init_loss = math.inf
    by_budget = cfg.follows_budget
    share_end = None   # by_budget: when this restart's share of the time budget ends
    total = cfg.iters if not by_budget else BUDGET_PLAN_ITERS   # planned iterations (by_budget: an estimate)
    window = stale_window(total)

    def log(it, loss):
        log_it.append(it)
        log_s.append(_time.perf_counter() - t0)
        log_l.append(loss)

    def halted() -> str | None:
        if control.should_stop():
            return "interrupted"
        end = share_end if share_end is not None else problem.deadline
        if end is not None and _time.monotonic() >= end:
            return "time budget"
        return None

    def more() -> bool:
        """Whether the restart may take another step by the iteration count
        (a budget-following one runs until its share ends or it converges)."""
        return by_budget or steps < cfg.iters

    noise_off = False   # the noise-free polish: set by the schedule's end or by convergence under noise
    nf = problem.free.size

    def noise_factor() -> float:
        """The ceiling of the scales, as a fraction of their start: 1 at
        the start, 0 from ``NOISE_END`` of the run (iterations or time)."""
        if noise_off:
            return 0.0
        if by_budget:
            p = (_time.monotonic() - m0) / (share_end - m0) if share_end > m0 else 1.0
        else:
            p = steps / cfg.iters
            if problem.deadline is not None and problem.deadline > m0:
                p = max(p, (_time.monotonic() - m0) / (problem.deadline - m0))
        return max(0.0, 1.0 - p / NOISE_END)

    # the flip search (adelta.fit.flips): once the noise is off, at most once per cycle of stages
    # and before a noise-free "converged" stop, from the best point (each point searched once)
    flips_on = cfg.flip_search and cfg.method == "adelta" and problem.random_vars
    searched: set = set()
    flipped: list = []
    searched_cycle = -1

    def try_flips() -> bool:
        nonlocal state
        key = state["theta"].tobytes()
        if key in searched:
            return False
        searched.add(key)
        theta, loss, img, moved = flip_search(problem, state["theta"], state["loss"], (restart, steps))
        if not moved:
            return False
        searched.add(theta.tobytes())
        state = {"theta": theta, "scales": state["scales"], "loss": loss, "image": img}
        log(steps, loss)   # the flipped best: a row of its own at this iteration
        flipped.extend(moved)
        return True

    def capped(z):
        """Adam variables with each scale under its ceiling."""
        if not problem.random_vars:
            return z
        ceiling = scales_start[problem.rv] * noise_factor() / problem.width_norm[problem.rv]
        return np.concatenate([z[:nf], np.minimum(z[nf:], ceiling)])

    try:
        problem.use_pruned(frozenset())
        problem.warm_up(theta0)  # kernels built before the clock (and the time budget) starts
        state["scales"] = problem.initial_scales(theta0)
        scales_start = state["scales"].copy()
        problem.start_budget()
        t0 = _time.perf_counter()
        m0 = _time.monotonic()
        if by_budget:
            if problem.deadline is None:
                raise OptionError("time_budget", " is needed when iters is None (the iterations follow it)")
            share_end = budget_share(restart, cfg.restarts, cfg.jobs, m0, problem.deadline)
        img = problem.render(theta0, ctx=(restart, 0))
        init_loss = problem.l2.value(img)
        state.update(loss=init_loss, image=img)
        log(0, init_loss)
        control.report(restart, 0, log_s[-1], init_loss, init_loss)
        plan = stage_plan(total, problem.loss.n_stages)
        per_cycle = min(len(plan), problem.loss.n_stages)
        adam = Adam(problem.n_vars, lr=cfg.lr)
        caps = np.full(problem.n_vars, cfg.lr)
        progress_best, progress_step = init_loss, 0   # the "converged" rule's reference
        trust = 1.0   # the step's factor (REJECT_RISE), kept from stage to stage
        k = 0
        while more():
            if (reason := halted()) is not None:
                stopped = reason
                break
            if by_budget and steps > 0:   # the length of the rest, at the rate so far
                now = _time.monotonic()
                total = max(steps + 1, planned_iterations(steps, now - m0, share_end - now))
                plan = stage_plan(total, problem.loss.n_stages)
                window = stale_window(total)
            if k < len(plan):   # the plan, then (iterations left after early stage ends) full stages
                stage, stages_left = plan[k], len(plan) - k
            else:
                stage, stages_left = problem.loss.n_stages - 1, 1
            budget = min(stage_budget(total - steps, stages_left), max(1, total - steps))
            if k > 0 and k % per_cycle == 0 and problem.shader.prunable:
                # between cycles: blocks whose removal raises neither the L2 nor the multi-scale loss go
                if problem.prune(state["theta"]):
                    img = problem.render(state["theta"], ctx=(restart, steps))
                    gone = problem.dropped_components()
                    scales_start[gone] = 0.0
                    state = dict(state, loss=problem.l2.value(img), image=img,
                                 scales=np.where(np.isin(np.arange(state["scales"].size), gone), 0.0,
                                                 state["scales"]))
                    problem.plateau = np.setdiff1d(problem.plateau, gone)
                    log(steps, state["loss"])   # the pruned best: a row of its own at this iteration
            if flips_on and k > 0 and searched_cycle != k // per_cycle and noise_factor() == 0.0:
                searched_cycle = k // per_cycle
                if try_flips():
                    progress_best, progress_step = state["loss"], steps
            theta_base, scales_base = state["theta"], state["scales"]
            if k % per_cycle == 0 or k >= len(plan):
                caps = problem.step_caps(theta_base, cfg.lr, (restart, steps))
                adam.lr = np.minimum(cfg.lr, caps)
            k += 1
            stages_run += 1
            z_base = problem.to_vars(theta_base, scales_base)
            z = z_base
            stage_best = current = problem.loss.value(state["image"], stage)
            current_loss = state["loss"]
            # a stage along a plateau (unsampled components) does not improve its objective until
            # a flip: it runs its whole budget
            wait = budget if problem.plateau.size and noise_factor() > 0 else patience(budget)
            since = 0
            adam.reset()
            for _ in range(budget):
                z = capped(z)
                theta, scales = problem.from_vars(z, theta_base, scales_base, z_base)
                g = problem.gradient(theta, scales, stage, noise_seed, steps, rng, (restart, steps))
                if k == 1:
                    silent &= g[problem.dirac_free] == 0
                z_new = capped(problem.clamp_vars(z + trust * np.clip(adam.step(z, g) - z, -caps, caps)))
                steps += 1
                theta, scales = problem.from_vars(z_new, theta_base, scales_base, z_base)
                img = problem.render(theta, ctx=(restart, steps))
                loss = problem.l2.value(img)
                objective = loss if problem.loss is problem.l2 else problem.loss.value(img, stage)
                if objective > current * (1.0 + REJECT_RISE) + 1e-12:
                    trust *= SHRINK            # taken back: the point stays where it was
                    loss, objective = current_loss, current
                else:
                    z, current, current_loss = z_new, objective, loss
                    trust = min(1.0, trust * GROW)
                    if loss < state["loss"]:
                        state = {"theta": theta, "scales": scales, "loss": loss, "image": img}
                log(steps, loss)
                if state["loss"] < progress_best * (1.0 - IMPROVE_TOL) and progress_best > EXACT_L2:
                    progress_best, progress_step = state["loss"], steps
                control.report(restart, steps, log_s[-1], loss, state["loss"])
                if objective < stage_best:
                    stage_best, since = objective, 0
                else:
                    since += 1
                if halted() is not None:
                    break
                if cfg.early_stop and (since >= wait or steps - progress_step >= window):
                    break
            if problem.plateau.size:   # keep the moves along unsampled components that cost nothing
                theta_end, scales_end = problem.from_vars(z, theta_base, scales_base, z_base)
                carried, carried_scales = state["theta"].copy(), state["scales"].copy()
                carried[problem.plateau] = theta_end[problem.plateau]
                carried_scales[problem.plateau] = scales_end[problem.plateau]
                if not np.array_equal(carried, state["theta"]):
                    img = problem.render(carried, ctx=(restart, steps))
                    loss = problem.l2.value(img)
                    if loss <= state["loss"]:
                        moved = np.abs(carried - state["theta"])[problem.plateau] / problem.width_norm[problem.plateau]
                        if moved.max() >= cfg.lr:   # a move towards a flip is progress ("converged" waits)
                            progress_step = steps
                        state = {"theta": carried, "scales": carried_scales, "loss": loss, "image": img}
                        log(steps, loss)   # the carried best: a row of its own at this iteration
            if k == 1:
                names = problem.layout.component_names
                no_gradient = tuple(names[problem.free[j]] for j in problem.dirac_free[silent])
            if cfg.early_stop and steps - progress_step >= window and more():
                if problem.random_vars and noise_factor() > 0:
                    noise_off, progress_step = True, steps   # converged under noise: polish without it
                    continue
                if flips_on and try_flips():   # a flip found: the fit goes on from it
                    progress_best, progress_step = state["loss"], steps
                    continue
                stopped = "converged"
                if state["loss"] < EXACT_L2:
                    rule = (f"converged: the best L2 ({state['loss']:.1e}) has been below {EXACT_L2:g} "
                            f"(an exact fit) for the last {steps - progress_step} iterations")
                else:
                    rule = (f"converged: the best L2 fell by less than {IMPROVE_TOL:.1%} in the last "
                            f"{window} iterations")
                break
        if stopped == "iterations" and (by_budget or steps < cfg.iters) and (reason := halted()) is not None:
            stopped = reason
    except KeyboardInterrupt:
        stopped = "interrupted"
    except NonFiniteError as exc:
        stopped = "non-finite"
        error = exc.message
    of = "" if by_budget else f" of {cfg.iters}"
    if stopped == "time budget":
        rule = (f"time budget: {steps} iterations in this restart's share of it" if by_budget else
                f"time budget: {steps}{of} iterations in the time given")
    elif stopped == "interrupted":
        rule = f"interrupted after {steps}{of} iterations"
    elif stopped == "non-finite":
        rule = f"non-finite value after {steps} iterations"
    seconds = _time.perf_counter() - t0
    try:
        control.report(restart, steps, seconds, log_l[-1] if log_l else math.inf, state["loss"], done=True)
    except KeyboardInterrupt:
        stopped = "interrupted"
        rule = f"interrupted after {steps}{of} iterations"
    return RestartResult(restart=restart, theta=state["theta"], scales=state["scales"], loss=state["loss"],
                         init_loss=init_loss, iterations=steps, seconds=seconds,
                         log_iteration=np.array(log_it, dtype=np.int64), log_seconds=np.array(log_s),
                         log_loss=np.array(log_l), stopped=stopped, stages=stages_run, error=error,
                         stop_rule=rule, no_gradient=no_gradient,
                         pruned=tuple(sorted(problem.pruned, key=problem._label_order)),
                         flips=tuple(flipped))


def full_l2(problem: Problem, theta) -> float:
    """The spec's L2 of ``theta`` against the problem's target."""
    return l2(problem.render(theta), problem.target)
