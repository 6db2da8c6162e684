"""``adelta bench FILE TARGET -o OUTDIR``: the paper's evaluation
(``adelta.evaluate.bench.bench``), its table on stdout; SIGTERM stops it
like Ctrl-C, keeping the restarts that finished."""

from __future__ import annotations

import math
import sys

from adelta.diagnostics import AdeltaError
from adelta.evaluate.bench import bench, table_markdown

__all__ = ["run"]


def _steps(text):
    try:
        vals = [float(s) for s in str(text).split(",") if s.strip()]
    except ValueError:
        raise AdeltaError(f"bad step list '{text}'") from None
    if not vals or any(not (v > 0 and math.isfinite(v)) for v in vals):
        raise AdeltaError(f"bad step list '{text}'")
    return vals


def run(args) -> int:
    """``adelta bench``: 0, or 130 when interrupted (Ctrl-C / SIGTERM) after
    writing the restarts that finished (the tables marked partial)."""
    import signal
    import threading
    from adelta.cli.common import raise_interrupt
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, raise_interrupt)
    try:
        r = bench(args.file, args.target, args.output, size=args.size, restarts=args.restarts, iters=args.iters,
                  variants=args.variants, fd_steps=_steps(args.fd_steps), spsa_steps=_steps(args.spsa_steps),
                  spsa_iters=args.spsa_iters, time_budget=args.time_budget, backend=args.backend, seed=args.seed,
                  jobs=args.jobs, dask=args.dask, include_init=args.include_init, resamples=args.resamples,
                  loss=args.loss, quiet=args.quiet, rv_scale=args.rv_scale, resample=args.resample)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if not args.quiet:
        sys.stdout.write(table_markdown(r.table))
    return 130 if r.interrupted else 0
