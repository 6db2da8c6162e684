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

Nothing is printed: ``fit(..., progress=f)`` reports to ``f`` the events
of ``adelta.fit.progress`` (the command line prints them, with a bar on a
terminal: ``adelta.cli.progress``), and a bad option is an
``OptionError`` naming the Python parameter (``iters``), which the command
line shows as its flag (``--iters``).

A KeyboardInterrupt (Ctrl-C; the command turns SIGTERM into one) stops
the restarts after their current iteration; the outputs are still written
from the best parameters so far (``FitResult.interrupted``; the command
exits 130).  A NaN or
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
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adelta.diagnostics import AdeltaError, FileError, OptionError
from adelta.fit.loss import LOSSES, l2
from adelta.fit.optimize import DEFAULT_LR, METHODS, FitConfig, NonFiniteError, RestartResult
from adelta.fit.outputs import OUTPUT_FILES, ciede2000, with_history, write_outputs  # noqa: F401
from adelta.fit.progress import DONE, NOTE, START, WARNING, Progress, reporter
from adelta.fit.restarts import best_result, initial_vectors, run_restarts
from adelta.params import checked, count, finite_number, parse_rv_scale, positive_number, seed_value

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

def _parse_size(size):
    from adelta.api import as_size
    return None if size is None else as_size(size)


def freeze_components(layout, freeze) -> tuple[int, ...]:
    """Component indices for ``freeze`` names: whole parameters (``fill``)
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
            raise OptionError("freeze", f": {exc.args[0]}") from None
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


# ------------------------------------------------------------------ outputs

def no_gradient_warnings(results: list[RestartResult], method: str = "adelta") -> list[str]:
    """One warning per Dirac component whose gradient was exactly 0 at
    every iteration of some restart's first stage (``no_gradient``).

    Under ``--method ad`` that is what plain AD does at a discontinuity,
    not a sampling problem a larger random-variable scale could fix: one
    line then says so and names the method that differentiates them.  Under
    ``fd``/``spsa`` the gradient is a difference of renders: the warning
    says the step moved no pixel.  (The hints name the command line's
    flags, ``--step`` and ``--rv-scale``: the ``step`` and ``rv_scale``
    arguments of ``fit``.)"""
    silent: dict[str, list[int]] = {}
    for r in results:
        for name in r.no_gradient:
            silent.setdefault(name, []).append(r.restart)
    if method == "ad" and silent:
        names = list(silent)
        shown = ", ".join(names[:6]) + (f" and {len(names) - 6} more" if len(names) > 6 else "")
        return [f"{len(names)} parameter component(s) ({shown}) got no gradient in the first stage: "
                f"plain AD (--method ad) does not differentiate where a discontinuity moves; "
                f"--method adelta does"]
    out = []
    for name, which in silent.items():
        shown = ", ".join(str(k) for k in which[:8]) + (", ..." if len(which) > 8 else "")
        if method in ("fd", "spsa"):  # differences of renders: the step moved no pixel
            why = (f"a step of --step moved no pixel's value (its edges did not cross a pixel "
                   f"centre); try a larger --step, a larger --rv-scale {name}=S, or freeze it")
        else:
            why = (f"no pixel's branch changed when it moved (its discontinuities are not sampled "
                   f"there); try a larger --rv-scale {name}=S, or freeze it")
        out.append(f"{name} got no gradient in the first stage of restart {shown}: {why}")
    return out


def _project_start(layout, base, frozen, warn) -> np.ndarray:
    """The starting vector with every free component clipped into its
    declared range (ranges are constraints of the fit), saying which."""
    base = np.array(base, dtype=np.float64)
    lo, hi = layout.lo_hi()
    free = np.ones(layout.size, dtype=bool)
    free[list(frozen)] = False
    names = layout.component_names
    for i in np.nonzero(free & np.isfinite(lo))[0]:
        value, low, high = float(base[i]), float(lo[i]), float(hi[i])   # plain floats: their repr is the number
        clipped = min(max(value, low), high)
        if clipped != value:
            warn(f"the starting value {value!r} of {names[i]} is outside its range "
                 f"[{low!r}, {high!r}]; starting from {clipped!r}")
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
        rv_scale=None, fp64: bool = False, jobs: int | None = None, prune: bool = True,
        early_stop: bool = True, progress=None, history=None, resample: bool = False,
        while_writing=None, flip_search: bool = True) -> FitResult:
    """Fit the parameters of ``shader_path`` to ``target_path`` (an image
    file, or an HxWx3 array, top row first) and write OUTDIR (``None``:
    write nothing).  The keyword options are the command's (``adelta fit
    -h``); ``init`` may also be a dict or a flat vector, ``freeze`` a list
    of names, ``size`` a (width, height) pair.  ``jobs`` caps the worker
    processes (default: one per core, at most one per restart).  A bad
    option is an ``OptionError`` naming the parameter (``iters must be an
    integer >= 1, got 0``).

    Nothing is printed: ``progress(event)`` receives the run's events
    (``adelta.fit.progress``: start, iterations, warnings, done) in this
    process; raising KeyboardInterrupt from it stops the fit like Ctrl-C.
    Without it, warnings are Python warnings (``AdeltaWarning``).
    ``iters=None`` (the default) runs 400 iterations per restart, or with a
    ``time_budget`` lets each restart run for its share of it.
    ``early_stop=False`` (``--no-early-stop``) runs exactly ``iters``
    gradient steps per restart (or its whole share of the budget).
    ``flip_search=False`` (``--no-flip-search``) turns off
    ``adelta.fit.flips``.  ``history`` (``read_loss_csv`` of an
    earlier run, as ``--resume`` passes it): loss.csv and convergence.png
    continue it.  ``while_writing``: a context manager the outputs are
    written in (``adelta fit`` holds SIGINT and SIGTERM there, so that an
    interrupt cannot leave old and new files mixed); what it yields is
    true when an interrupt arrived meanwhile (``FitResult.interrupted``)."""
    from adelta.api import Shader
    from adelta.runtime.backend import default_backend
    from adelta.io.images import read_image
    t_start = _time.monotonic()
    report = reporter(progress)

    def warn(message, where=None):
        report(Progress(WARNING, message=message, where=where))

    # ---- options
    if iters is not None:
        iters = checked(count, "iters", iters)
    restarts = checked(count, "restarts", restarts)
    seed = checked(seed_value, "seed", seed)
    if jobs is not None:
        jobs = checked(count, "jobs", jobs)
    if method not in METHODS:
        raise OptionError("method", f": unknown method '{method}' (choose {', '.join(METHODS)})")
    if loss not in LOSSES:
        raise OptionError("loss", f": unknown loss '{loss}' (choose {', '.join(LOSSES)})")
    lr = checked(positive_number, "lr", lr)
    rv_scale, rv_overrides = checked(lambda _, v: parse_rv_scale(v), "rv_scale", rv_scale)
    if step is not None:
        step = checked(positive_number, "step", step)
    if time_budget is not None:
        time_budget = checked(positive_number, "time_budget", time_budget)
    if iters is None and time_budget is None:
        iters = DEFAULT_ITERS   # without a budget; with one, the iterations follow it
    time = checked(finite_number, "time", time)
    size = _parse_size(size)
    backend = backend or default_backend()
    if backend not in ("numpy", "opencl"):
        raise OptionError("backend", f": unknown backend '{backend}' (choose opencl or numpy)")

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
                            report=lambda line: report(Progress(NOTE, message=line)))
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
        raise OptionError("freeze", " holds every parameter: there is nothing to fit")
    shader.default_scales(1.0, rv_overrides)  # unknown names in --rv-scale fail here
    if init is None:
        base = shader.layout.init_vector()
    elif init_file is not None:
        from adelta.io.paramfile import load_params
        base, warnings = load_params(init_file, shader.layout)
        for w in warnings:
            warn(w, where=init_file)
    else:
        base = shader.values(init)
    base = _project_start(shader.layout, base, frozen, warn)
    created = out is not None and not out.exists()
    if out is not None:
        _make_outdir(out)

    config = FitConfig(shader_path=shader_path, size=size, iters=iters, method=method,
                       random_vars=bool(random_vars), lr=lr, loss=loss, step=step, backend=backend,
                       time=time, fp64=bool(fp64), frozen=frozen, seed=seed, time_budget=time_budget,
                       early_stop=bool(early_stop), rv_scale=rv_scale, rv_overrides=rv_overrides,
                       flip_search=bool(flip_search))
    inits = initial_vectors(shader.layout, base, restarts, seed, frozen)
    length = f"of {iters} iterations" if iters is not None else f"sharing {time_budget:g} s"
    report(Progress(START, plan=(iters,) * restarts, time_budget=time_budget,
                    message=f"{Path(shader_path).name} to {size[0]}x{size[1]}, method {method}, "
                            f"{restarts} restart(s) {length}, backend {backend}"))
    results, interrupted = run_restarts(config, target, inits, jobs=jobs, on_progress=report, shader=shader)
    for w in no_gradient_warnings(results, method):
        warn(w)
    best = best_result(results)
    errors = [r.error for r in results if r.error]
    if best is None:
        if errors:
            raise NonFiniteError(errors[0])
        raise AdeltaError("the fit was interrupted before any parameters were evaluated")
    if not interrupted and not errors and sum(r.iterations for r in results) == 0:
        budget = f" within the time budget of {time_budget:g} s (kernel builds are not counted)" \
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
            if pr.declined:
                warn(f"the fit (L2 {pr.base_loss:.4e}) is worse than the empty picture (every "
                     f"@prunable block removed: L2 {pr.empty_loss:.4e}); nothing pruned after the fit")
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
        with while_writing or contextlib.nullcontext(()) as got:
            write_outputs(out, shader, pruned_labels, vec, render_img, logs, summary)
        if got:   # an interrupt held while writing
            result.interrupted = True
    where = f"; wrote {out}" if out is not None else ""
    stop = " (interrupted)" if result.interrupted else ""
    lines = [f"best L2 {final_loss:.4e} (restart {best.restart}) in {seconds:.1f} s{stop}{where}"]
    why = "; ".join(sorted({r.stop_rule for r in results if r.stop_rule}))
    if why:
        lines.append(f"stopped by {why}")
    report(Progress(DONE, message="\n".join(lines)))
    if errors:
        err = NonFiniteError("; ".join(errors))
        err.result = result
        raise err
    return result
