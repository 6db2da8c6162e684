"""Benchmark: numpy reference vs OpenCL (PoCL) kernels on the star shader.

The IR is built by hand (no parser needed): the 2D star of
``corpus/star.adsl`` (atan2, mod, abs, mix, length, one comparison, RGB
out) and an Aδ-style gradient program for it, which reads the comparison's
operand at the four neighbours (``nb``) and the per-pixel seeds dL/d(colour)
and writes dL/dθ for all 10 parameters.  Times are the median of N runs at
512x512 (with readback for per-pixel outputs; ``reduce`` sums on device).

    .venv/bin/python benchmarks/bench_opencl.py [--runs 30] [--size 512] [--sweep]

``--sweep`` also times the kernel variants (vector width, nb strategy) that
the default configuration was chosen from.
"""

from __future__ import annotations

import argparse
import datetime
import math
import platform
import statistics
import subprocess
import time

import numpy as np

from adelta.runtime.backend import EvalInputs
from adelta.runtime.numpy import evaluate
from adelta.ir.ops import Op
from adelta.ir.program import Builder, Program
from adelta.runtime.opencl import OpenCLRuntime

STAR_PARAMS = np.array([0.5, 0.5, 0.35, 0.45, 1.0, 0.8, 0.1, 0.1, 0.1, 0.3])
PARAM_NAMES = ["center.x", "center.y", "radius", "ratio",
               "fill.r", "fill.g", "fill.b", "back.r", "back.g", "back.b"]


class _Star:
    """The star's forward values, kept for the gradient program."""

    def __init__(self, b: Builder):
        self.b = b
        f = b.f
        res_y = b.leaf(Op.UNIFORM, "iResolution.y")
        self.p = [b.leaf(Op.PARAM, i) for i in range(10)]
        cx, cy, r, ratio = self.p[:4]
        u = b.div(b.leaf(Op.COORD, 0), res_y)
        v = b.div(b.leaf(Op.COORD, 1), res_y)
        self.dx, self.dy = b.sub(u, cx), b.sub(v, cy)
        a = b.sub(b.op(Op.ATAN2, self.dy, self.dx), f(0.5 * math.pi))
        seg = 2.0 * math.pi / 5.0
        mod = b.sub(a, b.mul(f(seg), b.op(Op.FLOOR, b.div(a, f(seg)))))
        self.s = b.sub(b.div(b.mul(f(2.0), mod), f(seg)), f(1.0))     # t = |s|
        self.t = b.op(Op.ABS, self.s)
        self.inner = b.mul(ratio, r)
        bound = b.add(self.inner, b.mul(b.sub(r, self.inner), self.t))
        self.r2 = b.add(b.mul(self.dx, self.dx), b.mul(self.dy, self.dy))
        self.length = b.op(Op.SQRT, self.r2)
        self.p_edge = b.sub(bound, self.length)            # inside where > 0
        self.inside = b.op(Op.LT, self.length, bound)
        self.colour = [b.select(self.inside, self.p[4 + c], self.p[7 + c]) for c in range(3)]
        self.seg = seg

    def edge_derivatives(self) -> list[int]:
        """d p_edge / d (cx, cy, radius, ratio), by ordinary AD."""
        b, f = self.b, self.b.f
        cx, cy, r, ratio = self.p[:4]
        dt_da = b.mul(b.op(Op.SIGN, self.s), f(2.0 / self.seg))
        da_dcx = b.div(self.dy, self.r2)                   # d atan2(dy, dx) / d cx
        da_dcy = b.neg(b.div(self.dx, self.r2))
        span = b.sub(r, self.inner)
        dlen_dcx = b.neg(b.div(self.dx, self.length))
        dlen_dcy = b.neg(b.div(self.dy, self.length))
        return [
            b.sub(b.mul(span, b.mul(dt_da, da_dcx)), dlen_dcx),
            b.sub(b.mul(span, b.mul(dt_da, da_dcy)), dlen_dcy),
            b.add(ratio, b.mul(b.sub(f(1.0), ratio), self.t)),
            b.mul(r, b.sub(f(1.0), self.t)),
        ]


def star_forward() -> Program:
    b = Builder()
    star = _Star(b)
    for name, c in zip("rgb", star.colour):
        b.output(name, c)
    return b.program


def star_gradient() -> Program:
    """dL/dθ per pixel: Aδ's select rule (paper eq. 11) with the Heaviside
    term sampled along the axis where the edge function changes most, the
    two half-kernels (towards each neighbour) averaged."""
    b = Builder()
    star = _Star(b)
    f = b.f
    seeds = [b.leaf(Op.SEED, c) for c in "rgb"]
    p, inside = star.p_edge, star.inside
    nb = [b.op(Op.NB, p, attr=d) for d in range(4)]
    diff_x = b.op(Op.ABS, b.sub(nb[0], nb[1]))
    diff_y = b.op(Op.ABS, b.sub(nb[2], nb[3]))
    use_x = b.op(Op.GE, diff_x, diff_y)

    def dirac_weight(d):                 # 1 / |p - p_n| where the side flips
        flips = b.op(Op.XOR, inside, b.op(Op.GT, nb[d], f(0.0)))
        gap = b.op(Op.MAX, b.op(Op.ABS, b.sub(nb[d], p)), f(1e-6))
        return b.select(flips, b.div(f(0.5), gap), f(0.0))

    wx = b.add(dirac_weight(0), dirac_weight(1))
    wy = b.add(dirac_weight(2), dirac_weight(3))
    weight = b.select(use_x, wx, wy)
    jump = b.add(b.add(b.mul(seeds[0], b.sub(star.p[4], star.p[7])),
                       b.mul(seeds[1], b.sub(star.p[5], star.p[8]))),
                 b.mul(seeds[2], b.sub(star.p[6], star.p[9])))
    for name, dp in zip(PARAM_NAMES[:4], star.edge_derivatives()):
        b.output(f"d_{name}", b.mul(jump, b.mul(weight, dp)))
    for c in range(3):
        b.output(f"d_{PARAM_NAMES[4 + c]}", b.select(inside, seeds[c], f(0.0)))
        b.output(f"d_{PARAM_NAMES[7 + c]}", b.select(inside, f(0.0), seeds[c]))
    return b.program


def _inputs(size: int, with_seeds: bool) -> EvalInputs:
    rng = np.random.default_rng(1)
    seeds = {c: rng.normal(size=(size, size)).astype(np.float32) for c in "rgb"} if with_seeds else {}
    return EvalInputs(STAR_PARAMS, uniforms={"iResolution.x": float(size),
                                             "iResolution.y": float(size)}, seeds=seeds)


def timed_ms(cases: list[tuple[str, object, int]]) -> list[tuple[str, tuple[float, float]]]:
    """(median, min) wall time in ms of each ``(label, fn, runs)``.  Every
    fn is called once first (builds, warm-up); then the cases are timed in
    round-robin, so that load from elsewhere on the machine hits them alike."""
    for _, fn, _ in cases:
        fn()
    times: dict[str, list[float]] = {label: [] for label, _, _ in cases}
    for round_ in range(max(runs for _, _, runs in cases)):
        for label, fn, runs in cases:
            if round_ < runs:
                t = time.perf_counter()
                fn()
                times[label].append((time.perf_counter() - t) * 1e3)
    return [(label, (statistics.median(times[label]), min(times[label]))) for label, _, _ in cases]


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return platform.processor() or "unknown CPU"
    for line in out.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def rows(size: int, runs: int, sweep: bool) -> list[tuple[str, tuple[float, float]]]:
    fwd, grad = star_forward(), star_gradient()
    fwd_in, grad_in = _inputs(size, False), _inputs(size, True)
    cases = [
        ("numpy forward (float32)", lambda: evaluate(fwd, size, size, fwd_in), runs),
        ("numpy gradient (float32)", lambda: evaluate(grad, size, size, grad_in), max(3, runs // 5)),
    ]
    configs = [("", {})]
    if sweep:
        configs += [(" [float8]", {"vector_width": 8}),
                    (" [recompute]", {"strategy": "recompute"}),
                    (" [float8, recompute]", {"vector_width": 8, "strategy": "recompute"})]
    for label, options in configs:
        rt = OpenCLRuntime(**options)
        cases += [
            (f"OpenCL forward, 3 planes read back{label}",
             lambda rt=rt: rt.evaluate(fwd, size, size, fwd_in), runs),
            (f"OpenCL forward, sums only{label}",
             lambda rt=rt: rt.evaluate(fwd, size, size, fwd_in, reduce=True), runs),
            (f"OpenCL gradient, 10 maps read back{label}",
             lambda rt=rt: rt.evaluate(grad, size, size, grad_in), runs),
            (f"OpenCL gradient, sums only (fitting){label}",
             lambda rt=rt: rt.evaluate(grad, size, size, grad_in, reduce=True), runs),
        ]
    return timed_ms(cases)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--sweep", action="store_true")
    args = parser.parse_args(argv)
    table = rows(args.size, args.runs, args.sweep)
    print(f"# star shader, {args.size}x{args.size}, {args.runs} runs each, "
          f"{datetime.date.today().isoformat()}, {cpu_model()}")
    width = max(len(name) for name, _ in table)
    numpy_ms = {kind: ms[0] for name, ms in table if name.startswith("numpy")
                for kind in ("forward", "gradient") if kind in name}
    print(f"| {'what':<{width}} | median ms | min ms | vs numpy (medians) |")
    print(f"|{'-' * (width + 2)}|---:|---:|---:|")
    for name, (median, fastest) in table:
        kind = "forward" if "forward" in name else "gradient"
        print(f"| {name:<{width}} | {median:.2f} | {fastest:.2f} | {numpy_ms[kind] / median:.1f}x |")

if __name__ == "__main__":
    main()
