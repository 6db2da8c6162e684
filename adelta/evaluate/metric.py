"""The paper's gradient error metric (section 7.3, appendix E): ``adelta metric``.

    >>> from adelta.evaluate.metric import gradient_error
    >>> r = gradient_error("corpus/disk.adsl", (64, 64), method="adelta",
    ...                    samples_rhs=2000, samples_lhs=200)
    >>> r.error, r.standard_error, r.seconds

The gradient theorem says that the integral of the gradient of the
pre-filtered image along a curve equals the difference of the pre-filtered
image at its ends.  We draw a random straight line in range-normalised
parameter space (x = (theta - lo) / (hi - lo); width 1 for unbounded
components) through the given parameters, of half length ``half_length``
(2e-3; the paper uses 3e-3 for the Olympic rings), ends a and b.

RHS  K* f(b) - K* f(a), where K* is the (n+2)-dimensional box filter: a
     pixel offset uniform in [-1, 1]^2 (one pixel = one fragCoord unit) and
     a parameter offset uniform in [-xi, xi]^n, xi = 0.1 * sqrt(L^2 / n)
     (the box's diagonal is a tenth of the line's).  Estimated with
     ``samples_rhs`` renders of each end (paper: 100000), the same offsets
     for both ends (common random numbers: unbiased, lower variance).
LHS  the integral from a to b of grad(K f) . (b - a) by the midpoint rule
     with ``samples_lhs`` points (paper: 10000), the integrand pre-filtered
     with one sample per point.  K is adapted per method (appendix E):

     * FD, SPSA, AD: K = K*, i.e. each point gets a random pixel offset in
       [-1, 1]^2 and a random parameter offset in [-xi, xi]^n.
     * Ours (adelta): our gradient already pre-filters along the sampling
       axis (a 1-D box of the same width), so only the orthogonal image
       axis (and parameter space) is sampled.  Each point is evaluated
       twice, with the x-axis kernels at every pixel and y jittered, and
       with the y-axis kernels and x jittered (each K*-filtered: one axis
       by the kernels, the other by the jitter), and a pixel takes the one
       of the axis our rule chooses there, decided once, at the line's
       centre without jitter (the mean of both where neither axis sees an
       edge).
       The axis must not be chosen by the jittered evaluation itself:
       taking each evaluation's value where it chose its own axis selects
       samples by their outcome, which biased the estimate along curved
       edges (+5% of the disk's arc, +13% of a wedge's).
       ``lhs_filter="box"`` instead jitters both axes like the other
       methods (double-filtering along the axis).

The image is the sum over channels R+G+B.  Error = pixel mean of
|LHS - RHS|.  By default the metric is evaluated without random variables:
it measures the gradient of the pre-filtered image itself.  With
``random_vars`` (``--random-vars``, scales as ``grad`` and ``fit`` take
them: ``rv_scale``, default chosen per parameter by ``adelta.sampling``
at the line's centre) it measures the gradient the fit follows, that of
the image averaged over the random variables' noise as well: every RHS
sample draws the noise anew (its own noise iteration), the same at both
ends (common random numbers), and every LHS point draws its own.

Standard error.  The samples of each side are summed in 20 interleaved
batches (fewer with fewer samples); the standard error of the error is
the delete-one-batch jackknife over them (batch b of both sides left out
together), which keeps the correlation between pixels (one jitter per
sample for the whole image).  It is somewhat conservative: 1.2-1.3x the
spread of 16 independent repetitions in a check at 24x24.  It is None
(``null``) with a single sample on either side.  The error itself is
biased upwards by the sampling noise (the mean of |LHS - RHS| counts the
noise too), roughly as 1/sqrt(samples), so compare methods at the same
counts: two errors differ when their gap is several times the standard
errors.

Non-finite values.  Non-finite parameters are errors naming the
component (``--params`` goes through the strict parameter-file loader);
a right-hand side or gradient that is NaN or infinite at some pixel is an
error saying which and at how many pixels; with several FD/SPSA steps a
step whose gradient is not finite gets no error (None, ``null`` in JSON,
its reason in ``non_finite_steps``) and the best finite step is reported.
Nothing prints or returns a bare NaN.

Costs: one RHS sample = 2 renders; one LHS point = 2 gradient evaluations
(ours, AD: one program with every component as a ``wrt``, combined with
the direction on the host), 2n renders (FD) or 2 renders (SPSA, one
perturbation).  The defaults, 8000 RHS samples and 800 LHS points
(``DEFAULT_SAMPLES_RHS``, ``DEFAULT_SAMPLES_LHS``), take 10-25 s per
method at 64x64 on a 2-core CPU (FD* with five steps about a minute) and
rank ours below FD and FD* on a held-out disk by 3-5 combined standard
errors (``docs/results.md``); the paper's counts (1e5, 1e4) take about 12x
as long.  Progress
goes to stderr (``progress`` callback; ``--quiet`` silences the command).

FD and SPSA steps are in range-normalised units; ``steps`` may list several
(FD*, SPSA*: the paper reports the best of 1e-1 .. 1e-5), each scored
against the same RHS.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from adelta.diagnostics import AdeltaError, OptionError
from adelta.ir.ops import Op
from adelta.ir.program import Builder, Instr, Program
from adelta.params import checked, count, parse_rv_scale, positive_number

METHODS = ("adelta", "ad", "fd", "spsa")
DEFAULT_HALF_LENGTH = 2e-3
PAPER_SAMPLES_RHS = 100_000
PAPER_SAMPLES_LHS = 10_000
DEFAULT_SAMPLES_RHS = 8_000
DEFAULT_SAMPLES_LHS = 800
SE_BATCHES = 20   # interleaved batches behind the standard error
DEFAULT_STEPS = {"fd": 1e-3, "spsa": 1e-2}
PAPER_STEPS = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5)
OX, OY = "adelta_metric_ox", "adelta_metric_oy"


@dataclass
class MetricResult:
    method: str
    error: float
    standard_error: float | None   # None with a single sample on either side
    seconds: float
    rhs_seconds: float
    lhs_seconds: float
    samples_rhs: int
    samples_lhs: int
    size: tuple[int, int]
    half_length: float
    step: float | None = None
    errors_by_step: dict = field(default_factory=dict)           # step -> error, None if non-finite
    standard_errors_by_step: dict = field(default_factory=dict)
    non_finite_steps: dict = field(default_factory=dict)         # step -> why its error is None
    rhs: np.ndarray | None = None   # HxW, top row first
    lhs: np.ndarray | None = None
    rv_scales: dict | None = None   # with random variables: component -> scale (parameter units)

    def to_json(self) -> dict:
        """A JSON-safe dict: every number finite (``json.dumps(...,
        allow_nan=False)`` accepts it); a step whose gradient was not finite
        has ``null`` and a reason in ``non_finite_steps``."""
        out = {"method": self.method, "error": self.error, "standard_error": self.standard_error,
               "seconds": self.seconds, "rhs_seconds": self.rhs_seconds, "lhs_seconds": self.lhs_seconds,
               "samples_rhs": self.samples_rhs, "samples_lhs": self.samples_lhs,
               "size": list(self.size), "half_length": self.half_length}
        if self.rv_scales is not None:
            out["rv_scales"] = self.rv_scales
        if self.step is not None:
            out["step"] = self.step
            out["errors_by_step"] = {f"{k:g}": v for k, v in self.errors_by_step.items()}
            out["standard_errors_by_step"] = {f"{k:g}": v for k, v in self.standard_errors_by_step.items()}
            if self.non_finite_steps:
                out["non_finite_steps"] = {f"{k:g}": v for k, v in self.non_finite_steps.items()}
        return out


# ------------------------------------------------------------------ programs

def jittered(program: Program) -> Program:
    """``program`` with fragCoord shifted by the uniforms OX, OY (pixels)."""
    from adelta.ir.passes import rebuild

    def shifted(b: Builder, ins: Instr):
        if ins.op is not Op.COORD:
            return None
        c = b._add(Instr(Op.COORD, (), ins.type, ins.attr))
        return b.op(Op.ADD, c, b.leaf(Op.UNIFORM, OX if ins.attr == 0 else OY))

    out = rebuild(program, shifted)
    out.meta.pop("remap", None)
    return out


def adelta_program_with_axis(forward: Program, wrt) -> Program:
    """The adelta gradient program with one more output, ``axis`` (1.0: the
    x-axis kernels, 0.0: y, 2.0: neither sampled a discontinuity)."""
    from adelta.transform.gradient import gradient_program
    return gradient_program(forward, wrt, "adelta", axis_output=True)


# ------------------------------------------------------------------ the metric

class _Evaluator:
    """The metric's evaluations: the shader's evaluator (``Shader.evaluator``)
    on the jittered programs, at range-normalised points ``x``; images and
    maps R+G+B, HxW float64, top row first."""

    def __init__(self, shader, size, backend: str, fp64: bool, time: float, random_vars: bool = False):
        self.shader = shader
        self.w, self.h = size
        self.forward = jittered(shader.forward_program(random_vars))
        self.evaluator = shader.evaluator(size, backend, time, fp64, program=self.forward)
        self.scales = None  # random-variable scales (parameter units), with random_vars
        lo, hi = shader.layout.lo_hi()
        bounded = np.isfinite(lo) & np.isfinite(hi)
        self.lo = np.where(bounded, lo, 0.0)
        self.width = np.where(bounded, hi - lo, 1.0)
        self.n = shader.layout.size
        self._programs: dict = {}
        self.ones = np.ones((self.h, self.w, 3))

    def theta(self, x):
        return self.lo + self.width * np.asarray(x, dtype=np.float64)

    def x_of(self, theta):
        return (np.asarray(theta, dtype=np.float64) - self.lo) / self.width

    def image(self, x, ox, oy, noise: int = 0) -> np.ndarray:
        """R+G+B, [H, W] top row first, float64, the pixels offset by (ox,
        oy); ``noise``: the random variables' draw (their iteration), where
        there are any."""
        img = self.evaluator.render(self.theta(x), scales=self.scales, iteration=noise,
                                    uniforms={OX: float(ox), OY: float(oy)}, image_dtype=np.float64)
        return img.sum(axis=-1)

    def grad_program(self, method):
        prog = self._programs.get(method)
        if prog is None:
            from adelta.transform.gradient import Wrt, gradient_program
            wrt = [Wrt(Op.PARAM, i) for i in range(self.n)]
            if method == "adelta":
                prog = adelta_program_with_axis(self.forward, wrt)
            elif method in ("adelta_x", "adelta_y"):   # one axis's kernels at every pixel
                prog = gradient_program(self.forward, wrt, "adelta", axis=method[-1])
            else:
                prog = gradient_program(self.forward, wrt, method)
            self._programs[method] = (prog, [w.name for w in wrt])
        return self._programs[method]

    def directional(self, method, x, d_theta, ox, oy, noise: int = 0):
        """(grad_theta(R+G+B) . d_theta per pixel, axis map or None)."""
        prog, names = self.grad_program(method)
        axis = ["axis"] if any(n == "axis" for n, _ in prog.outputs) else []
        out = self.evaluator.gradient(prog, self.theta(x), self.ones, names + axis, scales=self.scales,
                                      iteration=noise, uniforms={OX: float(ox), OY: float(oy)}, reduce=False)
        acc = np.zeros((self.h, self.w))
        for name, di in zip(names, d_theta):
            if di != 0.0:
                acc += di * out[name].astype(np.float64)
        return acc, out.get("axis")


def _steps_for(method, step):
    if method not in ("fd", "spsa"):
        return []
    if step is None:
        return [DEFAULT_STEPS[method]]
    if isinstance(step, (int, float)):
        return [float(step)]
    return [float(s) for s in step]


class _Batches:
    """Sums of per-sample images in ``n`` interleaved batches (sample k goes
    to batch k mod n), so that the mean and its standard error come from
    one pass: the batches are independent estimates of the same quantity
    (for the midpoint rule, coarser rules on shifted points)."""

    def __init__(self, n_batches: int, shape):
        self.n = n_batches
        self.sums = np.zeros((self.n,) + tuple(shape))
        self.counts = np.zeros(self.n)
        self.k = 0

    def add(self, image) -> None:
        b = self.k % self.n
        self.sums[b] += image
        self.counts[b] += 1
        self.k += 1

    def mean(self) -> np.ndarray:
        return self.sums.sum(axis=0) / self.counts.sum()

    def left_out(self):
        """The mean without batch b, for each b."""
        total, count = self.sums.sum(axis=0), self.counts.sum()
        for b in range(self.n):
            yield (total - self.sums[b]) / (count - self.counts[b])


def _batches(samples_rhs: int, samples_lhs: int) -> int:
    """Batches on each side (the same number, paired by the jackknife)."""
    return max(1, min(SE_BATCHES, samples_rhs, samples_lhs))


def _error_and_se(lhs: _Batches, rhs: _Batches) -> tuple[float, float | None, np.ndarray]:
    """Error = pixel mean of |LHS - RHS|, and its standard error by the
    delete-one-batch jackknife (batch b of both sides left out together):
    it keeps the pixels' correlation (one jitter per sample for the whole
    image) and the kink of |.| where LHS and RHS nearly agree.  None with
    fewer than two batches."""
    lhs_mean, rhs_mean = lhs.mean(), rhs.mean()
    error = float(np.mean(np.abs(lhs_mean - rhs_mean)))
    if lhs.n < 2:
        return error, None, lhs_mean
    loo = np.array([np.mean(np.abs(lo - ro)) for lo, ro in zip(lhs.left_out(), rhs.left_out())])
    se = math.sqrt((lhs.n - 1) / lhs.n * float(np.sum((loo - loo.mean()) ** 2)))
    return error, se, lhs_mean


def _non_finite(what: str, image: np.ndarray) -> str:
    bad = int(np.count_nonzero(~np.isfinite(image)))
    return f"{what} is not finite at {bad} of {image.size} pixels"


def gradient_error(shader_path_or_shader, size, params=None, method: str = "adelta", step=None,
                   samples_rhs: int = DEFAULT_SAMPLES_RHS, samples_lhs: int = DEFAULT_SAMPLES_LHS,
                   half_length: float = DEFAULT_HALF_LENGTH, seed: int = 0, backend: str | None = None,
                   fp64: bool = False, time: float = 0.0, lhs_filter: str = "axis",
                   keep_maps: bool = False, progress=None, random_vars: bool = False,
                   rv_scale=None) -> MetricResult:
    """The section 7.3 error of ``method``'s gradient of R+G+B (see the
    module docstring), with its standard error.  ``step``: a number or a
    list (FD*/SPSA*: the best is reported, every one in ``errors_by_step``).
    ``random_vars``, ``rv_scale``: the gradient with random variables (their
    scale as ``Shader.grad`` takes it; default chosen per parameter).
    ``progress(phase, done, total)``, if given, is called after each sample
    (phase ``"rhs"`` or ``"lhs"``).  Non-finite parameters, or renders or
    gradients that make the metric non-finite, raise ``AdeltaError``."""
    from adelta.api import Shader
    from adelta.runtime.backend import default_backend
    if method not in METHODS:
        raise OptionError("method", f": unknown method '{method}' (choose {', '.join(METHODS)})")
    samples_rhs = checked(count, "samples_rhs", samples_rhs)
    samples_lhs = checked(count, "samples_lhs", samples_lhs)
    half_length = checked(positive_number, "half_length", half_length)
    if lhs_filter not in ("axis", "box"):
        raise OptionError("lhs_filter", " must be 'axis' or 'box'")
    shader = shader_path_or_shader if isinstance(shader_path_or_shader, Shader) \
        else Shader.load(str(shader_path_or_shader))
    backend = backend or default_backend()
    t_start = _time.perf_counter()
    if rv_scale is not None and not random_vars:
        raise AdeltaError("rv_scale sets the scale of the random variables: pass random_vars=True too")
    try:
        rv_default, rv_overrides = parse_rv_scale(rv_scale)
    except ValueError as exc:
        raise AdeltaError(str(exc)) from None
    ev = _Evaluator(shader, size, backend, fp64, time, random_vars)
    n = ev.n
    if n == 0:
        raise AdeltaError("the shader has no parameters")
    theta0 = shader.values(params)
    bad = [name for name, v in zip(shader.layout.component_names, theta0) if not math.isfinite(v)]
    if bad:
        raise AdeltaError(f"the parameters are not finite: {', '.join(bad[:5])}"
                          + (f" and {len(bad) - 5} more" if len(bad) > 5 else ""))
    if random_vars:
        from adelta.sampling import initial_scales
        ev.scales = initial_scales(shader, size, theta0, rv_default, rv_overrides, backend=backend, time=time)
    report = progress or (lambda phase, done, total: None)
    rng = np.random.default_rng([int(seed), 0x4D45])
    x0 = ev.x_of(theta0)
    d = rng.standard_normal(n)
    d /= np.linalg.norm(d)
    xa, xb = x0 - half_length * d, x0 + half_length * d
    xi = 0.1 * math.sqrt(half_length ** 2 / n)
    shape = (ev.h, ev.w)

    # ---- RHS: box-filtered f(b) - f(a)
    t0 = _time.perf_counter()
    nb = _batches(samples_rhs, samples_lhs)
    rhs_b = _Batches(nb, shape)
    rrng = np.random.default_rng([int(seed), 0x524853])
    for k in range(samples_rhs):
        o = rrng.uniform(-1.0, 1.0, 2)
        jit = rrng.uniform(-xi, xi, n)
        rhs_b.add(ev.image(xb + jit, o[0], o[1], k) - ev.image(xa + jit, o[0], o[1], k))
        report("rhs", k + 1, samples_rhs)
    rhs = rhs_b.mean()
    rhs_seconds = _time.perf_counter() - t0
    if not np.all(np.isfinite(rhs)):
        raise AdeltaError("the metric is not finite: " + _non_finite(
            "the right-hand side (renders at the line's ends)", rhs)
            + "; the shader renders NaN or infinity near these parameters")

    # ---- LHS: midpoint rule along the line
    t0 = _time.perf_counter()
    lrng = np.random.default_rng([int(seed), 0x4C4853])
    seg = xb - xa                       # normalised direction times the length
    d_theta = seg * ev.width            # the same in parameter units
    ts = (np.arange(samples_lhs) + 0.5) / samples_lhs
    steps = _steps_for(method, step)
    lhs_by_step = {s: _Batches(nb, shape) for s in steps}
    lhs_b = _Batches(nb, shape)
    if method == "adelta" and lhs_filter == "axis":
        # each pixel's axis, chosen once at the line's centre without jitter
        _, axis_map = ev.directional("adelta", x0, d_theta, 0.0, 0.0)
        take_x = np.where(axis_map == 1.0, 1.0, np.where(axis_map == 0.0, 0.0, 0.5))
    for k, t in enumerate(ts):
        o = lrng.uniform(-1.0, 1.0, 2)
        jit = lrng.uniform(-xi, xi, n)
        x = xa + t * seg + jit
        noise = samples_rhs + k  # the random variables' draws of the LHS, apart from the RHS's
        if method == "adelta" and lhs_filter == "axis":
            g_x, _ = ev.directional("adelta_x", x, d_theta, 0.0, o[1], noise)  # x kernels, y jittered
            g_y, _ = ev.directional("adelta_y", x, d_theta, o[0], 0.0, noise)  # y kernels, x jittered
            lhs_b.add(take_x * g_x + (1.0 - take_x) * g_y)
        elif method in ("adelta", "ad"):
            g, _ = ev.directional(method, x, d_theta, o[0], o[1], noise)
            lhs_b.add(g)
        elif method == "fd":
            for s in steps:
                acc = np.zeros(shape)
                for i in range(n):
                    if seg[i] == 0.0:
                        continue
                    e = np.zeros(n)
                    e[i] = s
                    diff = ev.image(x + e, o[0], o[1], noise) - ev.image(x - e, o[0], o[1], noise)
                    acc += diff / (2.0 * s) * seg[i]
                lhs_by_step[s].add(acc)
        else:  # spsa, one perturbation per point
            delta = lrng.choice(np.array([-1.0, 1.0]), size=n)
            for s in steps:
                diff = ev.image(x + s * delta, o[0], o[1], noise) - ev.image(x - s * delta, o[0], o[1], noise)
                lhs_by_step[s].add(diff / (2.0 * s) * float(np.dot(delta, seg)))
        report("lhs", k + 1, samples_lhs)
    lhs_seconds = _time.perf_counter() - t0

    errors_by_step: dict = {}
    ses_by_step: dict = {}
    problems: dict = {}
    best_step = None
    if steps:
        maps = {}
        for s in steps:
            m = lhs_by_step[s].mean()
            if not np.all(np.isfinite(m)):
                errors_by_step[s] = ses_by_step[s] = None
                problems[s] = _non_finite(f"{method} at step {s:g}", m)
                continue
            errors_by_step[s], ses_by_step[s], maps[s] = _error_and_se(lhs_by_step[s], rhs_b)
        finite = [s for s in steps if errors_by_step[s] is not None]
        if not finite:
            raise AdeltaError("the metric is not finite: " + "; ".join(problems.values()))
        best_step = min(finite, key=lambda s: errors_by_step[s])
        lhs, error, se = maps[best_step], errors_by_step[best_step], ses_by_step[best_step]
    else:
        lhs = lhs_b.mean()
        if not np.all(np.isfinite(lhs)):
            raise AdeltaError("the metric is not finite: " + _non_finite(
                f"the {method} gradient (left-hand side)", lhs))
        error, se, lhs = _error_and_se(lhs_b, rhs_b)
    seconds = _time.perf_counter() - t_start
    return MetricResult(method=method, error=error, standard_error=se, seconds=seconds,
                        rhs_seconds=rhs_seconds, lhs_seconds=lhs_seconds, samples_rhs=samples_rhs,
                        samples_lhs=samples_lhs, size=(ev.w, ev.h), half_length=half_length,
                        step=best_step, errors_by_step=errors_by_step,
                        standard_errors_by_step=ses_by_step, non_finite_steps=problems,
                        rhs=rhs if keep_maps else None, lhs=lhs if keep_maps else None,
                        rv_scales=None if ev.scales is None else {
                            name: float(v) for name, v in zip(shader.layout.component_names, ev.scales) if v})
