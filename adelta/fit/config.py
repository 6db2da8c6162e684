"""What one restart of a fit is given and gives back: ``FitConfig`` (picklable,
for worker processes), ``RestartResult``, the methods, their default steps
and learning rate, the per-restart seeds, and ``NonFiniteError``.  The
optimiser itself: ``adelta.fit.optimize``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adelta.diagnostics import AdeltaError

METHODS = ("adelta", "ad", "fd", "spsa")
DEFAULT_STEPS = {"fd": 1e-3, "spsa": 1e-2}
DEFAULT_LR = 0.01


class NonFiniteError(AdeltaError):
    """A render or gradient had NaN or infinite values."""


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
    flip_search: bool = True        # Aδ: search for flips along unsampled components (adelta.fit.flips)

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
    flips: tuple = ()            # components moved by the flip search (``adelta.fit.flips``), in order
