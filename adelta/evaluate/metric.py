"""The paper's gradient error metric (section 7.3, appendix E): ``adelta metric``.

    >>> from adelta.evaluate.metric import gradient_error
    >>> r = gradient_error("corpus/disk.adsl", (64, 64), method="adelta",
    ...                    samples_rhs=2000, samples_lhs=500)
    >>> r.error, r.seconds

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
|LHS - RHS|.  The metric is evaluated without random variables.

Costs: one RHS sample = 2 renders; one LHS point = 2 gradient evaluations
(ours, AD: one program with every component as a ``wrt``, combined with
the direction on the host), 2n renders (FD) or 2 renders (SPSA, one
perturbation).  The paper's counts (1e5, 1e4) take minutes to hours at
paper resolutions; use ``--samples-rhs`` / ``--samples-lhs`` for quick
estimates (the error is biased upwards by the sampling noise, roughly as
1/sqrt(samples)).

FD and SPSA steps are in range-normalised units; ``steps`` may list several
(FD*, SPSA*: the paper reports the best of 1e-1 .. 1e-5), each scored
against the same RHS.
"""

from __future__ import annotations

import json
import math
import sys
import time as _time
from dataclasses import dataclass, field

import numpy as np

from adelta.diagnostics import AdeltaError
from adelta.emit.numpy import EvalInputs
from adelta.ir.ops import Op
from adelta.ir.program import Builder, Instr, Program

METHODS = ("adelta", "ad", "fd", "spsa")
DEFAULT_HALF_LENGTH = 2e-3
PAPER_SAMPLES_RHS = 100_000
PAPER_SAMPLES_LHS = 10_000
DEFAULT_STEPS = {"fd": 1e-3, "spsa": 1e-2}
PAPER_STEPS = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5)
OX, OY = "adelta_metric_ox", "adelta_metric_oy"


@dataclass
class MetricResult:
    method: str
    error: float
    seconds: float
    rhs_seconds: float
    lhs_seconds: float
    samples_rhs: int
    samples_lhs: int
    size: tuple[int, int]
    half_length: float
    step: float | None = None
    errors_by_step: dict = field(default_factory=dict)
    rhs: np.ndarray | None = None   # HxW, top row first
    lhs: np.ndarray | None = None

    def to_json(self) -> dict:
        out = {"method": self.method, "error": self.error, "seconds": self.seconds,
               "rhs_seconds": self.rhs_seconds, "lhs_seconds": self.lhs_seconds,
               "samples_rhs": self.samples_rhs, "samples_lhs": self.samples_lhs,
               "size": list(self.size), "half_length": self.half_length}
        if self.step is not None:
            out["step"] = self.step
            out["errors_by_step"] = {f"{k:g}": v for k, v in self.errors_by_step.items()}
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
    def __init__(self, shader, size, backend: str, fp64: bool, time: float):
        from adelta.api import get_backend
        self.shader = shader
        self.w, self.h = size
        self.backend = get_backend(backend)
        self.dtype = np.float64 if fp64 else np.float32
        self.uniforms = shader.uniforms(self.w, self.h, time)
        self.forward = jittered(shader.program)
        lo, hi = shader.layout.lo_hi()
        bounded = np.isfinite(lo) & np.isfinite(hi)
        self.lo = np.where(bounded, lo, 0.0)
        self.width = np.where(bounded, hi - lo, 1.0)
        self.n = shader.layout.size
        self._programs: dict = {}
        self.ones = {c: np.ones((self.h, self.w), self.dtype) for c in "rgb"}

    def theta(self, x):
        return self.lo + self.width * np.asarray(x, dtype=np.float64)

    def x_of(self, theta):
        return (np.asarray(theta, dtype=np.float64) - self.lo) / self.width

    def _uni(self, ox, oy):
        u = dict(self.uniforms)
        u[OX], u[OY] = float(ox), float(oy)
        return u

    def image(self, x, ox, oy) -> np.ndarray:
        """R+G+B, [H, W] bottom row first, float64."""
        out = self.backend.evaluate(self.forward, self.w, self.h,
                                    EvalInputs(self.theta(x), self._uni(ox, oy)), dtype=self.dtype)
        return out["r"].astype(np.float64) + out["g"] + out["b"]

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

    def directional(self, method, x, d_theta, ox, oy):
        """(grad_theta(R+G+B) . d_theta per pixel, axis map or None)."""
        prog, names = self.grad_program(method)
        inputs = EvalInputs(self.theta(x), self._uni(ox, oy), seeds=self.ones)
        out = self.backend.evaluate(prog, self.w, self.h, inputs, dtype=self.dtype)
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


def gradient_error(shader_path_or_shader, size, params=None, method: str = "adelta", step=None,
                   samples_rhs: int = PAPER_SAMPLES_RHS, samples_lhs: int = PAPER_SAMPLES_LHS,
                   half_length: float = DEFAULT_HALF_LENGTH, seed: int = 0, backend: str | None = None,
                   fp64: bool = False, time: float = 0.0, lhs_filter: str = "axis",
                   keep_maps: bool = False) -> MetricResult:
    """The section 7.3 error of ``method``'s gradient of R+G+B (see the
    module docstring).  ``step``: a number or a list (FD*/SPSA*: the best
    is reported, every one in ``errors_by_step``)."""
    from adelta.api import Shader, default_backend
    if method not in METHODS:
        raise AdeltaError(f"--method: unknown method '{method}' (choose {', '.join(METHODS)})")
    if samples_rhs < 1 or samples_lhs < 1:
        raise AdeltaError("--samples-rhs and --samples-lhs must be >= 1")
    if not (half_length > 0 and math.isfinite(half_length)):
        raise AdeltaError("--half-length must be a positive number")
    if lhs_filter not in ("axis", "box"):
        raise AdeltaError("lhs_filter must be 'axis' or 'box'")
    shader = shader_path_or_shader if isinstance(shader_path_or_shader, Shader) \
        else Shader.load(str(shader_path_or_shader))
    backend = backend or default_backend()
    t_start = _time.perf_counter()
    ev = _Evaluator(shader, size, backend, fp64, time)
    n = ev.n
    if n == 0:
        raise AdeltaError("the shader has no parameters")
    rng = np.random.default_rng([int(seed), 0x4D45])
    x0 = ev.x_of(shader.values(params))
    d = rng.standard_normal(n)
    d /= np.linalg.norm(d)
    xa, xb = x0 - half_length * d, x0 + half_length * d
    xi = 0.1 * math.sqrt(half_length ** 2 / n)

    # ---- RHS: box-filtered f(b) - f(a)
    t0 = _time.perf_counter()
    rhs = np.zeros((ev.h, ev.w))
    rrng = np.random.default_rng([int(seed), 0x524853])
    for _ in range(samples_rhs):
        o = rrng.uniform(-1.0, 1.0, 2)
        jit = rrng.uniform(-xi, xi, n)
        rhs += ev.image(xb + jit, o[0], o[1]) - ev.image(xa + jit, o[0], o[1])
    rhs /= samples_rhs
    rhs_seconds = _time.perf_counter() - t0

    # ---- LHS: midpoint rule along the line
    t0 = _time.perf_counter()
    lrng = np.random.default_rng([int(seed), 0x4C4853])
    seg = xb - xa                       # normalised direction times the length
    d_theta = seg * ev.width            # the same in parameter units
    ts = (np.arange(samples_lhs) + 0.5) / samples_lhs
    steps = _steps_for(method, step)
    lhs_by_step = {s: np.zeros((ev.h, ev.w)) for s in steps}
    lhs = np.zeros((ev.h, ev.w))
    if method == "adelta" and lhs_filter == "axis":
        # each pixel's axis, chosen once at the line's centre without jitter
        _, axis_map = ev.directional("adelta", x0, d_theta, 0.0, 0.0)
        take_x = np.where(axis_map == 1.0, 1.0, np.where(axis_map == 0.0, 0.0, 0.5))
    for t in ts:
        o = lrng.uniform(-1.0, 1.0, 2)
        jit = lrng.uniform(-xi, xi, n)
        x = xa + t * seg + jit
        if method == "adelta" and lhs_filter == "axis":
            g_x, _ = ev.directional("adelta_x", x, d_theta, 0.0, o[1])  # x kernels, y jittered
            g_y, _ = ev.directional("adelta_y", x, d_theta, o[0], 0.0)  # y kernels, x jittered
            lhs += take_x * g_x + (1.0 - take_x) * g_y
        elif method in ("adelta", "ad"):
            g, _ = ev.directional(method, x, d_theta, o[0], o[1])
            lhs += g
        elif method == "fd":
            for s in steps:
                acc = np.zeros((ev.h, ev.w))
                for i in range(n):
                    if seg[i] == 0.0:
                        continue
                    e = np.zeros(n)
                    e[i] = s
                    diff = ev.image(x + e, o[0], o[1]) - ev.image(x - e, o[0], o[1])
                    acc += diff / (2.0 * s) * seg[i]
                lhs_by_step[s] += acc
        else:  # spsa, one perturbation per point
            delta = lrng.choice(np.array([-1.0, 1.0]), size=n)
            for s in steps:
                diff = ev.image(x + s * delta, o[0], o[1]) - ev.image(x - s * delta, o[0], o[1])
                lhs_by_step[s] += diff / (2.0 * s) * float(np.dot(delta, seg))
    lhs_seconds = _time.perf_counter() - t0

    errors_by_step = {}
    best_step = None
    if steps:
        for s in steps:
            m = lhs_by_step[s] / samples_lhs
            errors_by_step[s] = float(np.mean(np.abs(m - rhs)))
        best_step = min(steps, key=lambda s: errors_by_step[s])
        lhs = lhs_by_step[best_step] / samples_lhs
        error = errors_by_step[best_step]
    else:
        lhs /= samples_lhs
        error = float(np.mean(np.abs(lhs - rhs)))
    seconds = _time.perf_counter() - t_start
    return MetricResult(method=method, error=error, seconds=seconds, rhs_seconds=rhs_seconds,
                        lhs_seconds=lhs_seconds, samples_rhs=samples_rhs, samples_lhs=samples_lhs,
                        size=(ev.w, ev.h), half_length=half_length, step=best_step,
                        errors_by_step=errors_by_step,
                        rhs=np.ascontiguousarray(rhs[::-1]) if keep_maps else None,
                        lhs=np.ascontiguousarray(lhs[::-1]) if keep_maps else None)


# ------------------------------------------------------------------ command line

def _read_params(path):
    if path is None:
        return None
    from adelta.diagnostics import FileError
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except OSError as e:
        raise FileError(str(path), f"cannot read file: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise FileError(str(path), f"not valid JSON: {e}") from None


def cmd_metric(args) -> int:
    from adelta.api import parse_size
    size = parse_size(args.size)
    step = None
    if args.step is not None:
        try:
            vals = [float(s) for s in str(args.step).split(",") if s.strip()]
        except ValueError:
            raise AdeltaError(f"--step: expected numbers, got '{args.step}'") from None
        if not vals or any(not (v > 0 and math.isfinite(v)) for v in vals):
            raise AdeltaError("--step values must be positive numbers")
        step = vals
    r = gradient_error(args.file, size, params=_read_params(args.params), method=args.method, step=step,
                       samples_rhs=args.samples_rhs, samples_lhs=args.samples_lhs,
                       half_length=args.half_length, seed=args.seed, backend=args.backend,
                       fp64=args.fp64, time=args.time, lhs_filter=args.lhs_filter)
    if args.json:
        print(json.dumps(r.to_json()))
    else:
        extra = f" (step {r.step:g})" if r.step is not None else ""
        print(f"{r.method}{extra}: error {r.error:.6g}  ({r.seconds:.2f} s: rhs {r.rhs_seconds:.2f} s "
              f"x {r.samples_rhs}, lhs {r.lhs_seconds:.2f} s x {r.samples_lhs}; {size[0]}x{size[1]})")
        for s, e in r.errors_by_step.items():
            print(f"  step {s:g}: {e:.6g}")
    sys.stdout.flush()
    return 0
