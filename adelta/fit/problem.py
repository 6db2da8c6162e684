"""One fitting problem (``Problem``): a shader, a target and a configuration,
with what a restart asks of them: renders, gradients by the configured
method (with random variables), step caps, losses per stage, pruning of
``@prunable`` blocks during the fit, the time budget's clock."""

from __future__ import annotations

import math
import time as _time

import numpy as np

from adelta.diagnostics import AdeltaError
from adelta.fit.config import METHODS, FitConfig, NonFiniteError
from adelta.fit.loss import L2Loss, make_loss
from adelta.fit.schedule import CALIBRATION_TRIES
from adelta.ir.ops import Op
from adelta.transform.gradient import Wrt

__all__ = ["Problem"]


class Problem:
    """A shader, a target and the compiled programs of one fit, in one
    process (each pool worker builds its own)."""

    def __init__(self, config: FitConfig, target: np.ndarray, shader=None):
        from adelta.api import DEFAULT_RV_SCALE, Shader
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
        # Every image in here is a picture, top row first, as the evaluator gives them.
        self.target = target
        self.loss = make_loss(config.loss, self.target)
        self.l2 = self.loss if isinstance(self.loss, L2Loss) else L2Loss(self.target)
        try:
            self.evaluator = self.shader.evaluator(config.size, config.backend, config.time,
                                                   config.dtype == np.float64)
        except ImportError as exc:
            raise AdeltaError(f"the {config.backend} backend is not available ({exc}); "
                              "try the numpy backend") from None
        self.switches: dict = {}   # the pruning switches' uniforms (``use_pruned``)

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
        self.switches = {PRUNED_UNIFORM + label: 1.0 for label in self.pruned}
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
        """HxWx3 float64, top row first; noise when ``scales`` is given."""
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
        """``program``'s image at ``theta`` (HxWx3 float64, top row first);
        ``NonFiniteError`` on NaN/Inf."""
        noisy = scales is not None
        img = np.ascontiguousarray(self.evaluator.render(theta, program, scales, noise_seed, iteration,
                                                         self.switches, image_dtype=np.float64))
        if not np.isfinite(img).all():
            bad = ~np.isfinite(img).all(axis=-1)
            ys, xs = np.nonzero(bad)   # the first in reading order
            raise NonFiniteError(
                f"{self._where(ctx)}: the {'noisy ' if noisy else ''}render has NaN or infinite "
                f"values at {int(bad.sum())} of {bad.size} pixels (first at x={int(xs[0])}, "
                f"y={int(ys[0])} from the top) with parameters {self.describe(theta)}")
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

    def gradient(self, theta, scales, stage: int, noise_seed: int, iteration: int,
                 rng: np.random.Generator, ctx) -> np.ndarray:
        """dLoss_stage / dz for the Adam variables z at (theta, scales)."""
        method = self.config.method
        if self.n_vars == 0:
            return np.zeros(0)
        if method in ("adelta", "ad"):
            img = self.render(theta, scales, noise_seed, iteration, ctx)
            _, gimg = self.loss.value_and_grad(img, stage)
            out = self.evaluator.gradient(self.grad_program, theta, gimg, self.grad_names, scales,
                                          noise_seed, iteration, self.switches)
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
