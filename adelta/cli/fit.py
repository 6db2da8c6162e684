"""``adelta fit FILE TARGET -o OUTDIR [options]``: the library's
``adelta.fit.fit`` with the command's options, its progress printed
(``adelta.cli.progress``), SIGTERM handled like Ctrl-C (the outputs so far
are written, exit status 130; ``adelta.cli.signals``) and ``--resume``
(continue an interrupted fit from OUTDIR)."""

from __future__ import annotations

import json
import os

from adelta.cli.progress import ProgressPrinter
from adelta.cli.signals import signals_deferred, terminate_as_interrupt
from adelta.diagnostics import AdeltaError, FileError
from adelta.fit.command import DEFAULT_ITERS, fit
from adelta.fit.outputs import read_loss_csv

__all__ = ["run"]


def _resume_point(args):
    """``--resume``: the best parameters an earlier (interrupted) fit left in
    OUTDIR, the iterations it had left of ``--iters``, and its loss history
    (OUTDIR/loss.csv, which the resumed fit's loss.csv and convergence.png
    continue)."""
    params = os.path.join(args.output, "params.json")
    if args.init is not None:
        raise AdeltaError("--resume starts from OUTDIR/params.json; it cannot be combined with --init")
    if not os.path.isfile(params):
        raise FileError(params, "nothing to resume: no params.json in the output directory")
    try:
        with open(params, encoding="utf-8") as fh:
            values = json.load(fh)  # read now: the fit writes a new params.json there
    except (OSError, ValueError) as e:
        raise FileError(params, f"cannot read the earlier fit's parameters: {e}") from None
    if not isinstance(values, dict):
        raise FileError(params, "the earlier fit's parameters are not a JSON object")
    iters = args.iters
    if iters is None and args.time_budget is None:
        iters = DEFAULT_ITERS
    summary_path = os.path.join(args.output, "summary.json")
    if os.path.isfile(summary_path):
        try:
            with open(summary_path, encoding="utf-8") as fh:
                summary = json.load(fh)
        except (OSError, ValueError) as e:
            raise FileError(summary_path, f"cannot read the earlier fit's summary: {e}") from None
        done = summary.get("iterations", 0) if summary.get("interrupted") else 0
        if isinstance(done, int) and done > 0 and iters is not None:
            iters = max(1, iters - done)
    history_path = os.path.join(args.output, "loss.csv")
    history = read_loss_csv(history_path) if os.path.isfile(history_path) else None
    return values, iters, history


def run(args) -> int:
    """``adelta fit FILE TARGET -o OUTDIR [options]``: 0, or 130 when
    interrupted (Ctrl-C / SIGTERM) after writing the outputs."""
    history = None
    if getattr(args, "resume", False):
        args.init, args.iters, history = _resume_point(args)
    printer = ProgressPrinter("fit", quiet=args.quiet)
    try:
        with terminate_as_interrupt():
            result = fit(args.file, args.target, args.output, size=args.size, iters=args.iters,
                         restarts=args.restarts, seed=args.seed, method=args.method,
                         random_vars=not args.no_random_vars, time_budget=args.time_budget, init=args.init,
                         backend=args.backend, freeze=args.freeze, time=args.time, step=args.step,
                         lr=args.lr, rv_scale=args.rv_scale, loss=args.loss, fp64=args.fp64, jobs=args.jobs,
                         early_stop=not getattr(args, "no_early_stop", False), history=history,
                         resample=args.resample, progress=printer, while_writing=signals_deferred(),
                         flip_search=not getattr(args, "no_flip_search", False))
    finally:
        printer.close()
    return 130 if result.interrupted else 0
