"""``adelta metric FILE --size WxH``: the paper's gradient error metric
(``adelta.evaluate.metric.gradient_error``) with its progress on stderr and
the result as text or JSON."""

from __future__ import annotations

import json
import math
import sys

from adelta.cli.common import load_shader
from adelta.cli.progress import MetricPrinter
from adelta.diagnostics import AdeltaError
from adelta.evaluate.metric import DEFAULT_SAMPLES_LHS, DEFAULT_SAMPLES_RHS, gradient_error

__all__ = ["run"]


def _read_params(path, shader):
    """The parameter vector of ``--params`` (the strict loader: unknown
    names, wrong shapes, NaN and infinity are errors naming the key)."""
    if path is None:
        return None
    from adelta.io.paramfile import load_params
    vec, warnings = load_params(path, shader.layout)
    for w in warnings:
        print(f"{path}: warning: {w}", file=sys.stderr)
    return vec


def _parse_steps(text):
    if text is None:
        return None
    try:
        vals = [float(s) for s in str(text).split(",") if s.strip()]
    except ValueError:
        raise AdeltaError(f"--step: expected numbers, got '{text}'") from None
    if not vals or any(not (v > 0 and math.isfinite(v)) for v in vals):
        raise AdeltaError("--step values must be positive numbers")
    return vals


def _pm(error: float, se: float | None) -> str:
    return f"{error:.4g} +- {se:.2g}" if se is not None else f"{error:.4g} (+- unknown: one sample)"


def run(args) -> int:
    from adelta.api import parse_size
    size = parse_size(args.size)
    step = _parse_steps(args.step)
    shader = load_shader(args.file)
    params = _read_params(args.params, shader)
    samples_rhs = DEFAULT_SAMPLES_RHS if args.samples_rhs is None else args.samples_rhs
    samples_lhs = DEFAULT_SAMPLES_LHS if args.samples_lhs is None else args.samples_lhs
    printer = None if args.quiet else MetricPrinter(sys.stderr)
    try:
        r = gradient_error(shader, size, params=params, method=args.method, step=step,
                           samples_rhs=samples_rhs, samples_lhs=samples_lhs,
                           half_length=args.half_length, seed=args.seed, backend=args.backend,
                           fp64=args.fp64, time=args.time, lhs_filter=args.lhs_filter, progress=printer,
                           random_vars=args.random_vars, rv_scale=args.rv_scale)
    finally:
        if printer is not None:
            printer.close()
    if args.json:
        print(json.dumps(r.to_json(), allow_nan=False))
    else:
        extra = f" (step {r.step:g})" if r.step is not None else ""
        print(f"method {r.method}{extra}: error {_pm(r.error, r.standard_error)} (standard error)  "
              f"({r.seconds:.2f} s: rhs {r.rhs_seconds:.2f} s x {r.samples_rhs}, "
              f"lhs {r.lhs_seconds:.2f} s x {r.samples_lhs}; {size[0]}x{size[1]})")
        for s, e in r.errors_by_step.items():
            why = r.non_finite_steps.get(s)
            print(f"  step {s:g}: " + (f"not finite ({why})" if why else _pm(e, r.standard_errors_by_step[s])))
    sys.stdout.flush()
    return 0
