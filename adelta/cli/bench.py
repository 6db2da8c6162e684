"""``adelta bench FILE TARGET -o OUTDIR``: the paper's evaluation
(``adelta.evaluate.bench.bench``), its progress on stderr
(``adelta.cli.progress``) and its table on stdout; SIGTERM stops it like
Ctrl-C, keeping the restarts that finished (``adelta.cli.signals``)."""

from __future__ import annotations

import sys

from adelta.cli.progress import ProgressPrinter
from adelta.cli.signals import signals_deferred, terminate_as_interrupt
from adelta.evaluate.bench import bench, table_markdown

__all__ = ["run"]


def run(args) -> int:
    """``adelta bench``: 0, or 130 when interrupted (Ctrl-C / SIGTERM) after
    writing the restarts that finished (the tables marked partial)."""
    printer = ProgressPrinter("bench", quiet=args.quiet)
    try:
        with terminate_as_interrupt():
            r = bench(args.file, args.target, args.output, size=args.size, restarts=args.restarts,
                      iters=args.iters, variants=args.variants, fd_steps=args.fd_steps,
                      spsa_steps=args.spsa_steps, spsa_iters=args.spsa_iters, time_budget=args.time_budget,
                      backend=args.backend, seed=args.seed, jobs=args.jobs, dask=args.dask,
                      include_init=args.include_init, resamples=args.resamples, loss=args.loss,
                      rv_scale=args.rv_scale, resample=args.resample, progress=printer,
                      while_writing=signals_deferred())
    finally:
        printer.close()
    if not args.quiet:
        sys.stdout.write(table_markdown(r.table))
    return 130 if r.interrupted else 0
