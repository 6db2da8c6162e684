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
    or the plateau carry replaced the best point between stages (its L2);
    "best" is always the lowest logged L2.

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
from dataclasses import dataclass

import numpy as np

from adelta.diagnostics import AdeltaError
from adelta.runtime.backend import EvalInputs
from adelta.fit.loss import L2Loss, make_loss, l2
from adelta.ir.ops import Op
from adelta.transform.gradient import Wrt

METHODS = ("adelta", "ad", "fd", "spsa")
DEFAULT_STEPS = {"fd": 1e-3, "spsa": 1e-2}
CYCLES = 5
PATIENCE = 0.25
STALE_STAGES = 9
DEFAULT_LR = 0.01


class NonFiniteError(AdeltaError):
    """A render or gradient had NaN or infinite values."""


# ------------------------------------------------------------------ Adam

class Adam:
    """Adam (Kingma and Ba) with the paper's defaults; ``lr`` may be one
    rate per variable."""

    def __init__(self, n: int, lr=DEFAULT_LR, beta1: float = 0.9, beta2: float = 0.999,
                 eps: float = 1e-8):
        self.n = int(n)
        self.lr = np.broadcast_to(np.asarray(lr, dtype=np.float64), (self.n,)).copy()
        self.beta1, self.beta2, self.eps = float(beta1), float(beta2), float(eps)
        self.reset()

    def reset(self) -> None:
        self.m = np.zeros(self.n)
        self.v = np.zeros(self.n)
        self.t = 0

    def step(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The new x after one step along gradient g (x is not modified)."""
        g = np.asarray(g, dtype=np.float64)
        self.t += 1
        self.m = self.beta1 * self.m + (1.0 - self.beta1) * g
        self.v = self.beta2 * self.v + (1.0 - self.beta2) * g * g
        mhat = self.m / (1.0 - self.beta1 ** self.t)
        vhat = self.v / (1.0 - self.beta2 ** self.t)
        return np.asarray(x, dtype=np.float64) - self.lr * mhat / (np.sqrt(vhat) + self.eps)


# ------------------------------------------------------------------ schedule

MIN_STAGE_ITERS = 8      # a stage shorter than this is mostly Adam's warm-up
STALE_FRACTION = 0.2     # the reference's 9 stale stages of 44 iterations, of 2000
MIN_STALE_ITERS = 50
IMPROVE_TOL = 1e-3       # a new best counts as progress when 0.1% lower ...
EXACT_L2 = 1e-10         # ... and above this L2 (an RMS error of 1e-5, 400x below an 8-bit step):
                         # an exact fit has nothing left to converge to
REJECT_RISE = 0.25       # a step that raises the stage objective by more is taken back ...
SHRINK = 0.5             # ... and the steps shrink by this factor,
CALIBRATION_TRIES = 3    # renders per Dirac component to find its one-pixel step
GROW = 1.25              # growing back by this factor (to at most 1) per kept step
NOISE_END = 0.8          # the random-variable scales' ceiling reaches 0 at this fraction of a run


def stage_plan(iters: int, n_stages: int, cycles: int = CYCLES) -> list[int]:
    """The loss stage of each planned stage of a run of ``iters``
    iterations: ``cycles`` cycles of the ``n_stages`` stages, fewer whole
    cycles when stages would get under ``MIN_STAGE_ITERS`` iterations, and
    below one cycle an evenly spread subset that ends at the last stage."""
    if n_stages <= 1:
        return [0]
    m = min(n_stages * cycles, max(1, int(iters) // MIN_STAGE_ITERS))
    if m >= n_stages:
        return [k % n_stages for k in range((m // n_stages) * n_stages)]
    if m == 1:
        return [n_stages - 1]
    return [round(j * (n_stages - 1) / (m - 1)) for j in range(m)]


def stage_budget(remaining: int, stages_left: int) -> int:
    """Iterations of the next stage: what is left, spread evenly over the
    stages left (so that a stage that ends early passes its iterations on)."""
    return max(1, -(-int(remaining) // max(1, int(stages_left))))


def stage_schedule(iters: int, n_stages: int, cycles: int = CYCLES) -> list[tuple[int, int]]:
    """(loss stage, iteration budget) of each planned stage when no stage
    ends early."""
    plan = stage_plan(iters, n_stages, cycles)
    out, left = [], int(iters)
    for k, stage in enumerate(plan):
        b = min(left, stage_budget(left, len(plan) - k)) if left > 0 else 1
        out.append((stage, b))
        left -= b
    return out


MIN_PATIENCE = 5  # iterations; the reference's 25% assumes ~44-iteration stages (2000 iterations)


def patience(budget: int) -> int:
    return min(budget, max(MIN_PATIENCE, math.ceil(PATIENCE * budget)))


def stale_window(iters: int) -> int:
    """Iterations without a new best (``IMPROVE_TOL``) after which a run
    has converged."""
    return max(MIN_STALE_ITERS, math.ceil(STALE_FRACTION * int(iters)))


BUDGET_PLAN_ITERS = MIN_STAGE_ITERS * 9 * CYCLES   # the provisional length of a budget-following restart


def budget_share(restart: int, restarts: int, jobs: int, now: float, deadline: float) -> float:
    """When restart ``restart`` (of ``restarts``, run by ``jobs`` processes
    in index order) must stop, starting at ``now``: the time left to
    ``deadline`` spread evenly over the rounds of restarts still to run in
    this process, this one included (``ceil((restarts - restart) / jobs)``),
    so that a restart that stops early passes its time on."""
    rounds = max(1, -(-(int(restarts) - int(restart)) // max(1, int(jobs))))
    return now + max(0.0, deadline - now) / rounds


def planned_iterations(steps: int, elapsed: float, left: float) -> int:
    """A budget-following restart's estimate of its whole length: the
    ``steps`` done in ``elapsed`` seconds plus as many more as fit in the
    ``left`` seconds of its share at the rate so far (calibration and
    pruning included); ``BUDGET_PLAN_ITERS`` before the first step."""
    if steps <= 0 or elapsed <= 0.0:
        return BUDGET_PLAN_ITERS
    return int(steps + max(0.0, left) * steps / elapsed)


# ------------------------------------------------------------------ config

@dataclass(frozen=True)
class FitConfig:
    """Everything one restart needs besides the target (picklable)."""

    shader_path: str
    size: tuple[int, int]
    iters: int | None = 400         # None: each restart runs for its share of ``time_budget``
    method: str = "adelta"
    random_vars: bool = True
    lr: float = DEFAULT_LR
    loss: str = "multiscale"
    step: float | None = None
    backend: str = "numpy"
    time: float = 0.0
    fp64: bool = False
    frozen: tuple[int, ...] = ()
    seed: int = 0
    deadline: float | None = None  # time.monotonic() value; None: no time budget
    time_budget: float | None = None  # seconds, counted from the end of this process's kernel builds
    early_stop: bool = True         # stage patience and the "converged" rule
    rv_scale: float | None = None   # None: chosen per component (adelta.sampling)
    rv_overrides: tuple = ()        # ((parameter or component name, fraction), ...)
    restarts: int = 1               # restarts of the fit and ...
    jobs: int = 1                   # ... processes running them: how a time budget is shared

    @property
    def follows_budget(self) -> bool:
        """True when the iterations follow the time budget (no ``iters``)."""
        return self.iters is None

    @property
    def dtype(self):
        return np.float64 if self.fp64 else np.float32

    @property
    def fd_step(self) -> float:
        return DEFAULT_STEPS.get(self.method, 1e-3) if self.step is None else float(self.step)


def restart_seeds(seed: int, restart: int) -> tuple[int, np.random.Generator]:
    """The noise seed (uint32) and the SPSA generator of a restart."""
    noise = int(np.random.SeedSequence([int(seed), int(restart), 0x6E6F]).generate_state(1)[0])
    return noise, np.random.default_rng([int(seed), int(restart), 0x5350])


@dataclass
class RestartResult:
    restart: int
    theta: np.ndarray            # best parameters, flat, parameter units
    scales: np.ndarray           # their random-variable scales, parameter units
    loss: float                  # best full-resolution L2 (no noise)
    init_loss: float
    iterations: int              # gradient steps taken
    seconds: float
    log_iteration: np.ndarray    # int, one row per logged evaluation
    log_seconds: np.ndarray
    log_loss: np.ndarray
    stopped: str  # iterations | converged | time budget | interrupted | non-finite
    stages: int = 0
    error: str | None = None     # the NonFiniteError message, when stopped == "non-finite"
    stop_rule: str = ""          # the rule that stopped it, in words
    no_gradient: tuple = ()      # free Dirac components with a gradient of 0 all through stage 1
    pruned: tuple = ()           # @prunable labels dropped during the restart (``theta``'s loss is without them)


# ------------------------------------------------------------------ the problem

class Problem:
    """A shader, a target and the compiled programs of one fit, in one
    process (each pool worker builds its own)."""

    def __init__(self, config: FitConfig, target: np.ndarray, shader=None):
        from adelta.api import DEFAULT_RV_SCALE, Shader
        from adelta.runtime.backend import get_backend
        if config.method not in METHODS:
            raise AdeltaError(f"unknown method '{config.method}' (choose {', '.join(METHODS)})")
        self.config = config
        self.shader = shader if shader is not None else Shader.load(config.shader_path)
        if self.shader.prunable:   # blocks dropped during the fit by a switch (``use_pruned``)
            self.shader = Shader.load(config.shader_path, switchable=True)
        self.width, self.height = config.size
        target = np.asarray(target, dtype=np.float64)
        if target.shape != (self.height, self.width, 3):
            raise ValueError(f"target shape {target.shape} does not match size {config.size}")
        # Backends work bottom row first; so does every array in here.
        self.target = np.ascontiguousarray(target[::-1])
        self.loss = make_loss(config.loss, self.target)
        self.l2 = self.loss if isinstance(self.loss, L2Loss) else L2Loss(self.target)
        try:
            self.backend = get_backend(config.backend)
        except ImportError as exc:
            raise AdeltaError(f"the {config.backend} backend is not available ({exc}); "
                              "try --backend numpy") from None
        self.dtype = config.dtype
        self._seeds = None   # ``_seed_planes``
        self._base_uniforms = self.shader.uniforms(self.width, self.height, config.time)
        self.uniforms = dict(self._base_uniforms)

        layout = self.shader.layout
        self.layout = layout
        n = layout.size
        lo, hi = layout.lo_hi()
        width = hi - lo
        bounded = np.isfinite(width) & (width > 0)
        self.lo = np.where(bounded, lo, 0.0)
        self.width_norm = np.where(bounded, width, 1.0)
        self.range_lo = np.where(np.isfinite(lo), lo, -np.inf)   # the constraints of the fit
        self.range_hi = np.where(np.isfinite(hi), hi, np.inf)
        frozen = set(config.frozen)
        self.free = np.array([i for i in range(n) if i not in frozen], dtype=int)
        dirac = set(self.shader.dirac_components)
        # random variables where the program can take them (never on ray-marched
        # parameters: a shader whose Dirac parameters are all marched fits without)
        noisy = set(self.shader.random_variable_components)
        self.rv = np.array([i for i in self.free if i in noisy], dtype=int) if config.random_vars \
            else np.zeros(0, dtype=int)
        self.random_vars = self.rv.size > 0
        rv_scale = DEFAULT_RV_SCALE if config.rv_scale is None else config.rv_scale
        defaults = self.shader.default_scales(rv_scale, config.rv_overrides)
        self.scales0 = np.zeros(n)   # for building the kernels; a restart starts at initial_scales
        self.plateau = np.zeros(0, dtype=int)   # set by initial_scales
        self.scales0[self.rv] = defaults[self.rv]
        self.n_vars = self.free.size + self.rv.size
        nf = self.free.size
        self.dirac_free = np.array([j for j, i in enumerate(self.free) if i in dirac], dtype=int)
        # the Adam variable of each scale's parameter (a scale's step is capped like it)
        self.rv_owner = np.array([int(np.nonzero(self.free == i)[0][0]) for i in self.rv], dtype=int)
        zlo = (self.range_lo[self.free] - self.lo[self.free]) / self.width_norm[self.free]
        zhi = (self.range_hi[self.free] - self.lo[self.free]) / self.width_norm[self.free]
        self.z_lo = np.concatenate([zlo, np.zeros(self.rv.size)])
        self.z_hi = np.concatenate([zhi, np.full(self.rv.size, np.inf)])
        self._budget_end = None  # set when the kernels are built (``start_budget``)

        self.pruned: frozenset = frozenset()     # the blocks this restart dropped (``use_pruned``)
        self._dirac_without: dict = {}           # pruned labels -> Dirac components still read
        self._coarse = None                      # ``prune``'s multi-scale measure
        self._cached = None  # (theta bytes, image) of the last noiseless render
        self.forward = self.shader.program
        self.noisy_forward = self.shader.forward_program(True) if self.random_vars else self.forward
        self.grad_program = None
        wrt = [Wrt(Op.PARAM, int(i)) for i in self.free] + [Wrt(Op.SCALE, int(i)) for i in self.rv]
        self.grad_names = [w.name for w in wrt]
        if config.method in ("adelta", "ad") and self.n_vars:
            self.grad_program = self.shader.gradient_program(wrt, config.method, self.random_vars)

    def use_pruned(self, labels) -> None:
        """Fit without the ``@prunable`` blocks ``labels`` from now on: their
        switches on (the programs are built once, ``switchable``)."""
        from adelta.sema.lower import PRUNED_UNIFORM
        self.pruned = frozenset(labels)
        self.uniforms = dict(self._base_uniforms)
        self.uniforms.update({PRUNED_UNIFORM + label: 1.0 for label in self.pruned})
        self._cached = None

    def prune(self, theta) -> list[str]:
        """Between stages: drop further ``@prunable`` blocks whose removal
        raises neither the noiseless L2 at ``theta`` nor the whole
        multi-scale loss (``adelta.fit.prune.best_first_prune``, with the
        blocks already dropped), and fit without them from now on.
        Returns the labels newly dropped."""
        if not self.shader.prunable:
            return []
        from adelta.fit.loss import PyramidLoss
        from adelta.fit.prune import best_first_prune
        if self._coarse is None:
            self._coarse = self.loss if isinstance(self.loss, PyramidLoss) else PyramidLoss(self.target)
        theta = np.asarray(theta, dtype=np.float64)
        before = self.pruned

        def measures(img) -> np.ndarray:
            return np.array([self.l2.value(img), self._coarse.value(img, self._coarse.n_stages - 1)])

        def loss_of(labels):
            self.use_pruned(labels)
            try:
                return measures(self.render(theta))
            except NonFiniteError:
                return np.full(2, math.inf)

        try:
            base = loss_of(before)
            labels, _ = best_first_prune([x for x, _ in self.shader.prunable], loss_of, base,
                                         sorted(before, key=self._label_order))
        finally:
            self.use_pruned(before)
        self.use_pruned(labels)
        return [x for x in labels if x not in before]

    def _label_order(self, label) -> int:
        return [x for x, _ in self.shader.prunable].index(label)

    def dropped_components(self) -> np.ndarray:
        """Dirac components that only the dropped blocks read."""
        if self.pruned not in self._dirac_without:
            from adelta.api import Shader
            self._dirac_without[self.pruned] = set(
                Shader.load(self.config.shader_path, pruned=self.pruned).dirac_components)
        now = self._dirac_without[self.pruned]
        return np.array([i for i in self.shader.dirac_components if i not in now], dtype=int)

    def initial_scales(self, theta) -> np.ndarray:
        """The random-variable scales a restart from ``theta`` starts with
        (``adelta.sampling.initial_scales`` on the free Dirac components,
        evaluated on this problem's backend)."""
        self.plateau = np.zeros(0, dtype=int)
        if not self.random_vars:
            return self.scales0.copy()
        from adelta.sampling import initial_scales, sampled_components
        size = (self.width, self.height)
        sampled = sampled_components(self.shader, size, theta, self.rv, self.config.backend, self.config.time)
        # components the grid does not sample: the noiseless loss is flat along them until a flip
        self.plateau = np.array([i for i, s in sampled.items() if not s], dtype=int)
        scales = initial_scales(self.shader, size, theta, self.config.rv_scale,
                                self.config.rv_overrides, components=self.rv,
                                backend=self.config.backend, time=self.config.time, sampled=sampled)
        out = np.zeros(self.layout.size)
        out[self.rv] = scales[self.rv]
        return out

    # -------------------------------------------------------------- variables

    def to_vars(self, theta: np.ndarray, scales: np.ndarray) -> np.ndarray:
        x = (theta[self.free] - self.lo[self.free]) / self.width_norm[self.free]
        s = scales[self.rv] / self.width_norm[self.rv]
        return np.concatenate([x, s])

    def from_vars(self, z: np.ndarray, theta_base: np.ndarray, scales_base: np.ndarray | None = None,
                  z_base: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Parameters and scales at Adam variables ``z``.  Relative to a
        base point (``z_base`` = ``to_vars(theta_base, scales_base)``) when
        given, so that a variable that did not move gives back its value
        bit for bit (no round trip through the normalisation)."""
        theta = np.array(theta_base, dtype=np.float64)
        nf = self.free.size
        scales = np.zeros(self.layout.size)
        if z_base is None:
            theta[self.free] = self.lo[self.free] + z[:nf] * self.width_norm[self.free]
            scales[self.rv] = z[nf:] * self.width_norm[self.rv]
        else:
            dz = np.asarray(z) - z_base
            theta[self.free] += dz[:nf] * self.width_norm[self.free]
            scales[self.rv] = scales_base[self.rv] + dz[nf:] * self.width_norm[self.rv]
        scales[self.rv] = np.maximum(scales[self.rv], 0.0)
        return self.project(theta), scales

    def project(self, theta: np.ndarray) -> np.ndarray:
        """``theta`` with every free component clipped into its declared
        range (values already inside are returned bit for bit)."""
        theta = np.array(theta, dtype=np.float64)
        theta[self.free] = np.clip(theta[self.free], self.range_lo[self.free], self.range_hi[self.free])
        return theta

    def clamp_vars(self, z: np.ndarray) -> np.ndarray:
        """Adam variables projected onto the constraints: bounded
        components inside their range, scales >= 0."""
        return np.clip(np.asarray(z, dtype=np.float64), self.z_lo, self.z_hi)

    def step_caps(self, theta, lr: float, ctx=(0, 0)) -> np.ndarray:
        """The largest step of each Adam variable (normalised units): ``lr``,
        or less for a free Dirac component whose step of ``lr`` would move an
        edge more than ``stepscale.MAX_EDGE_PX`` pixels (measured by
        rendering it moved; see ``adelta.fit.stepscale``).  A scale gets its
        parameter's cap."""
        from adelta.fit.stepscale import MAX_EDGE_PX, edge_motion
        caps = np.full(self.n_vars, float(lr))
        if self.dirac_free.size == 0:
            return caps
        theta = np.asarray(theta, dtype=np.float64)
        base = self.render(theta, ctx=ctx)
        for j in self.dirac_free:
            i = self.free[j]
            step = float(lr)
            for _ in range(CALIBRATION_TRIES):   # a move past a shape's own width is underestimated
                h = step * self.width_norm[i]
                moved = theta.copy()
                moved[i] = theta[i] + h if theta[i] + h <= self.range_hi[i] else theta[i] - h
                try:
                    d = edge_motion(base, self.render(moved, ctx=ctx))
                except NonFiniteError:
                    break  # a point the fit may never visit: keep the step found so far
                if d <= MAX_EDGE_PX:
                    break
                step *= MAX_EDGE_PX / d
                if d <= 1.5 * MAX_EDGE_PX:
                    break
            caps[j] = min(float(lr), step)
        caps[self.free.size:] = caps[self.rv_owner]
        self._cached = (theta.tobytes(), base)
        return caps

    # -------------------------------------------------------------- evaluation

    def _where(self, ctx: tuple[int, int]) -> str:
        return f"restart {ctx[0]}, iteration {ctx[1]}"

    def describe(self, theta) -> str:
        parts = []
        for name, value in self.layout.values_dict(theta).items():
            parts.append(f"{name} = {value}")
        return ", ".join(parts)

    def render(self, theta, scales=None, noise_seed: int = 0, iteration: int = 0,
               ctx: tuple[int, int] = (0, 0)) -> np.ndarray:
        """HxWx3 float64, bottom row first; noise when ``scales`` is given."""
        noisy = scales is not None and self.random_vars
        key = np.asarray(theta, dtype=np.float64).tobytes()
        if not noisy and self._cached is not None and self._cached[0] == key:
            return self._cached[1]
        program = self.noisy_forward if noisy else self.forward
        img = self._evaluate(program, theta, scales if noisy else None, noise_seed, iteration, ctx)
        if not noisy:
            self._cached = (key, img)
        return img

    def _evaluate(self, program, theta, scales=None, noise_seed: int = 0, iteration: int = 0,
                  ctx: tuple[int, int] = (0, 0)) -> np.ndarray:
        """``program``'s image at ``theta`` (HxWx3 float64, bottom row first);
        ``NonFiniteError`` on NaN/Inf."""
        noisy = scales is not None
        inputs = EvalInputs(params=np.asarray(theta, dtype=np.float64), uniforms=self.uniforms,
                            scales=np.asarray(scales, dtype=np.float64) if noisy else None,
                            seed=noise_seed, iteration=iteration)
        out = self.backend.evaluate(program, self.width, self.height, inputs, dtype=self.dtype)
        img = np.stack([out["r"], out["g"], out["b"]], axis=-1).astype(np.float64)
        if not np.isfinite(img).all():
            bad = ~np.isfinite(img).all(axis=-1)
            ys, xs = np.nonzero(bad)
            y_top = self.height - 1 - int(ys[0])
            raise NonFiniteError(
                f"{self._where(ctx)}: the {'noisy ' if noisy else ''}render has NaN or infinite "
                f"values at {int(bad.sum())} of {bad.size} pixels (first at x={int(xs[0])}, "
                f"y={y_top} from the top) with parameters {self.describe(theta)}")
        return img

    def warm_up(self, theta) -> None:
        """Build the kernels (render and gradient) once, so that a restart's
        clock measures optimisation, not compilation (PoCL caches them)."""
        if getattr(self, "_warm", False):
            return
        self._warm = True
        theta = np.asarray(theta, dtype=np.float64)
        try:
            self.render(theta, ctx=(-1, 0))
            if self.random_vars:
                self.render(theta, self.scales0, 0, 0, (-1, 0))
            if self.config.method in ("adelta", "ad") and self.n_vars:
                self.gradient(theta, self.scales0, 0, 0, 0, np.random.default_rng(0), (-1, 0))
        except NonFiniteError:
            pass  # the kernels are built; the restart reports the values itself
        finally:
            self._cached = None

    def start_budget(self) -> None:
        """Start this process's time budget (once): after ``warm_up`` and the
        first restart's ``initial_scales``, whose analysis builds programs of
        its own (the unit-seed gradients of ``adelta.sampling``)."""
        if self._budget_end is None:
            self._budget_end = _time.monotonic()

    @property
    def deadline(self) -> float | None:
        """When restarts must stop (``time.monotonic()``): ``config.deadline``,
        or ``config.time_budget`` seconds after this process built its
        kernels, whichever is earlier; None without either."""
        ends = [self.config.deadline]
        if self.config.time_budget is not None and self._budget_end is not None:
            ends.append(self._budget_end + float(self.config.time_budget))
        ends = [e for e in ends if e is not None]
        return min(ends) if ends else None

    def _seed_planes(self) -> dict[str, np.ndarray]:
        """dL/d(colour) planes, kept across iterations and allocated as the
        backend reads them in place (``input_array``)."""
        if self._seeds is None:
            self._seeds = {c: self.backend.input_array((self.height, self.width), self.dtype) for c in "rgb"}
        return self._seeds

    def gradient(self, theta, scales, stage: int, noise_seed: int, iteration: int,
                 rng: np.random.Generator, ctx) -> np.ndarray:
        """dLoss_stage / dz for the Adam variables z at (theta, scales)."""
        method = self.config.method
        if self.n_vars == 0:
            return np.zeros(0)
        if method in ("adelta", "ad"):
            img = self.render(theta, scales, noise_seed, iteration, ctx)
            _, gimg = self.loss.value_and_grad(img, stage)
            seeds = self._seed_planes()
            for k, c in enumerate("rgb"):
                np.copyto(seeds[c], gimg[:, :, k], casting="same_kind")
            inputs = EvalInputs(params=np.asarray(theta, dtype=np.float64), uniforms=self.uniforms,
                                scales=np.asarray(scales, dtype=np.float64), seed=noise_seed,
                                iteration=iteration, seeds=seeds)
            out = self.backend.evaluate(self.grad_program, self.width, self.height, inputs,
                                        dtype=self.dtype, reduce=True)
            g = np.array([out[name] for name in self.grad_names], dtype=np.float64)
            if not np.isfinite(g).all():
                names = self.var_names()
                bad = [names[i] for i in np.nonzero(~np.isfinite(g))[0]]
                raise NonFiniteError(
                    f"{self._where(ctx)}: the {method} gradient with respect to {', '.join(bad)} is NaN "
                    f"or infinite with parameters {self.describe(theta)}")
            return g * np.concatenate([self.width_norm[self.free], self.width_norm[self.rv]])
        z = self.to_vars(theta, scales)
        h = self.config.fd_step

        def loss_at(zz):
            th, sc = self.from_vars(zz, theta, scales, z)
            return self.loss.value(self.render(th, sc if self.random_vars else None, noise_seed,
                                               iteration, ctx), stage)

        if method == "fd":
            g = np.zeros(self.n_vars)
            for j in range(self.n_vars):
                e = np.zeros(self.n_vars)
                e[j] = h
                zp, zm = self.clamp_vars(z + e), self.clamp_vars(z - e)  # one-sided at a bound
                if zp[j] > zm[j]:
                    g[j] = (loss_at(zp) - loss_at(zm)) / (zp[j] - zm[j])
            return g
        delta = rng.choice(np.array([-1.0, 1.0]), size=self.n_vars)
        return (loss_at(z + h * delta) - loss_at(z - h * delta)) / (2.0 * h) * delta

    def var_names(self) -> list[str]:
        names = self.layout.component_names
        return [names[i] for i in self.free] + [f"scale of {names[i]}" for i in self.rv]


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
                raise AdeltaError("a fit without --iters needs a time budget")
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
                stopped = "converged"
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
                         pruned=tuple(sorted(problem.pruned, key=problem._label_order)))


def full_l2(problem: Problem, theta) -> float:
    """The spec's L2 of ``theta`` against the problem's target."""
    return l2(problem.render(theta), problem.target)
