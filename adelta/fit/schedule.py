"""The optimiser's schedule (see ``adelta.fit.optimize``): Adam, the stages
of the multi-scale loss and their cycles, stage patience, the "converged"
window, how a time budget is shared between restarts, and the step
control's constants."""

from __future__ import annotations

import math

import numpy as np

from adelta.fit.config import DEFAULT_LR

CYCLES = 5
PATIENCE = 0.25
STALE_STAGES = 9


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
