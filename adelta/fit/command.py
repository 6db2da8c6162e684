"""``adelta fit`` and its Python form ``adelta.fit.fit``.

    >>> from adelta.fit import fit
    >>> result = fit("corpus/disk.adsl", "targets/disk.png", "out/", iters=400, restarts=4)
    >>> result.loss, result.params          # best L2, parameter-file dict

``fit`` validates everything before any work (an ``AdeltaError`` naming
the option or file otherwise), runs the restarts (``restarts.py``) with
the optimiser of ``optimize.py``, prunes ``@prunable`` blocks
(``prune.py``) and writes OUTDIR (spec section 3), each file atomically:

``params.json``       the best parameters (parameter-file format), each free
                      component inside its declared range
``fitted.adsl``       the source with each parameter's initial value replaced
                      by the best value, everything else byte-identical:
                      every ``@prunable`` block is kept, so that it can be
                      fitted again (its L2 is ``summary["unpruned_loss"]``;
                      blocks dropped during the fit draw wherever the fit
                      left their parameters)
``fitted.glsl``       Shadertoy GLSL of the final (pruned) shader with the values
``render.png``        the final (pruned) shader rendered at the fitting size
``loss.csv``          ``restart,iteration,seconds,loss``: full-resolution L2
                      without noise; iteration 0 is the starting point,
                      iteration i the point after i gradient steps (a second
                      row for i: the best point after pruning or a plateau
                      carry between stages, which a restart goes on from); seconds
                      since the restart's kernels were built.  ``--resume``
                      appends (iterations and seconds count on)
``convergence.png``   best-so-far L2 against seconds, log y, a labelled thin
                      line per restart and the median across restarts in bold
``summary.json``      loss (the final, pruned shader's L2), seconds, restarts,
                      method, ciede2000 {mean, p95}, iterations, size,
                      best_restart, pruned, unpruned_loss, per_restart
                      (iterations, stopped, stop_rule: which rule stopped
                      it), and more

Ctrl-C (or SIGTERM for the command) stops the restarts after their current
iteration; the outputs are still written from the best parameters so far
and the command exits 130 (``FitResult.interrupted`` in Python).  A NaN or
infinity in a render or gradient stops that restart; the outputs are still
written from the best finite parameters, and then ``NonFiniteError`` (exit
2) is raised with the restart, iteration and parameter values
(``error.result`` holds the ``FitResult``).

``--time-budget`` counts wall time from the moment each process has
built its kernels (loading and compiling are not counted).  Without
``--iters`` the iterations follow it: the restarts share the budget (each
process runs its restarts one after the other; restart k runs until the
time its process has left, spread over the rounds of restarts still to
come there, or until it converges: ``adelta.fit.schedule.budget_share``), so the
budget is used rather than a fixed count.  With ``--iters`` (or without
a budget: 400) each restart runs that many iterations, and the budget
only stops restarts at their next iteration after it; a restart that
starts later only evaluates its starting point.  A fit in which no restart ran an iteration
is an error (exit 2) and writes nothing: the starting values are never
presented as a fit.  A fit with nothing to fit (no parameters, or every
one frozen) is an error too.

Pruning (``@prunable`` blocks, ``prune.py``) happens during the restarts
(between cycles of stages, a block whose removal raises neither the L2
nor the multi-scale loss is
dropped and later stages fit the pruned shader; ``pruned_during_fit`` in
summary.json) and after them (from the best restart's pruned shader, a
block goes when the L2 rises by at most 1%; not at all, with a warning,
when the fit is worse than the picture without any block, which pruning
would otherwise leave); ``render.png``, ``loss`` (and
``FitResult.loss``), ciede2000 and ``fitted.glsl`` all describe the final
pruned shader; ``fitted.adsl`` keeps every block (see above; its L2 at the
fitted values is ``unpruned_loss``).

The same seed and inputs give byte-identical ``params.json`` on the same
backend (a time budget or an interruption of course changes where
restarts stop).  The numpy and OpenCL backends draw the same starting
points and the same noise, but round differently (fp32 maths functions,
the order of the gradient's sum over pixels); their fits agree to about
1e-9 over tens of iterations, and a long fit, where a step is kept or
taken back on a comparison, can amplify that into a different path.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adelta.diagnostics import AdeltaError, FileError
from adelta.fit.loss import LOSSES, l2
from adelta.fit.optimize import DEFAULT_LR, METHODS, FitConfig, NonFiniteError, RestartResult
from adelta.fit.restarts import Progress, best_result, initial_vectors, run_restarts
from adelta.params import finite_number, integer, parse_rv_scale, positive_number
from adelta.fit.outputs import OUTPUT_FILES, ciede2000, signals_deferred, with_history, write_outputs  # noqa: F401

DEFAULT_ITERS = 400


@dataclass
class FitResult:
    params: dict                 # the best parameters, parameter-file shape
    vector: np.ndarray           # the same, flat (shader.layout order)
    loss: float                  # the final (pruned) shader's full-resolution L2 (no noise)
    seconds: float               # wall time of the whole fit
    method: str
    size: tuple[int, int]
    best_restart: int
    restarts: list[RestartResult]
    pruned: list[str] = field(default_factory=list)
    interrupted: bool = False
    errors: list[str] = field(default_factory=list)
    render: np.ndarray | None = None   # HxWx3 float32, top row first
    summary: dict = field(default_factory=dict)
    outdir: str | None = None


# ------------------------------------------------------------------ validation

def _check_positive_int(name, value, minimum=1):
    from adelta.api import checked
    return checked(lambda what, v: integer(what, v, minimum), name, value)


def _check_positive_float(name, value):
    from adelta.api import checked
    return checked(positive_number, name, value)


def _parse_size(size):
    from adelta.api import parse_size
    if size is None:
        return None
    if isinstance(size, str):
        return parse_size(size)
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise AdeltaError(f"bad size {size!r}: expected (width, height) or 'WxH'") from None
    return parse_size(f"{w}x{h}")


def freeze_components(layout, freeze) -> tuple[int, ...]:
    """Component indices for ``--freeze`` names: whole parameters (``fill``)
    or components (``center.x``, ``r[3]``)."""
    if freeze is None:
        return ()
    names = freeze.split(",") if isinstance(freeze, str) else list(freeze)
    out: set[int] = set()
    for raw in names:
        name = str(raw).strip()
        if not name:
            continue
        if name in layout.by_name:
            off = layout.offsets[name]
            out.update(range(off, off + layout.by_name[name].size))
            continue
        try:
            out.add(layout.component(name))
        except KeyError as exc:
            raise AdeltaError(f"--freeze: {exc.args[0]}") from None
    return tuple(sorted(out))


def _resolve_outdir(outdir, inputs: list) -> Path:
    out = Path(outdir)
    resolved = out.resolve()
    for given in inputs:
        if given is None:
            continue
        g = Path(given).resolve()
        if resolved == g or (out.exists() and g.exists() and os.path.samefile(out, g)):
            raise FileError(str(outdir), f"refusing to use the input file {given} as the output directory")
    if out.exists() and not out.is_dir():
        raise FileError(str(outdir), "the output directory exists and is not a directory")
    for name in OUTPUT_FILES:
        target = resolved / name
        for given in inputs:
            if given is not None and Path(given).exists() and target.exists() \
                    and os.path.samefile(target, given):
                raise FileError(str(out / name), f"refusing to overwrite the input file {given}")
    return out


def _make_outdir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileError(str(out), f"cannot create the output directory: {exc.strerror or exc}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise FileError(str(out), "the output directory is not writable")


# ------------------------------------------------------------------ progress

class ProgressPrinter:
    """Progress on a stream: a one-line bar on a terminal, plain lines every
    ~10% (or 5 s) otherwise, headed by the command's ``name`` (``adelta
    bench`` uses it too)."""

    def __init__(self, stream, restarts: int, iters: int, time_budget: float | None, quiet: bool,
                 callback=None, name: str = "fit"):
        self.stream = stream
        self.name = name
        self.quiet = quiet
        self.callback = callback
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.restarts = restarts
        self.iters = iters
        self.budget = time_budget
        self.t0 = _time.monotonic()
        self.clock = None   # when the first restart began iterating (kernels built)
        self.done: dict[int, int] = {}
        self.finished: set[int] = set()
        self.best = math.inf
        self.last_draw = 0.0
        self.next_tenth = 1
        self.last_line = self.t0
        self.width = 0

    def fraction(self) -> float:
        if self.iters is None:   # the iterations follow the time budget
            frac = len(self.finished) / self.restarts if self.restarts else 1.0
        else:
            total = self.restarts * self.iters
            done = sum(self.iters if k in self.finished else min(v, self.iters) for k, v in self.done.items())
            frac = done / total if total else 1.0
        if self.budget and self.clock is not None:
            frac = max(frac, (_time.monotonic() - self.clock) / self.budget)
        if len(self.finished) < self.restarts:
            frac = min(frac, 0.99)   # 100% only once every restart is done
        return min(1.0, frac)

    def __call__(self, msg: Progress) -> None:
        if self.clock is None:
            self.clock = _time.monotonic()
        self.done[msg.restart] = msg.iteration
        if msg.done:
            self.finished.add(msg.restart)
        if math.isfinite(msg.best):
            self.best = min(self.best, msg.best)
        if self.callback is not None:
            self.callback(msg)
        if self.quiet:
            return
        now = _time.monotonic()
        frac = self.fraction()
        elapsed = now - self.t0
        if self.tty:
            if now - self.last_draw < 0.1 and frac < 1.0:
                return
            self.last_draw = now
            n = 24
            filled = int(round(frac * n))
            text = (f"{self.name} [{'#' * filled}{'-' * (n - filled)}] {frac * 100:3.0f}%  "
                    f"restarts {len(self.finished)}/{self.restarts}  best L2 {self.best:.3e}  {elapsed:.1f} s")
            pad = max(0, self.width - len(text))
            self.width = len(text)
            self.stream.write("\r" + text + " " * pad)
            self.stream.flush()
        else:
            if frac * 10 >= self.next_tenth or now - self.last_line >= 5.0:
                while self.next_tenth <= frac * 10:
                    self.next_tenth += 1
                self.last_line = now
                self.stream.write(f"adelta {self.name}: {frac * 100:.0f}% ({len(self.finished)}/{self.restarts} "
                                  f"restarts done), best L2 {self.best:.4e}, {elapsed:.1f} s\n")
                self.stream.flush()

    def close(self, text: str | None = None) -> None:
        if self.quiet:
            return
        if self.tty and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
        if text:
            self.stream.write(text + "\n")
        self.stream.flush()


# ------------------------------------------------------------------ outputs

def _warn_no_gradient(results: list[RestartResult], stream, method: str = "adelta") -> None:
    """One warning per Dirac component whose gradient was exactly 0 at
    every iteration of some restart's first stage (``no_gradient``).

    Under ``--method ad`` that is what plain AD does at a discontinuity,
    not a sampling problem a larger random-variable scale could fix: one
    line then says so and names the method that differentiates them.  Under
    ``fd``/``spsa`` the gradient is a difference of renders: the warning
    says the step moved no pixel."""
    silent: dict[str, list[int]] = {}
    for r in results:
        for name in r.no_gradient:
            silent.setdefault(name, []).append(r.restart)
    if method == "ad" and silent:
        names = list(silent)
        shown = ", ".join(names[:6]) + (f" and {len(names) - 6} more" if len(names) > 6 else "")
        stream.write(f"adelta fit: warning: {len(names)} parameter component(s) ({shown}) got no "
                     f"gradient in the first stage: plain AD (--method ad) does not differentiate "
                     f"where a discontinuity moves; --method adelta does\n")
        return
    for name, which in silent.items():
        shown = ", ".join(str(k) for k in which[:8]) + (", ..." if len(which) > 8 else "")
        if method in ("fd", "spsa"):  # differences of renders: the step moved no pixel
            why = (f"a step of --step moved no pixel's value (its edges did not cross a pixel "
                   f"centre); try a larger --step, a larger --rv-scale {name}=S, or freeze it")
        else:
            why = (f"no pixel's branch changed when it moved (its discontinuities are not sampled "
                   f"there); try a larger --rv-scale {name}=S, or freeze it")
        stream.write(f"adelta fit: warning: {name} got no gradient in the first stage of restart "
                     f"{shown}: {why}\n")


def _project_start(layout, base, frozen, stream, quiet) -> np.ndarray:
    """The starting vector with every free component clipped into its
    declared range (ranges are constraints of the fit), saying which."""
    base = np.array(base, dtype=np.float64)
    lo, hi = layout.lo_hi()
    free = np.ones(layout.size, dtype=bool)
    free[list(frozen)] = False
    names = layout.component_names
    for i in np.nonzero(free & np.isfinite(lo))[0]:
        clipped = min(max(base[i], lo[i]), hi[i])
        if clipped != base[i]:
            if not quiet:
                stream.write(f"adelta fit: warning: the starting value {base[i]!r} of {names[i]} is outside "
                             f"its range [{lo[i]!r}, {hi[i]!r}]; starting from {clipped!r}\n")
            base[i] = clipped
    return base


def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


# ------------------------------------------------------------------ fit

def fit(shader_path, target_path, outdir=None, *, size=None, iters: int | None = None,
        restarts: int = 1, seed: int = 0, method: str = "adelta", random_vars: bool = True,
        time_budget: float | None = None, init=None, backend: str | None = None, freeze=None,
        time: float = 0.0, step: float | None = None, lr: float = DEFAULT_LR, loss: str = "multiscale",
        rv_scale=None,
        fp64: bool = False, quiet: bool = False, jobs: int | None = None, prune: bool = True,
        early_stop: bool = True, callback=None, stream=None, history=None,
        resample: bool = False, flip_search: bool = True) -> FitResult:
    """Fit the parameters of ``shader_path`` to ``target_path`` (an image
    file, or an HxWx3 array, top row first) and write OUTDIR (``None``:
    write nothing).  The keyword options are the command's (``adelta fit
    -h``); ``init`` may also be a dict or a flat vector, ``freeze`` a list
    of names, ``size`` a (width, height) pair.  ``jobs`` caps the worker
    processes (default: one per core, at most one per restart).
    ``callback(progress)`` receives ``adelta.fit.restarts.Progress``
    messages in this process; raising KeyboardInterrupt from it stops the
    fit like Ctrl-C.  ``stream`` is where progress goes (stderr).
    ``iters=None`` (the default) runs 400 iterations per restart, or with a
    ``time_budget`` lets each restart run for its share of it.
    ``early_stop=False`` (``--no-early-stop``) runs exactly ``iters``
    gradient steps per restart (or its whole share of the budget).
    ``flip_search=False`` (``--no-flip-search``) turns off
    ``adelta.fit.flips``.  ``history`` (``read_loss_csv`` of an
    earlier run, as ``--resume`` passes it): loss.csv and convergence.png
    continue it."""
    from adelta.api import Shader
    from adelta.runtime.backend import default_backend
    from adelta.io.images import read_image
    t_start = _time.monotonic()
    stream = sys.stderr if stream is None else stream

    # ---- options
    if iters is not None:
        iters = _check_positive_int("--iters", iters)
    restarts = _check_positive_int("--restarts", restarts)
    seed = _check_positive_int("--seed", seed, minimum=0)
    if jobs is not None:
        jobs = _check_positive_int("--jobs", jobs)
    if method not in METHODS:
        raise AdeltaError(f"--method: unknown method '{method}' (choose {', '.join(METHODS)})")
    if loss not in LOSSES:
        raise AdeltaError(f"--loss: unknown loss '{loss}' (choose {', '.join(LOSSES)})")
    lr = _check_positive_float("--lr", lr)
    try:
        rv_scale, rv_overrides = parse_rv_scale(rv_scale)
    except ValueError as exc:
        raise AdeltaError(str(exc)) from None
    if step is not None:
        step = _check_positive_float("--step", step)
    if time_budget is not None:
        time_budget = _check_positive_float("--time-budget", time_budget)
    if iters is None and time_budget is None:
        iters = DEFAULT_ITERS   # without a budget; with one, the iterations follow it
    from adelta.api import checked
    time = checked(finite_number, "--time", time)
    size = _parse_size(size)
    backend = backend or default_backend()
    if backend not in ("numpy", "opencl"):
        raise AdeltaError(f"--backend: unknown backend '{backend}' (choose opencl or numpy)")

    # ---- inputs
    shader_path = str(shader_path)
    if os.path.isdir(shader_path):
        raise FileError(shader_path, "is a directory, not a shader file")
    if not os.path.exists(shader_path):
        raise FileError(shader_path, "no such file")
    target_file = None
    if isinstance(target_path, np.ndarray):
        target = np.asarray(target_path, dtype=np.float32)
        if target.ndim != 3 or target.shape[2] != 3:
            raise AdeltaError(f"the target array must be HxWx3, got shape {target.shape}")
        if size is not None and size != (target.shape[1], target.shape[0]):
            raise AdeltaError(f"the target array is {target.shape[1]}x{target.shape[0]}, not the "
                              f"requested size {size[0]}x{size[1]}")
    else:
        target_file = str(target_path)
        target = read_image(target_file, size=size, resample=resample,
                            report=lambda note: stream.write(note + "\n"))
    size = (target.shape[1], target.shape[0])
    init_file = init if isinstance(init, (str, os.PathLike)) else None
    out = None
    if outdir is not None:
        out = _resolve_outdir(outdir, [shader_path, target_file, init_file])
    shader = Shader.load(shader_path)
    frozen = freeze_components(shader.layout, freeze)
    if shader.layout.size == 0:
        raise AdeltaError(f"{shader_path} has no parameters: there is nothing to fit")
    if len(frozen) == shader.layout.size:
        raise AdeltaError("--freeze holds every parameter: there is nothing to fit")
    shader.default_scales(1.0, rv_overrides)  # unknown names in --rv-scale fail here
    if init is None:
        base = shader.layout.init_vector()
    elif init_file is not None:
        from adelta.io.paramfile import load_params
        base, warnings = load_params(init_file, shader.layout)
        for w in warnings:
            stream.write(f"{init_file}: warning: {w}\n")
    else:
        base = shader.values(init)
    base = _project_start(shader.layout, base, frozen, stream, quiet)
    created = out is not None and not out.exists()
    if out is not None:
        _make_outdir(out)

    config = FitConfig(shader_path=shader_path, size=size, iters=iters, method=method,
                       random_vars=bool(random_vars), lr=lr, loss=loss, step=step, backend=backend,
                       time=time, fp64=bool(fp64), frozen=frozen, seed=seed, time_budget=time_budget,
                       early_stop=bool(early_stop), rv_scale=rv_scale, rv_overrides=rv_overrides,
                       flip_search=bool(flip_search))
    inits = initial_vectors(shader.layout, base, restarts, seed, frozen)
    printer = ProgressPrinter(stream, restarts, iters, time_budget, quiet, callback)
    if not quiet:
        length = f"of {iters} iterations" if iters is not None else f"sharing {time_budget:g} s"
        stream.write(f"adelta fit: {Path(shader_path).name} to {size[0]}x{size[1]}, method {method}, "
                     f"{restarts} restart(s) {length}, backend {backend}\n")
        stream.flush()
    try:
        results, interrupted = run_restarts(config, target, inits, jobs=jobs, on_progress=printer,
                                            shader=shader)
    finally:
        printer.close()
    _warn_no_gradient(results, stream, method)
    best = best_result(results)
    errors = [r.error for r in results if r.error]
    if best is None:
        if errors:
            raise NonFiniteError(errors[0])
        raise AdeltaError("the fit was interrupted before any parameters were evaluated")
    if not interrupted and not errors and sum(r.iterations for r in results) == 0:
        budget = f" within --time-budget {time_budget:g} s (kernel builds are not counted)" \
            if time_budget is not None else ""
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()   # only when still empty
        raise AdeltaError(f"no iteration ran{budget}: nothing was fitted and nothing was written; "
                          "give the fit more time")

    vec = best.theta
    pruned_labels: list[str] = list(best.pruned)   # dropped during the fit: best.loss is without them
    final_shader = Shader.load(shader_path, pruned=frozenset(pruned_labels)) if pruned_labels else shader
    if prune and shader.prunable:
        from adelta.fit.prune import prune_blocks
        try:
            pr = prune_blocks(shader, vec, target, size, backend=backend, time=time, fp64=fp64,
                              already=pruned_labels)
            pruned_labels, final_shader = pr.pruned, pr.shader
            if pr.declined and not quiet:
                stream.write(f"adelta fit: warning: the fit (L2 {pr.base_loss:.4e}) is worse than the "
                             f"empty picture (every @prunable block removed: L2 {pr.empty_loss:.4e}); "
                             "nothing pruned after the fit\n")
        except KeyboardInterrupt:
            interrupted = True
    # every output describes the final (pruned) shader: fitted.glsl draws it
    render_img = final_shader.render(size, vec, backend=backend, time=time, fp64=fp64)
    final_loss = l2(render_img, target) if pruned_labels != list(best.pruned) else float(best.loss)
    # fitted.adsl keeps every block: its L2 at the fitted values
    unpruned_loss = float(best.loss) if not best.pruned else \
        l2(shader.render(size, vec, backend=backend, time=time, fp64=fp64), target)
    seconds = _time.monotonic() - t_start
    logs = with_history(results, history)
    previous = sum(int(h[0][-1]) for h in history.values()) if history else 0
    summary = {
        "loss": _finite_or_none(final_loss),
        "seconds": seconds,
        "restarts": restarts,
        "method": method,
        "ciede2000": ciede2000(render_img, target),
        "iterations": previous + int(sum(r.iterations for r in results)),
        "size": [size[0], size[1]],
        "best_restart": best.restart,
        "pruned": list(pruned_labels),
        "unpruned_loss": _finite_or_none(unpruned_loss),
        "pruned_during_fit": list(best.pruned),
        "render_loss": _finite_or_none(l2(render_img, target)),
        "loss_kind": loss,
        "random_vars": bool(random_vars),
        "backend": backend,
        "seed": seed,
        "iters": iters,
        "early_stop": bool(early_stop),
        "flip_search": bool(flip_search),
        "time_budget": time_budget,
        "resumed_after": previous if history else None,
        "lr": lr,
        "step": config.fd_step if method in ("fd", "spsa") else None,
        "frozen": [shader.layout.component_names[i] for i in frozen],
        "interrupted": bool(interrupted),
        "scales": {shader.layout.component_names[i]: float(best.scales[i])
                   for i in range(shader.layout.size) if best.scales[i] != 0.0},
        "per_restart": [{"restart": r.restart, "loss": _finite_or_none(r.loss),
                         "init_loss": _finite_or_none(r.init_loss), "iterations": r.iterations,
                         "stages": r.stages, "seconds": r.seconds, "stopped": r.stopped,
                         "stop_rule": r.stop_rule}
                        for r in results],
        "errors": errors,
    }
    result = FitResult(params=shader.layout.values_dict(vec), vector=np.array(vec), loss=float(final_loss),
                       seconds=seconds, method=method, size=size, best_restart=best.restart,
                       restarts=results, pruned=pruned_labels, interrupted=interrupted, errors=errors,
                       render=render_img, summary=summary, outdir=None if out is None else str(out))
    if out is not None:
        with signals_deferred() as got:
            write_outputs(out, shader, pruned_labels, vec, render_img, logs, summary)
        if got:
            result.interrupted = True
    if not quiet:
        where = f"; wrote {out}" if out is not None else ""
        stop = " (interrupted)" if result.interrupted else ""
        why = "; ".join(sorted({r.stop_rule for r in results if r.stop_rule}))
        stream.write(f"adelta fit: best L2 {final_loss:.4e} (restart {best.restart}) in {seconds:.1f} s"
                     f"{stop}{where}\n")
        if why:
            stream.write(f"adelta fit: stopped by {why}\n")
        stream.flush()
    if errors:
        err = NonFiniteError("; ".join(errors))
        err.result = result
        raise err
    return result
