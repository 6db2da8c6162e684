"""``adelta metric FILE --size WxH``: the paper's gradient error metric
(``adelta.evaluate.metric.gradient_error``) with its progress on stderr and
the result as text or JSON."""

from __future__ import annotations

import json
import math
import sys
import time as _time

from adelta.cli.common import load_shader
from adelta.diagnostics import AdeltaError
from adelta.evaluate.metric import DEFAULT_SAMPLES_LHS, DEFAULT_SAMPLES_RHS, gradient_error

__all__ = ["run", "ProgressPrinter"]


class ProgressPrinter:
    """Progress of ``adelta metric`` on a stream (stderr): a one-line
    counter on a terminal, otherwise a plain line every 10% of each phase
    (or every 5 s)."""

    def __init__(self, stream):
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.t0 = _time.monotonic()
        self.phase = None
        self.next_tenth = 1
        self.last = 0.0
        self.width = 0

    def __call__(self, phase: str, done: int, total: int) -> None:
        now = _time.monotonic()
        if phase != self.phase:
            self.phase, self.next_tenth, self.last = phase, 1, now
        frac = done / total
        what = "samples of the line's ends" if phase == "rhs" else "points along the line"
        text = f"adelta metric: {phase} {frac * 100:3.0f}% ({done}/{total} {what}), {now - self.t0:.1f} s"
        if self.tty:
            if now - self.last < 0.1 and done < total:
                return
            self.last = now
            self.stream.write("\r" + text + " " * max(0, self.width - len(text)))
            self.width = len(text)
        else:
            if frac * 10 < self.next_tenth and now - self.last < 5.0:
                return
            while self.next_tenth <= frac * 10:
                self.next_tenth += 1
            self.last = now
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()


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
    printer = None if args.quiet else ProgressPrinter(sys.stderr)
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
